//! What each DOS panel shows, computed from the certificate: a raster of leaf kinds (C4 proved /
//! unknown / refuted, E_c2 covered by proved C1/C2 leaves, C5 layer bands), the unproved boxes
//! crossing the section, the level sets `ω = ω2`, `ν = c2`, `ν = c1`, the reference estimate's
//! outline and the trajectories. Guarantees: shading and boxes are read from the certificate's
//! trees (point location with `PartitionIndex`); level sets are f64 illustrations; a 3-D state
//! space gives three sections (x3 at x*₃ and a quarter of X either side), n ≥ 4 one through x*.

use super::contour::{contour, reference_outline, Seg};
use super::extension::Bands;
use super::render::num;
use super::unproved;
use crate::controller::Controller;
use crate::partition::PartitionIndex;
use crate::reference::ReferenceEstimate;
use crate::schema::{LeafKind, UnprovedRegion};
use crate::simulate::Trajectory;

/// Raster codes of `Panel::shade` (C5 bands are `BAND0 + band`).
pub(super) const PROVED_IN_D: u8 = 1;
pub(super) const PROVED_C4: u8 = 2;
pub(super) const UNKNOWN_C4: u8 = 3;
pub(super) const REFUTED_C4: u8 = 4;
pub(super) const INNER_EC2: u8 = 5;
pub(super) const BAND0: u8 = 16;

/// One plane section of the state space for the DOS figure.
pub(super) struct Panel {
    pub title: String,
    pub labels: (String, String),
    pub xr: (f64, f64),
    pub yr: (f64, f64),
    /// Raster runs `(x0, x1, y0, y1, code)`. The parts of D (C4 proved in D, E_c2 covered by
    /// proved C1/C2 leaves) take precedence; elsewhere the band of the lowest C5 reach layer
    /// containing the pixel's centre; else the C4 leaf's kind (proved but partly ω > ω2,
    /// unknown, refuted).
    pub shade: Vec<(f64, f64, f64, f64, u8)>,
    /// Unproved C4 leaves and `unproved` boxes crossing the section (outlines; code 3 or 4).
    pub unproved: Vec<(f64, f64, f64, f64, u8)>,
    pub neural: Vec<Seg>,
    pub ell2: Vec<Seg>,
    pub ell1: Vec<Seg>,
    pub reference: Vec<Seg>,
    pub trajs: Vec<Vec<(f64, f64)>>,
}

const RES: usize = 240;

/// The raster code of a point (see `Panel::shade`).
fn code_at(ctrl: &Controller, c1_index: &PartitionIndex, bands: &Bands, p: &[f64]) -> u8 {
    let c4 = match ctrl.c4_index.find(p, |_| true) {
        Some((_, l, _)) => match l.t {
            LeafKind::Proved if l.d == Some(true) => PROVED_IN_D,
            LeafKind::Proved => PROVED_C4,
            LeafKind::Unknown => UNKNOWN_C4,
            LeafKind::Refuted => REFUTED_C4,
            _ => 0,
        },
        None => 0,
    };
    if c4 == PROVED_IN_D {
        return c4;
    }
    let inner = |idx: &PartitionIndex| {
        idx.find(p, |l| l.t == LeafKind::Proved || l.t == LeafKind::Local)
            .is_some()
    };
    if c4 == 0 && ctrl.nu(p) <= ctrl.c2 && (inner(&ctrl.c2_index) || inner(c1_index)) {
        return INNER_EC2;
    }
    match ctrl.extension_leaf(p) {
        Some((layer, ..)) => BAND0 + bands.band_of(layer) as u8,
        None => c4,
    }
}

pub(super) fn build_panels(
    ctrl: &Controller,
    c1_index: &PartitionIndex,
    unproved_boxes: &[UnprovedRegion],
    reference: Option<&ReferenceEstimate>,
    trajs: &[Trajectory],
    bands: &Bands,
) -> Vec<Panel> {
    let n = ctrl.n;
    if n < 2 {
        return Vec::new();
    }
    let dom = &ctrl.system.domain;
    let names = &ctrl.system.spec.states;
    let slices: Vec<Vec<f64>> = if n == 3 {
        let (lo, hi) = (dom[2].lo, dom[2].hi);
        let c = ctrl.x_eq[2];
        let q = 0.25 * (hi - lo);
        vec![(c - q).max(lo), c, (c + q).min(hi)]
            .into_iter()
            .map(|v| vec![v])
            .collect()
    } else {
        vec![ctrl.x_eq[2..].to_vec()]
    };
    let mut panels = Vec::new();
    for fixed in slices {
        let point = |a: f64, b: f64| -> Vec<f64> {
            let mut x = vec![a, b];
            x.extend_from_slice(&fixed);
            x
        };
        let xr = (dom[0].lo, dom[0].hi);
        let yr = (dom[1].lo, dom[1].hi);
        let hx = (xr.1 - xr.0) / RES as f64;
        let hy = (yr.1 - yr.0) / RES as f64;
        // Shading raster, merged into runs per row.
        let mut shade = Vec::new();
        for j in 0..RES {
            let y = yr.0 + (j as f64 + 0.5) * hy;
            let mut run: Option<(usize, u8)> = None;
            for i in 0..=RES {
                let code = if i == RES {
                    0
                } else {
                    let x = xr.0 + (i as f64 + 0.5) * hx;
                    code_at(ctrl, c1_index, bands, &point(x, y))
                };
                if run.is_some_and(|(_, c)| c == code) {
                    continue;
                }
                if let Some((start, c)) = run {
                    if c != 0 {
                        shade.push((
                            xr.0 + start as f64 * hx,
                            xr.0 + i as f64 * hx,
                            y - 0.5 * hy,
                            y + 0.5 * hy,
                            c,
                        ));
                    }
                }
                run = Some((i, code));
            }
        }
        // A box crosses the section when its slab contains the fixed coordinates; (lo, hi], as
        // `find` picks the lower leaf on a split plane.
        let crosses = |lo: &[f64], hi: &[f64]| {
            fixed.iter().enumerate().all(|(k, v)| {
                let (lo, hi) = (lo[k + 2], hi[k + 2]);
                (lo < *v || lo == dom[k + 2].lo) && *v <= hi
            })
        };
        // Unproved leaves crossing this section, largest first.
        let mut unp: Vec<(f64, f64, f64, f64, u8)> = Vec::new();
        ctrl.c4_index.for_each_leaf(|_, l, b| {
            if !unproved(l) {
                return;
            }
            let (lo, hi): (Vec<f64>, Vec<f64>) = b.iter().map(|[a, c]| (*a, *c)).unzip();
            if crosses(&lo, &hi) {
                let kind = if l.t == LeafKind::Refuted {
                    REFUTED_C4
                } else {
                    UNKNOWN_C4
                };
                unp.push((b[0][0], b[0][1], b[1][0], b[1][1], kind));
            }
        });
        for r in unproved_boxes {
            if r.lo.len() != n || r.hi.len() != n || !crosses(&r.lo, &r.hi) {
                continue;
            }
            let kind = if r.kind == LeafKind::Refuted {
                REFUTED_C4
            } else {
                UNKNOWN_C4
            };
            unp.push((r.lo[0], r.hi[0], r.lo[1], r.hi[1], kind));
        }
        unp.sort_by(|a, b| {
            let va = (a.1 - a.0) * (a.3 - a.2);
            let vb = (b.1 - b.0) * (b.3 - b.2);
            vb.total_cmp(&va)
        });
        unp.truncate(2000);
        // Level sets on a grid of nodes.
        let g = 201;
        let xs: Vec<f64> = (0..g)
            .map(|i| xr.0 + (xr.1 - xr.0) * i as f64 / (g - 1) as f64)
            .collect();
        let ys: Vec<f64> = (0..g)
            .map(|j| yr.0 + (yr.1 - yr.0) * j as f64 / (g - 1) as f64)
            .collect();
        let mut om = Vec::with_capacity(g * g);
        for y in &ys {
            for x in &xs {
                om.push(ctrl.omega(&point(*x, *y)));
            }
        }
        // The ellipsoids are small: contour them on a finer grid around x̂.
        let centre = ctrl.nu.centre_point().to_vec();
        let ell = |c: f64| -> Vec<Seg> {
            let mut r = [0.0f64; 2];
            // Extent of the section of E_c around x̂: double along each axis until outside.
            for (d, rd) in r.iter_mut().enumerate() {
                let mut hi = (dom[d].hi - dom[d].lo).max(1e-12);
                for _ in 0..60 {
                    let mut p = point(centre[0], centre[1]);
                    p[d] += hi;
                    if ctrl.nu(&p) > c {
                        break;
                    }
                    hi *= 2.0;
                }
                *rd = hi;
            }
            let ex: Vec<f64> = (0..g)
                .map(|i| centre[0] - r[0] + 2.0 * r[0] * i as f64 / (g - 1) as f64)
                .collect();
            let ey: Vec<f64> = (0..g)
                .map(|j| centre[1] - r[1] + 2.0 * r[1] * j as f64 / (g - 1) as f64)
                .collect();
            let mut v = Vec::with_capacity(g * g);
            for y in &ey {
                for x in &ex {
                    v.push(ctrl.nu(&point(*x, *y)));
                }
            }
            contour(&ex, &ey, &v, c)
        };
        let refsegs = match reference {
            Some(e) => reference_outline(e, &point),
            None => Vec::new(),
        };
        let trajectories = if n == 2 {
            trajs
                .iter()
                .map(|t| t.states.iter().map(|x| (x[0], x[1])).collect())
                .collect()
        } else {
            Vec::new()
        };
        let what = if ctrl.m == 0 {
            "Domain of attraction estimates"
        } else {
            "Domain of stabilization estimates"
        };
        let title = if n == 2 {
            what.to_string()
        } else {
            let parts: Vec<String> = fixed
                .iter()
                .enumerate()
                .map(|(k, v)| format!("{} = {}", names[k + 2], num(*v)))
                .collect();
            format!("Section {}", parts.join(", "))
        };
        panels.push(Panel {
            title,
            labels: (names[0].clone(), names[1].clone()),
            xr,
            yr,
            shade,
            unproved: unp,
            neural: contour(&xs, &ys, &om, ctrl.omega2),
            ell2: ell(ctrl.c2),
            ell1: ell(ctrl.c1),
            reference: refsegs,
            trajs: trajectories,
        });
    }
    panels
}
