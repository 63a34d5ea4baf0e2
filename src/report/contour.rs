//! Contour tracing for the figures: marching squares of a level set over a grid of samples, and
//! the outline of the reference estimate's cells in a plane section. Guarantee: pure geometry on
//! f64 samples (an illustration, never a claim); cells with a non-finite corner are skipped.

use crate::reference::ReferenceEstimate;

pub(super) type Seg = ((f64, f64), (f64, f64));

/// Marching squares: segments of `{g = level}` over a grid `vals[j*nx + i]` at `xs[i], ys[j]`.
pub(super) fn contour(xs: &[f64], ys: &[f64], vals: &[f64], level: f64) -> Vec<Seg> {
    let nx = xs.len();
    let mut segs = Vec::new();
    let lerp = |a: (f64, f64, f64), b: (f64, f64, f64)| {
        let t = if b.2 == a.2 {
            0.5
        } else {
            ((level - a.2) / (b.2 - a.2)).clamp(0.0, 1.0)
        };
        (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
    };
    for j in 0..ys.len().saturating_sub(1) {
        for i in 0..nx.saturating_sub(1) {
            let p00 = (xs[i], ys[j], vals[j * nx + i]);
            let p10 = (xs[i + 1], ys[j], vals[j * nx + i + 1]);
            let p11 = (xs[i + 1], ys[j + 1], vals[(j + 1) * nx + i + 1]);
            let p01 = (xs[i], ys[j + 1], vals[(j + 1) * nx + i]);
            let corners = [p00, p10, p11, p01];
            if corners.iter().any(|c| !c.2.is_finite()) {
                continue;
            }
            let mut pts = Vec::with_capacity(4);
            for e in 0..4 {
                let a = corners[e];
                let b = corners[(e + 1) % 4];
                if (a.2 <= level) != (b.2 <= level) {
                    pts.push(lerp(a, b));
                }
            }
            if pts.len() == 2 {
                segs.push((pts[0], pts[1]));
            } else if pts.len() == 4 {
                segs.push((pts[0], pts[3]));
                segs.push((pts[1], pts[2]));
            }
        }
    }
    segs
}

/// The outline of the reference estimate in the section `point(x1, x2)`: the edges between cells
/// in and out of the estimate (the region outside the grid counts as out).
pub(super) fn reference_outline(
    e: &ReferenceEstimate,
    point: &dyn Fn(f64, f64) -> Vec<f64>,
) -> Vec<Seg> {
    let mut segs = Vec::new();
    let cell_in = |i: isize, j: isize| -> bool {
        if i < 0 || j < 0 || i >= e.cells[0] as isize || j >= e.cells[1] as isize {
            return false;
        }
        let x = e.lo[0] + (i as f64 + 0.5) * e.width(0);
        let y = e.lo[1] + (j as f64 + 0.5) * e.width(1);
        e.contains(&point(x, y))
    };
    let (w0, w1) = (e.width(0), e.width(1));
    for j in 0..=e.cells[1] as isize {
        for i in 0..=e.cells[0] as isize {
            let here = cell_in(i, j);
            let x0 = e.lo[0] + i as f64 * w0;
            let y0 = e.lo[1] + j as f64 * w1;
            if here != cell_in(i - 1, j) {
                segs.push(((x0, y0), (x0, y0 + w1)));
            }
            if here != cell_in(i, j - 1) {
                segs.push(((x0, y0), (x0 + w0, y0)));
            }
        }
    }
    segs
}
