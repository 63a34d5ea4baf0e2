//! Condition C5, the backward-reachable extension of the certified set `D` (DESIGN.md): layers of
//! boxes, each with one witness input that, held for `s ≤ hold` steps (`s = 1` by default), keeps
//! the whole box in `X` and maps it into `D` or into boxes of lower layers, so `D⁺ = D ∪ layers`
//! is steered into `D` in at most `Σ_k (longest hold of layer k)` steps.
//! Guarantees: a box joins layer `k` only when the SCHEMA.md rule of a `reach` leaf holds in
//! outward-rounded interval arithmetic, with the slack of `slack.rs`, against the set as it was
//! after layer `k − 1` (layers are computed synchronously, boxes in a fixed order: the result is
//! identical for any thread count); `in_d` leaves are proved inside `D`. The learned `ω` only
//! ranks the witness candidates (the paper's greedy controller), it proves nothing by itself.
//!
//! Layout: `X` is cut into a uniform base grid of cells by midpoint bisection (the top of the C5
//! tree); the extension works on the cells of a window `Z ⊆ X` (`window.rs`; all of X by
//! default), the rest of X is `none` and an image leaving `Z` fails. Each cell holds its own
//! small bisection tree, refined only where boxes join. A layer only revisits the frontier:
//! cells whose image hull (`f^j(cell, U)` for `j ≤ hold`) meets a cell that changed in the
//! previous layer.
//! A failed search keeps its splits (a later search starts at the boxes that failed instead of
//! re-exploring their parents); where no proof rests on them they are merged back when the
//! partition is written.
//!
//! Files: `cells.rs` (a cell's tree), `grid.rs` (the grid and the frontier), `layers.rs` (the
//! layer search), `witness.rs` (the witness search and the reach test), `summary.rs` (the
//! partition and its facts); this file holds the problem, its result and the box predicates.

mod cells;
mod grid;
mod layers;
mod summary;
mod witness;

use cells::*;
use grid::*;
use witness::*;

use super::held::Witness;
use super::net::StateNet;
use super::slack;
use super::window::breakpoints;
use crate::bnb::split_point;
use crate::interval::{volume_down, Interval};
use crate::quadratic::Quadratic;
use crate::schema::{ExtensionSummary, Leaf, LeafKind, Node, Partition};
use crate::system::System;
use rayon::prelude::*;
use std::time::{Duration, Instant};

static JOINS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
static REACHES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Whether the time limit (an instant; `None`: none) has passed.
fn past(deadline: Option<Instant>) -> bool {
    deadline.is_some_and(|d| Instant::now() > d)
}

/// What the extension needs from the rest of the certificate.
pub struct ExtensionProblem<'a> {
    pub sys: &'a System,
    pub nu: &'a Quadratic,
    pub net: &'a StateNet,
    /// `D = {ν ≤ c2} ∪ {ω ≤ ω2}`.
    pub c2: f64,
    pub omega2: f64,
    /// `ω2` lies below a sound lower bound of `ω` on X: `{ω ≤ ω2}` is empty, `D = E_c2`, and the
    /// in-`D` tests skip the network (its bounds could not pass there).
    pub omega_empty: bool,
    /// Witness candidates (a grid of `U`; the single empty input without inputs).
    pub candidates: Vec<Vec<f64>>,
    /// The cells of the base grid the extension works on (`window.base` splits per dimension);
    /// further splits per dimension inside a cell.
    pub window: super::window::Window,
    pub refine: usize,
    /// Refine in stages: converge at these depths (each below `refine`, ascending) first, then
    /// at `refine`. A stage ends when no frontier box joins; the next one re-classifies the
    /// undecided boxes deeper and searches every `none` box again at its depth. Most layers
    /// then run on coarse boxes, and only the final frontier is searched at the finest depth.
    pub stages: Vec<usize>,
    pub max_layers: usize,
    pub tries: usize,
    /// The longest hold of a witness (1: one step). A box that no witness maps into the set in
    /// one step may join when a witness held for `s ≤ hold` steps does, every image in `X`: the
    /// displacement grows `s`-fold while the box's enclosure widens more slowly.
    pub hold: usize,
    /// The model's policy as one more candidate (SCHEMA.md "The policy"), applied at every step
    /// of a hold of up to `policy_hold` steps.
    pub policy: Option<&'a crate::policy::Policy>,
    pub policy_hold: usize,
    pub time_limit: Option<Duration>,
    /// The memory budget as tree nodes over all cells: checked after every layer, so the
    /// extension stops (keeping every proved layer) before it outgrows it by more than a layer.
    pub max_nodes: u64,
}

/// The result: the partition of `X` and its facts.
pub struct ExtensionResult {
    pub partition: Partition,
    pub layers: u32,
    pub summary: ExtensionSummary,
    /// `Σ vol` of `in_d` and `reach` leaves, and of those with `ν_lo > c2` (downward rounded).
    pub volume: f64,
    pub volume_outside_ellipsoid: f64,
    /// The same sums over `in_d` leaves alone (a bound on `vol(D)`).
    pub in_d_volume: f64,
    pub in_d_volume_outside_ellipsoid: f64,
    pub leaves: u64,
    pub seconds: f64,
}

fn meets(a: &[Interval], b: &[Interval]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.lo <= y.hi && y.lo <= x.hi)
}

fn inside(a: &[Interval], b: &[Interval]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.subset_of(y))
}

fn halves(b: &[Interval], d: usize) -> Option<(Vec<Interval>, Vec<Interval>)> {
    let m = split_point(b[d].lo, b[d].hi)?;
    let mut lo = b.to_vec();
    let mut hi = b.to_vec();
    lo[d].hi = m;
    hi[d].lo = m;
    Some((lo, hi))
}

impl<'a> ExtensionProblem<'a> {
    pub(super) fn n(&self) -> usize {
        self.sys.n
    }

    /// The box lies in `D`: `ν_hi ≤ c2` or `ω_hi ≤ ω2` (with the level slack).
    pub(super) fn in_d(&self, b: &[Interval]) -> bool {
        slack::at_most(self.nu.bound(b).hi, self.c2)
            || !self.omega_empty
                && self
                    .net
                    .upper_at_most(b, |w| slack::at_most(w, self.omega2))
    }

    /// The point lies in `D` (f64: a hint of which proof can succeed).
    pub(super) fn centre_in_d(&self, c: &[f64]) -> bool {
        self.nu.eval(c) <= self.c2 || !self.omega_empty && self.net.eval(c) <= self.omega2
    }

    /// The box lies outside `D` for sure (`ν_lo > c2` and `ω_lo > ω2`).
    pub(super) fn outside_d(&self, b: &[Interval]) -> bool {
        slack::above(self.nu.bound(b).lo, self.c2)
            && (self.omega_empty || self.net.lower_passes(b, |w| slack::above(w, self.omega2)))
    }

    /// The hull of the images `f^j(b, U)` for `j = 1..=hold` (interval iterates over all of U,
    /// each clipped to X before the next step: a hold keeps every state in X); `None` when not
    /// finite. With `hold = 1` it is the one-step image hull `f(b, U)`.
    pub(super) fn hull(&self, b: &[Interval]) -> Option<Vec<Interval>> {
        let n = self.n();
        let mut y = vec![Interval::ZERO; n];
        self.sys.step_interval(b, &self.sys.input_box, &mut y);
        if !y.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut h = y.clone();
        let mut x = y.clone();
        for _ in 1..self.hold {
            for (xi, d) in x.iter_mut().zip(&self.sys.domain) {
                match xi.intersect(d) {
                    Some(v) => *xi = v,
                    None => return Some(h),
                }
            }
            self.sys.step_interval(&x, &self.sys.input_box, &mut y);
            if !y.iter().all(|v| v.is_finite()) {
                // Longer holds from here cannot be bounded: the frontier misses them (failing
                // to search is always safe).
                return Some(h);
            }
            for (a, v) in h.iter_mut().zip(&y) {
                *a = Interval::new(a.lo.min(v.lo), a.hi.max(v.hi));
            }
            x.copy_from_slice(&y);
        }
        // The policy's own enclosures (tighter than the iterates over all of U, which after
        // tens of steps cover X): only they decide whether the policy candidate passes.
        if let Some(p) = self.policy {
            let mut finite = true;
            super::held::images(self.sys, Witness::Policy(p), b, self.policy_hold, |_, y| {
                for (a, v) in h.iter_mut().zip(y) {
                    *a = Interval::new(a.lo.min(v.lo), a.hi.max(v.hi));
                }
                true
            });
            finite &= h.iter().all(|v| v.is_finite());
            if !finite {
                return None;
            }
        }
        Some(h)
    }

    /// The candidates: the constant inputs, then the policy (index `candidates.len()`).
    pub(super) fn candidate_count(&self) -> usize {
        self.candidates.len() + self.policy.is_some() as usize
    }

    pub(super) fn witness(&self, i: usize) -> Witness<'_> {
        match self.candidates.get(i) {
            Some(u) => Witness::Const(u),
            None => Witness::Policy(self.policy.expect("the policy candidate")),
        }
    }

    /// The longest hold of candidate `i`.
    pub(super) fn holds_of(&self, i: usize) -> usize {
        if i < self.candidates.len() {
            self.hold
        } else {
            self.policy_hold
        }
    }

    /// The memo slot of candidate `i` at hold `s` (from 0).
    pub(super) fn slot(&self, i: usize, s: usize) -> usize {
        if i < self.candidates.len() {
            i * self.hold + s
        } else {
            self.candidates.len() * self.hold + s
        }
    }

    /// Memo slots in all.
    pub(super) fn slots(&self) -> usize {
        self.candidates.len() * self.hold + self.policy.map_or(0, |_| self.policy_hold)
    }

    /// One closed-loop step of a point under candidate `i` (f64).
    pub(super) fn step_point(&self, i: usize, x: &[f64], y: &mut [f64]) {
        match self.witness(i) {
            Witness::Const(u) => self.sys.step(x, u, y),
            Witness::Policy(p) => self.sys.step(x, &p.eval(x), y),
        }
    }

    /// Split dimension: the widest relative to `X` (first on ties).
    pub(super) fn split_dim(&self, b: &[Interval]) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for (j, (x, d)) in b.iter().zip(&self.sys.domain).enumerate() {
            if split_point(x.lo, x.hi).is_none() {
                continue;
            }
            let w = (x.hi - x.lo) / (d.hi - d.lo);
            if best.is_none_or(|(_, bw)| w > bw) {
                best = Some((j, w));
            }
        }
        best.map(|(j, _)| j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn breakpoints_follow_the_bisection_rule() {
        let b = breakpoints(-1.0, 1.0, 3);
        assert_eq!(b, vec![-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0]);
        let b = breakpoints(0.1, 0.7, 2);
        assert_eq!(b.len(), 5);
        assert_eq!(b[2], 0.5 * (0.1 + 0.7));
    }

    #[test]
    fn compaction_merges_only_subtrees_proved_outside() {
        let split = |lo, hi| CNode::Split {
            dim: 0,
            lo,
            hi,
            newest: 0,
        };
        let out = || CNode::Leaf(CLeaf::unreached(true));
        let undecided = || CNode::Leaf(CLeaf::none());
        // Root split: an all-outside subtree (merged) and a subtree with an undecided leaf (kept,
        // a proof may rest on its pieces).
        let nodes = vec![
            split(1, 2),
            split(3, 4),
            split(5, 6),
            out(),
            out(),
            out(),
            undecided(),
        ];
        let c = compact(&nodes);
        assert_eq!(c.len(), 5, "{c:?}");
        assert!(matches!(&c[1], CNode::Leaf(l) if l.kind == LeafKind::None && l.outside));
        assert!(matches!(&c[2], CNode::Split { .. }));
        // A reach leaf keeps its path.
        let mut nodes = nodes;
        nodes[3] = CNode::Leaf(CLeaf {
            kind: LeafKind::Reach,
            layer: 3,
            ..CLeaf::none()
        });
        stamp(&mut nodes);
        assert!(matches!(nodes[0], CNode::Split { newest: 3, .. }));
        assert!(matches!(nodes[2], CNode::Split { newest: 0, .. }));
        assert_eq!(compact(&nodes).len(), 7);
    }

    #[test]
    fn hull_ranges_find_the_frontier_of_the_explicit_lists() {
        // Random grids in 1–4 dimensions, random hulls (some missing the window, some not
        // finite) and random changed cells: the prefix-sum frontier is the set the explicit
        // lists of pairs give (`cells_meeting`, the old construction).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut compared, mut found) = (0usize, 0usize);
        for _ in 0..300 {
            let n = rng.gen_range(1..=4);
            let per_dim: Vec<usize> = (0..n).map(|_| rng.gen_range(1..=6)).collect();
            let total: usize = per_dim.iter().product();
            let g = Grid {
                n,
                breaks: per_dim
                    .iter()
                    .map(|&k| (0..=k).map(|i| i as f64 / k as f64).collect())
                    .collect(),
                per_dim,
                offset: vec![0; n],
                cells: vec![vec![CNode::Leaf(CLeaf::none())]; total],
                max_layer: vec![0; total],
            };
            let hulls: Vec<Vec<Interval>> = (0..total)
                .map(|_| {
                    (0..n)
                        .map(|_| {
                            if rng.gen_bool(0.02) {
                                return Interval::new(f64::NEG_INFINITY, 0.5);
                            }
                            let a = rng.gen_range(-0.3..1.3);
                            let w = rng.gen_range(0.0..0.6);
                            Interval::new(a, a + w)
                        })
                        .collect()
                })
                .collect();
            let p = rng.gen_range(0.0..0.3);
            let changed: Vec<bool> = (0..total).map(|_| rng.gen_bool(p)).collect();
            let mut want: Vec<usize> = (0..total)
                .filter(|&c| {
                    let h = &hulls[c];
                    h.iter().all(|v| v.is_finite())
                        && g.cells_meeting(h).iter().any(|&m| changed[m])
                })
                .collect();
            want.sort_unstable();
            let got = HullRanges::of(&g, |c| hulls[c].clone()).meeting(&g.per_dim, &changed);
            assert_eq!(got, want);
            compared += total;
            found += want.len();
        }
        // Not vacuous: many cells compared, and both verdicts occur often.
        assert!(
            compared > 5_000 && found > 500 && found < compared - 500,
            "{compared} {found}"
        );
    }

    #[test]
    fn cell_ranges_cover_closed_boxes() {
        let g = Grid {
            n: 2,
            per_dim: vec![4, 4],
            offset: vec![0, 0],
            breaks: vec![breakpoints(0.0, 1.0, 2), breakpoints(0.0, 1.0, 2)],
            cells: vec![vec![CNode::Leaf(CLeaf::none())]; 16],
            max_layer: vec![0; 16],
        };
        // A box touching the boundary 0.5 meets both neighbours.
        let y = [Interval::new(0.3, 0.5), Interval::new(0.0, 0.1)];
        assert_eq!(g.cells_meeting(&y), vec![1, 2]);
        let y = [Interval::new(0.9, 2.0), Interval::new(0.6, 0.6)];
        assert_eq!(g.cells_meeting(&y), vec![4 * 2 + 3]);
        assert!(g
            .cells_meeting(&[Interval::new(1.5, 2.0), Interval::new(0.0, 1.0)])
            .is_empty());
    }
}
