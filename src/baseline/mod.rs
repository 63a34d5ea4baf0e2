//! Quadratic Lyapunov baseline: the design of a linear gain `K` and `ν(x) = (x−x*)ᵀP(x−x*)`
//! (an LMI SDP, see `sdp.rs`, or LQR), after which the certifier (`certify::quadratic`) proves
//! the levels `c1` (C1) and `c2` (C2) it reports. Guarantees: the design is only a hint; every
//! level reported here was proved by `certify::quadratic::prove_ellipsoids`, which re-verifies
//! `P ≻ 0` and every leaf in interval arithmetic.

// `!(x > 0.0)` is deliberate throughout: a NaN must fail every test.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod design;
pub mod lmi;
pub mod lqr;

pub use crate::settings::{BaselineSettings, Design};

use crate::certify::levels::Attempt;
pub use crate::certify::quadratic::LeafCounts;
use crate::certify::quadratic::{self, EllipsoidProof};
use crate::error::CliError;
use crate::linalg;
use crate::quadratic::Quadratic;
use crate::schema::{BaselineSpec, C1Proof, Partition};
use crate::system::System;
use serde::Serialize;
use std::time::Instant;

/// What the baseline found and how long it took (informational).
#[derive(Clone, Debug, Default, Serialize)]
pub struct BaselineReport {
    pub design: String,
    /// Solver status (`"Solved"`, `"AlmostSolved"`, LQR iterations, or `"given"`).
    pub design_status: String,
    pub local_radius: Vec<f64>,
    /// The level `c_L` that shaped the local box (`r_i = sqrt(c_L (P⁻¹)_ii)`).
    pub local_level: f64,
    /// Upper limits of the searches: inputs feasible for `K` on `E_c`, and `bbox(E_c) ⊆ X`.
    pub c_input_cap: f64,
    pub c_domain_cap: f64,
    /// Sampling hint for `c1` (smallest sampled violation level, not a claim).
    pub c1_sampled: f64,
    pub c1: f64,
    pub c2: f64,
    pub c2_grid: f64,
    pub kappa: f64,
    pub delta_nu: f64,
    /// `vol(E_c)/vol(X)` (analytic estimates, not claims).
    pub volume_fraction_c1: f64,
    pub volume_fraction_c2: f64,
    pub volume_fraction_c2_grid: f64,
    pub c1_leaves: LeafCounts,
    pub c2_leaves: LeafCounts,
    pub c1_attempts: Vec<Attempt>,
    pub c2_attempts: Vec<Attempt>,
    pub seconds_design: f64,
    pub seconds_local: f64,
    pub seconds_c1: f64,
    pub seconds_c2: f64,
    pub seconds_grid: f64,
    pub seconds_total: f64,
    /// The candidate designs and how they compared.
    pub candidates: Vec<CandidateReport>,
}

/// The baseline with its proofs.
#[derive(Clone, Debug)]
pub struct BaselineResult {
    pub spec: BaselineSpec,
    /// The proofs of C1 and C2 (reused by the certifier in `dosverify run`).
    pub proof: EllipsoidProof,
    pub report: BaselineReport,
}

/// One candidate's line of the comparison (informational).
#[derive(Clone, Debug, Serialize)]
pub struct CandidateReport {
    pub name: String,
    pub status: String,
    /// The cheap measure: `vol(E_c)/vol(X)` at the sampled (non-formal) grid level `c`.
    pub sampled_volume_fraction: Option<f64>,
    /// The cheap floor: `vol(E_c)/vol(X)` at the local level of the matrix argument (what C1
    /// proves without boxes; a hint until the full proof).
    pub local_volume_fraction: Option<f64>,
    /// The full proofs (for the best candidates by the cheap measure): certified `c1`, `c2` and
    /// `vol(E_c2)/vol(X)`, or why the proof failed.
    pub c1: Option<f64>,
    pub c2: Option<f64>,
    pub certified_volume_fraction: Option<f64>,
    pub error: Option<String>,
    pub seconds: f64,
}

/// The cheap measures of a candidate: the volume of the ellipsoid at the paper's non-formal grid
/// level on a coarse grid (about 20 000 points), starting from the local level; and the volume
/// at the local level itself.
fn sampled_volume(sys: &System, p: &[Vec<f64>], k: &[Vec<f64>], kappa: f64) -> Option<(f64, f64)> {
    let q = quadratic::Quad::new(sys, p, k);
    if !linalg::is_spd(p) {
        return None;
    }
    let c_dom = quadratic::c_domain_cap(&q);
    let c_hi = c_dom.min(quadratic::c_input_cap(&q));
    let (_, c_l) = quadratic::local_radius(&q, kappa, c_hi)?;
    let pts = ((20_000f64).powf(1.0 / sys.n as f64).floor() as usize).max(3);
    let c2 = quadratic::grid_c2(&q, c_l, pts, 11).min(c_dom);
    Some((
        q.nu.volume_fraction(c2.max(c_l), &sys.domain),
        q.nu.volume_fraction(c_l, &sys.domain),
    ))
}

/// The candidates to prove in full, in this order: the best by the local floor, then the best
/// `full` by the sampled measure (the sampled level is optimistic where C2 outgrows its budget:
/// on the 4-D chain the two best by sampled volume certified `E_c2` = 0.01 % of X, while the
/// best by local volume certifies 1.13 %). Ties: the earlier candidate.
fn proof_order(reports: &[CandidateReport], full: usize) -> Vec<usize> {
    let ranked = |key: fn(&CandidateReport) -> Option<f64>| {
        let mut v: Vec<usize> = (0..reports.len())
            .filter(|&i| key(&reports[i]).is_some())
            .collect();
        v.sort_by(|&a, &b| {
            let (va, vb) = (key(&reports[a]), key(&reports[b]));
            vb.unwrap_or(0.0)
                .total_cmp(&va.unwrap_or(0.0))
                .then(a.cmp(&b))
        });
        v
    };
    let best: Vec<usize> = ranked(|r| r.sampled_volume_fraction)
        .into_iter()
        .take(full)
        .collect();
    // The floor first: its ellipsoid already lies where C1's local argument holds, so its proof
    // is cheap and a budget cut later still leaves a certified candidate (on the cart-pole, with
    // a 36 s share, the two best by the sampled measure used it all and failed).
    let mut order: Vec<usize> = Vec::with_capacity(full + 1);
    if let Some(&i) = ranked(|r| r.local_volume_fraction).first() {
        if full > 0 {
            order.push(i);
        }
    }
    for j in best {
        if !order.contains(&j) {
            order.push(j);
        }
    }
    order
}

/// Design candidates, rank them by the cheap sampled measure, prove C1 and C2 for the best
/// `full_candidates`, and keep the one whose certified `E_c2` is largest (ties: the earlier).
pub fn compute(sys: &System, settings: &BaselineSettings) -> Result<BaselineResult, CliError> {
    settings.validate(&sys.file)?;
    let settings = &settings.resolved(sys);
    let t0 = Instant::now();
    check_designable(sys)?;
    crate::progress::line("baseline: designing candidates (SDP, LQR)");
    // The design takes at most 30 % of the baseline's time, the proofs the rest.
    let design_settings = BaselineSettings {
        clock: settings.clock.share(30.0, 100.0),
        ..settings.clone()
    };
    let cands = design::candidates(sys, &design_settings);
    let seconds_design = t0.elapsed().as_secs_f64();
    crate::progress::line(&format!(
        "baseline: {} candidates in {seconds_design:.1}s; proving the best {} by sampled volume and the best by local volume",
        cands.len(),
        settings.full_candidates
    ));
    let mut reports: Vec<CandidateReport> = cands
        .iter()
        .map(|c| {
            let t = Instant::now();
            let v = (!c.p.is_empty())
                .then(|| sampled_volume(sys, &c.p, &c.k, settings.kappa()))
                .flatten();
            CandidateReport {
                name: c.name.clone(),
                status: c.status.clone(),
                sampled_volume_fraction: v.map(|v| v.0),
                local_volume_fraction: v.map(|v| v.1),
                c1: None,
                c2: None,
                certified_volume_fraction: None,
                error: None,
                seconds: c.seconds + t.elapsed().as_secs_f64(),
            }
        })
        .collect();
    let order = proof_order(&reports, settings.full_candidates);
    let mut best: Option<(usize, BaselineResult, f64)> = None;
    for (done, &i) in order.iter().enumerate() {
        let c = &cands[i];
        let t = Instant::now();
        if settings.clock.expired() {
            reports[i].error = Some("not proved: the baseline's time budget ran out".into());
            continue;
        }
        crate::progress::line(&format!("baseline: proving C1/C2 for {}", c.name));
        // Each candidate left gets an equal share of the time left.
        let share = BaselineSettings {
            clock: settings.clock.share(1.0, (order.len() - done) as f64),
            ..settings.clone()
        };
        match prove_for(sys, &c.p, &c.k, &share) {
            Ok(r) => {
                let v = r.report.volume_fraction_c2;
                reports[i].c1 = Some(r.spec.c1);
                reports[i].c2 = Some(r.spec.c2);
                reports[i].certified_volume_fraction = Some(v);
                if best
                    .as_ref()
                    .is_none_or(|(j, _, bv)| v > *bv || (v == *bv && i < *j))
                {
                    best = Some((i, r, v));
                }
            }
            Err(e) => reports[i].error = Some(e.to_string()),
        }
        reports[i].seconds += t.elapsed().as_secs_f64();
    }
    let Some((i, mut r, _)) = best else {
        let why: Vec<String> = reports
            .iter()
            .map(|c| {
                format!(
                    "{}: {}",
                    c.name,
                    c.error.clone().unwrap_or_else(|| c.status.clone())
                )
            })
            .collect();
        // Say first when the budget, not the system, is why: the per-candidate reasons then
        // read as consequences of the cut.
        let budget = if settings.clock.expired() {
            "the baseline's share of the time budget ran out before any candidate was proved; "
        } else {
            ""
        };
        return Err(CliError::Failed(format!(
            "{}: no candidate design could be certified ({budget}{})",
            sys.file,
            why.join("; ")
        )));
    };
    r.spec.design = cands[i].name.clone();
    r.report.design = cands[i].name.clone();
    r.report.design_status = cands[i].status.clone();
    r.report.seconds_design = seconds_design;
    r.report.seconds_total = t0.elapsed().as_secs_f64();
    r.report.candidates = reports;
    Ok(r)
}

/// A system the linear design cannot start from: `u*` on the border of `U` (no feedback keeps
/// inputs in `U` near `x*`), or an unstabilizable linearization.
fn check_designable(sys: &System) -> Result<(), CliError> {
    let ub = design::ubar(sys);
    if let Some(i) = ub.iter().position(|&v| !(v > 0.0)) {
        return Err(CliError::Failed(format!(
            "{}: the equilibrium input u*[{i}] lies on the border of U, so no linear feedback \
             keeps inputs in U near x*",
            sys.file
        )));
    }
    let (a, b) = sys.linearization();
    if sys.m == 0 {
        // No inputs: nothing to design; the Lyapunov inequality needs A Schur stable.
        let eig = crate::system::eigenvalues(&a);
        let rho = eig.iter().map(|c| c.norm()).fold(0.0, f64::max);
        if !(rho < 1.0) {
            return Err(CliError::Failed(format!(
                "{}: the system has no inputs and its linearization at the equilibrium is not \
                 Schur stable (spectral radius {rho:.6}), so x* has no domain of attraction to \
                 certify",
                sys.file
            )));
        }
        return Ok(());
    }
    if !crate::system::stabilizable(&a, &b) {
        return Err(CliError::Failed(format!(
            "{}: the linearization (A, B) at the equilibrium is not stabilizable",
            sys.file
        )));
    }
    Ok(())
}

/// Prove C1 and C2 for the given `P`, `K` (deterministic: same inputs, same result).
pub fn prove_for(
    sys: &System,
    p: &[Vec<f64>],
    k: &[Vec<f64>],
    settings: &BaselineSettings,
) -> Result<BaselineResult, CliError> {
    settings.validate(&sys.file)?;
    let settings = &settings.resolved(sys);
    let t0 = Instant::now();
    let proof = quadratic::prove_ellipsoids(sys, p, k, settings, None)
        .map_err(|e| CliError::Failed(format!("{}: {e}", sys.file)))?;
    let f = &proof.facts;
    let c2_grid = f.c2_grid.unwrap_or(f64::NAN);
    let nu = Quadratic::at_point(p, &sys.x_eq);
    let vf = |c: f64| nu.volume_fraction(c, &sys.domain);
    let report = BaselineReport {
        candidates: Vec::new(),
        design: settings.design.name().into(),
        design_status: "given".into(),
        local_radius: f.local_radius.clone(),
        local_level: f.local_level,
        c_input_cap: f.c_input_cap,
        c_domain_cap: f.c_domain_cap,
        c1_sampled: f.c1_sampled.unwrap_or(f64::NAN),
        c1: proof.c1,
        c2: proof.c2,
        c2_grid,
        kappa: proof.kappa,
        delta_nu: proof.delta_nu,
        volume_fraction_c1: vf(proof.c1),
        volume_fraction_c2: vf(proof.c2),
        volume_fraction_c2_grid: vf(c2_grid.min(f.c_domain_cap)),
        c1_leaves: f.c1_leaves.clone(),
        c2_leaves: f.c2_leaves.clone(),
        c1_attempts: f.c1_attempts.clone(),
        c2_attempts: f.c2_attempts.clone(),
        seconds_design: 0.0,
        seconds_local: f.seconds_local,
        seconds_c1: f.seconds_c1,
        seconds_c2: f.seconds_c2,
        seconds_grid: f.seconds_grid,
        seconds_total: t0.elapsed().as_secs_f64(),
    };
    Ok(BaselineResult {
        spec: BaselineSpec {
            design: settings.design.name().into(),
            p: p.to_vec(),
            k: k.to_vec(),
            c1: proof.c1,
            kappa: proof.kappa,
            c2: proof.c2,
            delta_nu: proof.delta_nu,
            c2_grid: f.c2_grid,
        },
        proof,
        report,
    })
}

/// The `-o` file of `dosverify baseline`.
#[derive(Clone, Debug, Serialize)]
pub struct BaselineFile<'a> {
    /// Always `"dosverify-baseline"`.
    pub format: &'static str,
    pub tool_version: &'static str,
    pub system: &'a str,
    pub baseline: &'a BaselineSpec,
    pub c1: &'a C1Proof,
    pub c2: &'a Partition,
    pub report: &'a BaselineReport,
}

impl BaselineResult {
    /// The file `dosverify baseline -o` (and `dosverify run`) writes.
    pub fn file<'a>(&'a self, system_name: &'a str) -> BaselineFile<'a> {
        BaselineFile {
            format: "dosverify-baseline",
            tool_version: crate::TOOL_VERSION,
            system: system_name,
            baseline: &self.spec,
            c1: &self.proof.c1_proof,
            c2: &self.proof.c2_proof,
            report: &self.report,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(sampled: Option<f64>, local: Option<f64>) -> CandidateReport {
        CandidateReport {
            name: String::new(),
            status: String::new(),
            sampled_volume_fraction: sampled,
            local_volume_fraction: local,
            c1: None,
            c2: None,
            certified_volume_fraction: None,
            error: None,
            seconds: 0.0,
        }
    }

    /// The best by the local floor first, then the best `full` by the sampled measure that are
    /// not it; ties go to the earlier candidate, and designs without measures are skipped.
    #[test]
    fn proof_order_puts_the_best_local_floor_first() {
        let r = vec![
            report(Some(0.9), Some(0.001)),
            report(None, None),
            report(Some(0.5), Some(0.2)),
            report(Some(0.8), Some(0.002)),
            report(Some(0.5), Some(0.2)),
        ];
        assert_eq!(proof_order(&r, 2), vec![2, 0, 3]);
        assert_eq!(proof_order(&r, 3), vec![2, 0, 3]);
        assert_eq!(proof_order(&r, 1), vec![2, 0]);
        assert_eq!(proof_order(&r, 0), Vec::<usize>::new());
    }
}
