//! The window of the extension C5: the sub-box `Z ⊆ X` its grid covers, made of whole cells of
//! the level-`base` midpoint-bisection grid of X, and that `base`. When `D` is small against X a
//! uniform grid over all of X is too coarse to start from it; a grid over a box around `D` buys
//! resolution for the same number of cells. Guarantees: none needed for soundness (any window is
//! sound: cells outside it are `none`, an image leaving it fails the reach test); the choice is a
//! pure function of its inputs (deterministic).

use crate::interval::Interval;
use crate::settings::ExtensionWindow;

/// The factor of the automatic window (the bounding box of `D`'s sampled hull, scaled about
/// `x*`): room for the layers to grow into.
pub const AUTO_FACTOR: f64 = 2.0;

/// The deepest base the window may raise to (as `extension_base`'s limit).
const MAX_BASE: usize = 12;

/// Breakpoints of `levels` midpoint bisections of `[lo, hi]` (by the SCHEMA.md rule).
pub fn breakpoints(lo: f64, hi: f64, levels: usize) -> Vec<f64> {
    fn rec(lo: f64, hi: f64, levels: usize, out: &mut Vec<f64>) {
        if levels == 0 {
            out.push(hi);
            return;
        }
        let m = 0.5 * (lo + hi);
        rec(lo, m, levels - 1, out);
        rec(m, hi, levels - 1, out);
    }
    let mut out = vec![lo];
    rec(lo, hi, levels, &mut out);
    out
}

/// A window: the base level and, per dimension, the range `first..first + count` of level-`base`
/// cell indices of X it covers.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    pub base: usize,
    pub cells: Vec<(usize, usize)>,
}

impl Window {
    /// All of X at level `base`.
    pub fn full(n: usize, base: usize) -> Window {
        Window {
            base,
            cells: vec![(0, 1 << base); n],
        }
    }

    pub fn is_full(&self) -> bool {
        self.cells
            .iter()
            .all(|&(f, c)| f == 0 && c == 1 << self.base)
    }

    /// Number of cells (saturating).
    pub fn cell_count(&self) -> u64 {
        self.cells
            .iter()
            .fold(1u64, |a, &(_, c)| a.saturating_mul(c as u64))
    }

    /// The window as a box (the breakpoints of X's level-`base` grid).
    pub fn region(&self, domain: &[Interval]) -> Vec<Interval> {
        domain
            .iter()
            .zip(&self.cells)
            .map(|(d, &(f, c))| {
                let br = breakpoints(d.lo, d.hi, self.base);
                Interval::new(br[f], br[f + c])
            })
            .collect()
    }
}

/// The cells of X's level-`base` grid that cover `t` (snapped outward; `t` clipped to X).
fn snap(domain: &[Interval], t: &[[f64; 2]], base: usize) -> Window {
    let k = 1usize << base;
    let cells = domain
        .iter()
        .zip(t)
        .map(|(d, w)| {
            let br = breakpoints(d.lo, d.hi, base);
            // Last breakpoint at or below lo, first at or above hi.
            let first = br[..k].partition_point(|&b| b <= w[0]).saturating_sub(1);
            let end = (br[1..].partition_point(|&b| b < w[1]) + 1).clamp(first + 1, k);
            (first, end - first)
        })
        .collect();
    Window { base, cells }
}

/// The window C5 runs on. `setting`: `certification.extension_window`; `base`: the explicit
/// `extension_base` if any, else `default_base` (the default by dimension), which the window may
/// raise while `Z` has at most `2^((default_base + 1)·n)` cells (the default grid one level
/// finer: the cost of C5 goes with the cells near `D`, not with their count). `hull`: a box around `D` (the
/// bounding box of `E_c2` and of the sampled points of `{ω ≤ ω2}`). Without a setting the window
/// is used only when it raises the base (else all of X, the grid of earlier versions), and it
/// raises the base only while `Z` has at most `max_cells` cells (the memory budget's share of the
/// window: in 6-D the cap alone is 2^24 cells, and the PVTOL's 1.7 M-cell window filled 24 GB).
pub fn choose(
    domain: &[Interval],
    x_eq: &[f64],
    hull: &[[f64; 2]],
    setting: Option<&ExtensionWindow>,
    base: Option<usize>,
    default_base: usize,
    max_cells: u64,
) -> Window {
    let n = domain.len();
    let scaled = |f: f64| -> Vec<[f64; 2]> {
        hull.iter()
            .zip(x_eq)
            .map(|(h, &c)| [c - f * (c - h[0]).max(0.0), c + f * (h[1] - c).max(0.0)])
            .collect()
    };
    let target = match setting {
        Some(ExtensionWindow::Box(b)) => b.clone(),
        Some(ExtensionWindow::Factor(f)) => scaled(*f),
        None if base.is_some() => return Window::full(n, base.unwrap_or(default_base)),
        None => scaled(AUTO_FACTOR),
    };
    if let Some(b) = base {
        return snap(domain, &target, b);
    }
    let cap = (1u64 << ((default_base + 1) * n).min(62)).min(max_cells);
    let mut w = snap(domain, &target, default_base);
    if setting.is_none() && w.is_full() {
        return w;
    }
    while w.base < MAX_BASE {
        let next = snap(domain, &target, w.base + 1);
        if next.cell_count() > cap {
            break;
        }
        w = next;
    }
    if setting.is_none() && w.base == default_base {
        return Window::full(n, default_base);
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(n: usize) -> Vec<Interval> {
        vec![Interval::new(-1.0, 1.0); n]
    }

    #[test]
    fn snapping_covers_the_target_with_whole_cells() {
        let w = snap(&unit(2), &[[-0.3, 0.1], [0.5, 0.5]], 3);
        // Cells of width 1/4: [-0.5, 0.25] and [0.5, 0.75] (a point on a breakpoint: one cell).
        assert_eq!(w.cells, vec![(2, 3), (6, 1)]);
        let r = w.region(&unit(2));
        assert_eq!(
            (r[0].lo, r[0].hi, r[1].lo, r[1].hi),
            (-0.5, 0.25, 0.5, 0.75)
        );
        // Clipped to X.
        let w = snap(&unit(1), &[[-5.0, 5.0]], 2);
        assert!(w.is_full());
    }

    #[test]
    fn the_automatic_window_only_buys_resolution() {
        let x = unit(2);
        // D large against X: all of X at the default base.
        let w = choose(
            &x,
            &[0.0, 0.0],
            &[[-0.6, 0.6], [-0.6, 0.6]],
            None,
            None,
            3,
            u64::MAX,
        );
        assert_eq!(w, Window::full(2, 3));
        // D small: a deeper base, no more cells than the default grid one level finer.
        let w = choose(
            &x,
            &[0.0, 0.0],
            &[[-0.1, 0.1], [-0.05, 0.05]],
            None,
            None,
            3,
            u64::MAX,
        );
        assert!(w.base > 4 && w.cell_count() <= 256 && !w.is_full(), "{w:?}");
        let r = w.region(&x);
        assert!(
            r[0].lo <= -0.2 && r[0].hi >= 0.2 && r[1].lo <= -0.1,
            "{r:?}"
        );
        // A budget of 64 cells stops the base earlier (the budget's share of the window).
        let small = choose(
            &x,
            &[0.0, 0.0],
            &[[-0.1, 0.1], [-0.05, 0.05]],
            None,
            None,
            3,
            64,
        );
        assert!(small.base < w.base, "{small:?} vs {w:?}");
        assert!(small.cell_count() <= 64, "{small:?}");
        // An explicit base keeps X unless a window is asked for.
        let h = [[-0.1, 0.1], [-0.05, 0.05]];
        assert_eq!(
            choose(&x, &[0.0, 0.0], &h, None, Some(4), 3, u64::MAX),
            Window::full(2, 4)
        );
        let f = ExtensionWindow::Factor(1.0);
        let w = choose(&x, &[0.0, 0.0], &h, Some(&f), Some(4), 3, u64::MAX);
        assert_eq!(w.base, 4);
        assert_eq!(w.cells, vec![(7, 2), (7, 2)]);
    }
}
