//! Candidate designs of `K` and `P` (hints): LMI syntheses solved by Clarabel (`lmi.rs`) on the
//! linearization and on the polytopic form of the closed loop over boxes around `x*` (so that
//! C1's matrix argument covers the whole ellipsoid), and LQR with several weightings. Nothing
//! here is trusted: every candidate is re-proved by the certifier, and the baseline keeps the one
//! that certifies most. A candidate that fails to solve is reported with its status, never a
//! panic.

use super::lmi::{self, GainProblem, Objective};
use super::lqr;
use crate::interval::Interval;
use crate::linalg;
use crate::settings::{BaselineSettings, Design};
use crate::system::System;
use nalgebra::DMatrix;
use serde::Serialize;

/// One candidate design.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// e.g. `"lmi-logdet"`, `"lmi-polytopic-0.25"`, `"lqr-r0.1"`.
    pub name: String,
    /// Solver status in words.
    pub status: String,
    #[serde(skip)]
    pub p: Vec<Vec<f64>>,
    #[serde(skip)]
    pub k: Vec<Vec<f64>>,
    pub seconds: f64,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// Input half-ranges `min(u* − lo, hi − u*)` around the equilibrium input.
pub fn ubar(sys: &System) -> Vec<f64> {
    sys.u_eq
        .iter()
        .zip(&sys.input_box)
        .map(|(u, b)| (u - b.lo).min(b.hi - u))
        .collect()
}

/// State half-ranges `min(x* − lo, hi − x*)` of `X` around the equilibrium.
pub fn rbox(sys: &System) -> Vec<f64> {
    sys.x_eq
        .iter()
        .zip(&sys.domain)
        .map(|(x, d)| (x - d.lo).min(d.hi - x))
        .collect()
}

/// `P = Q⁻¹`, `K = Y Q⁻¹` as rows (bitwise symmetric `P`), if `Q` is positive definite and every
/// entry is finite.
fn from_q_y(q: &DMatrix<f64>, y: &DMatrix<f64>) -> Option<(Vec<Vec<f64>>, Vec<Vec<f64>>)> {
    let qinv = q.clone().cholesky()?.inverse();
    let k = y * &qinv;
    let mut p = rows(&qinv);
    linalg::symmetrize(&mut p);
    let k = rows(&k);
    p.iter()
        .chain(&k)
        .flatten()
        .all(|v| v.is_finite())
        .then_some((p, k))
}

/// The vertex pairs `(A_v, B_v)` of the interval Jacobians of `f` over `(L, U_L)`: every entry
/// that varies takes its two ends; beyond `max_entries` varying entries only the widest vary and
/// the others sit at their midpoints (the design is a hint; C1 re-proves the closed loop).
pub fn jacobian_vertices(
    sys: &System,
    l: &[Interval],
    ul: &[Interval],
    max_entries: usize,
) -> Option<Vec<(DMatrix<f64>, DMatrix<f64>)>> {
    let (n, m) = (sys.n, sys.m);
    let (_, jx, ju) = sys.jacobian_interval(l, ul);
    let all: Vec<Interval> = jx.iter().chain(&ju).copied().collect();
    if !all.iter().all(|v| v.is_finite()) {
        return None;
    }
    // Widths of a few ulps are outward rounding of a constant entry, not variation.
    let mut varying: Vec<usize> = (0..all.len())
        .filter(|&i| all[i].width() > 1e-9 * (1.0 + all[i].mag()))
        .collect();
    varying.sort_by(|&a, &b| all[b].width().total_cmp(&all[a].width()).then(a.cmp(&b)));
    varying.truncate(max_entries);
    let mut out = Vec::with_capacity(1 << varying.len());
    for mask in 0..(1usize << varying.len()) {
        let mut v: Vec<f64> = all.iter().map(|x| x.mid()).collect();
        for (bit, &i) in varying.iter().enumerate() {
            v[i] = if mask >> bit & 1 == 1 {
                all[i].hi
            } else {
                all[i].lo
            };
        }
        let a = DMatrix::from_row_slice(n, n, &v[..n * n]);
        let b = DMatrix::from_row_slice(n, m, &v[n * n..]);
        out.push((a, b));
    }
    Some(out)
}

/// Varying Jacobian entries the polytopic designs enumerate (`2^k` vertex LMIs of size `2n`):
/// 8 up to 3 states, then one fewer per state. In 6-D, 256 vertices took Clarabel 33 s per
/// candidate (and 200 iterations to give up on an infeasible one); 16 take about 2 s.
fn max_vertex_entries(n: usize) -> usize {
    (11usize.saturating_sub(n)).clamp(4, 8)
}

/// The longest one candidate's Clarabel solve may take (seconds): a solve that does not
/// converge in this time would not pay for the wait (6-D solves take 1–25 s).
const SOLVE_LIMIT_S: f64 = 30.0;

/// Box scales of the polytopic candidates (fractions of `X`'s half-ranges around `x*`).
const SCALES: [f64; 5] = [1.0, 0.5, 0.25, 0.125, 0.0625];
/// LQR input weights relative to `lqr_r`.
const LQR_WEIGHTS: [f64; 4] = [0.01, 0.1, 1.0, 10.0];

fn lmi_candidate(
    name: String,
    vertices: &[(DMatrix<f64>, DMatrix<f64>)],
    kappa: f64,
    ub: &[f64],
    rb: &[f64],
    objective: Objective,
    time_limit: Option<f64>,
) -> Candidate {
    let label = format!("baseline: {name} ({} vertex LMIs)", vertices.len());
    let beat = crate::progress::heartbeat(&label);
    let sol = lmi::solve_gain_within(
        &GainProblem {
            vertices,
            kappa,
            ubar: ub,
            rbox: rb,
            objective,
        },
        time_limit,
    );
    drop(beat);
    let status = format!("{} in {} iterations", sol.status, sol.iterations);
    crate::progress::line(&format!("{label}: {status}, {:.1} s", sol.solve_time));
    let pk = sol
        .status
        .is_solution()
        .then(|| from_q_y(&sol.q, &sol.y))
        .flatten();
    let (p, k) = pk.unwrap_or_default();
    Candidate {
        name,
        status,
        p,
        k,
        seconds: sol.solve_time,
    }
}

/// The per-step decay of `ν` the system can give near `x*`, a bound for `kappa_design`:
/// without inputs `1 − ρ(A)²` (no quadratic `ν` decays faster along `A`); with inputs the best
/// decay `1 − λ_max(P⁻¹A_clᵀPA_cl)` of the LQR designs with Bryson's normalisation (`X`'s and
/// `U`'s half-ranges) over the input weights of `LQR_WEIGHTS` — what a gain that respects the
/// input box typically reaches (measured: 0.010 on the 6-state quadrotor at `dt = 0.01`, 0.010
/// on the cart-pole, 0.12 on the 2-D paper system). `0` when it cannot be computed.
pub fn decay_bound(sys: &System) -> f64 {
    let (a, b) = sys.linearization();
    if sys.m == 0 {
        let rho = crate::system::eigenvalues(&a)
            .iter()
            .map(|c| c.norm())
            .fold(0.0, f64::max);
        return if rho < 1.0 {
            0.75 * (1.0 - rho * rho)
        } else {
            0.0
        };
    }
    let rb = rbox(sys);
    let ub = ubar(sys);
    if rb.iter().chain(&ub).any(|v| !(*v > 0.0)) {
        return 0.0;
    }
    let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(rb.clone()));
    let dinv = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(
        rb.iter().map(|v| 1.0 / v).collect(),
    ));
    let uu = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(ub));
    let at = &dinv * &a * &d;
    let bt = &dinv * &b * &uu;
    let mut best: f64 = 0.0;
    for w in LQR_WEIGHTS {
        let Ok(l) = lqr::design(&at, &bt, 1.0, w, 1_000_000) else {
            continue;
        };
        let acl = &at + &bt * &l.k;
        let Some(pinv) = l.p.clone().try_inverse() else {
            continue;
        };
        let mm = &pinv * acl.transpose() * &l.p * &acl;
        let lmax = crate::system::eigenvalues(&mm)
            .iter()
            .map(|c| c.norm())
            .fold(0.0, f64::max);
        if lmax.is_finite() {
            best = best.max(1.0 - lmax);
        }
    }
    best
}

/// Every candidate the settings ask for (failed ones included, with empty `P`).
pub fn candidates(sys: &System, settings: &BaselineSettings) -> Vec<Candidate> {
    let (a, b) = sys.linearization();
    let ub = ubar(sys);
    let rb = rbox(sys);
    let kd = settings.kappa_design();
    let mut out = Vec::new();
    let lmi_on = matches!(settings.design, Design::Auto | Design::Sdp);
    let lqr_on = matches!(settings.design, Design::Auto | Design::Lqr) && sys.m > 0;
    if lmi_on {
        let lin = [(a.clone(), b.clone())];
        out.push(lmi_candidate(
            "lmi-logdet".into(),
            &lin,
            kd,
            &ub,
            &rb,
            Objective::LogDet,
            settings.clock.limit_s(Some(SOLVE_LIMIT_S)),
        ));
        if settings.design == Design::Auto {
            out.push(lmi_candidate(
                "lmi-shaped".into(),
                &lin,
                kd,
                &ub,
                &rb,
                Objective::ShapedBox,
                settings.clock.limit_s(Some(SOLVE_LIMIT_S)),
            ));
            // Polytopic: the closed loop decreases on every vertex of the Jacobian over the box
            // L_s = x* + s·(X − x*). "contained" asks E_1 ⊆ L_s (C1's matrix argument then
            // covers all of E_1, inputs bounded on E_1); "robust" keeps E_1 ⊆ X and the input
            // bound on it (the shape suits C2) while the decrease holds on L_s.
            // Small boxes first: a box whose decrease LMIs are infeasible makes the larger
            // ones (more Jacobian spread) infeasible too, so the scales above are skipped.
            let mut skip = false;
            for s in SCALES.iter().rev().copied() {
                if skip || settings.clock.expired() {
                    for kind in ["contained", "robust"] {
                        out.push(Candidate {
                            name: format!("lmi-{kind}-{s}"),
                            status: if skip {
                                "skipped: infeasible on a smaller box".into()
                            } else {
                                "skipped: the design's time ran out".into()
                            },
                            p: Vec::new(),
                            k: Vec::new(),
                            seconds: 0.0,
                        });
                    }
                    continue;
                }
                let rs: Vec<f64> = rb.iter().map(|r| r * s).collect();
                let l: Vec<Interval> = sys
                    .x_eq
                    .iter()
                    .zip(&rs)
                    .map(|(&x, &r)| Interval::new(x - r, x + r))
                    .collect();
                // The inputs scaled like the box: a feedback that keeps E_1 in L_s uses about
                // that share of U, and U's full range makes every thrust-dependent entry span
                // zero thrust (infeasible on the quadrotor at every scale).
                let ul: Vec<Interval> = sys
                    .u_eq
                    .iter()
                    .zip(&sys.input_box)
                    .map(|(&u, b)| Interval::new(u - s * (u - b.lo), u + s * (b.hi - u)))
                    .collect();
                let verts = jacobian_vertices(sys, &l, &ul, max_vertex_entries(sys.n));
                for (kind, boxr) in [("contained", &rs), ("robust", &rb)] {
                    let name = format!("lmi-{kind}-{s}");
                    match &verts {
                        Some(v) => out.push(lmi_candidate(
                            name,
                            v,
                            kd,
                            &ub,
                            boxr,
                            Objective::LogDet,
                            settings.clock.limit_s(Some(SOLVE_LIMIT_S)),
                        )),
                        None => out.push(Candidate {
                            name,
                            status: "the Jacobian is unbounded on the box".into(),
                            p: Vec::new(),
                            k: Vec::new(),
                            seconds: 0.0,
                        }),
                    }
                }
                let tail = &out[out.len() - 2..];
                skip = tail.iter().all(|c| c.p.is_empty());
            }
        }
    }
    if lqr_on {
        let weights: &[f64] = if settings.design == Design::Auto {
            &LQR_WEIGHTS
        } else {
            &[1.0]
        };
        for &w in weights {
            let t = std::time::Instant::now();
            let r = settings.lqr_r * w;
            let name = if w == 1.0 {
                "lqr".to_string()
            } else {
                format!("lqr-r{r}")
            };
            let c = match lqr::design(&a, &b, settings.lqr_q, r, 100_000) {
                Ok(d) => match lqr_scaled(&d, &ub) {
                    Some((p, k)) => Candidate {
                        name,
                        status: format!("Riccati converged in {} iterations", d.iterations),
                        p,
                        k,
                        seconds: t.elapsed().as_secs_f64(),
                    },
                    None => Candidate {
                        name,
                        status: "LQR returned a singular or non-finite P".into(),
                        p: Vec::new(),
                        k: Vec::new(),
                        seconds: t.elapsed().as_secs_f64(),
                    },
                },
                Err(e) => Candidate {
                    name,
                    status: e,
                    p: Vec::new(),
                    k: Vec::new(),
                    seconds: t.elapsed().as_secs_f64(),
                },
            };
            out.push(c);
        }
    }
    out
}

/// LQR's `P` scaled so that `E_1` is the largest level where `u* + Ke` stays in `U`.
fn lqr_scaled(d: &lqr::LqrDesign, ub: &[f64]) -> Option<(Vec<Vec<f64>>, Vec<Vec<f64>>)> {
    let pinv = d.p.clone().try_inverse()?;
    let mut cu = f64::INFINITY;
    for (i, &u) in ub.iter().enumerate() {
        let ki = d.k.row(i);
        let s = (ki * &pinv * ki.transpose())[(0, 0)];
        if s > 0.0 {
            cu = cu.min(u * u / s);
        }
    }
    let scale = if cu.is_finite() && cu > 0.0 { cu } else { 1.0 };
    let mut p = rows(&(&d.p / scale));
    linalg::symmetrize(&mut p);
    let k = rows(&d.k);
    p.iter()
        .chain(&k)
        .flatten()
        .all(|v| v.is_finite())
        .then_some((p, k))
}
