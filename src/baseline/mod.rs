//! Quadratic Lyapunov baseline: the design of a linear gain `K` and `ν(x) = (x−x*)ᵀP(x−x*)`
//! (an LMI SDP, see `sdp.rs`, or LQR), after which the certifier (`certify::quadratic`) proves
//! the levels `c1` (C1) and `c2` (C2) it reports. Guarantees: the design is only a hint; every
//! level reported here was proved by `certify::quadratic::prove_ellipsoids`, which re-verifies
//! `P ≻ 0` and every leaf in interval arithmetic.

// `!(x > 0.0)` is deliberate throughout: a NaN must fail every test.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod lmi;
pub mod lqr;
pub mod sdp;

pub use crate::settings::{BaselineSettings, Design};

use crate::certify::levels::Attempt;
pub use crate::certify::quadratic::LeafCounts;
use crate::certify::quadratic::{self, EllipsoidProof};
use crate::error::CliError;
use crate::linalg;
use crate::quadratic::Quadratic;
use crate::schema::{BaselineSpec, C1Proof, Partition};
use crate::system::System;
use nalgebra::DMatrix;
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
}

/// The baseline with its proofs.
#[derive(Clone, Debug)]
pub struct BaselineResult {
    pub spec: BaselineSpec,
    /// The proofs of C1 and C2 (reused by the certifier in `dosverify run`).
    pub proof: EllipsoidProof,
    pub report: BaselineReport,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

fn ubar(sys: &System) -> Vec<f64> {
    sys.u_eq
        .iter()
        .zip(&sys.input_box)
        .map(|(u, b)| (u - b.lo).min(b.hi - u))
        .collect()
}

/// `(P, K, status)` of a design (hints).
pub type DesignHint = (Vec<Vec<f64>>, Vec<Vec<f64>>, String);

/// Design `K`, `P` (hints), with the design status string.
pub fn design(sys: &System, settings: &BaselineSettings) -> Result<DesignHint, CliError> {
    let (a, b) = sys.linearization();
    let ub = ubar(sys);
    if let Some(i) = ub.iter().position(|&v| !(v > 0.0)) {
        return Err(CliError::Failed(format!(
            "{}: the equilibrium input u*[{i}] lies on the border of U, so no linear feedback \
             keeps inputs in U near x*",
            sys.file
        )));
    }
    if !crate::system::stabilizable(&a, &b) {
        return Err(CliError::Failed(format!(
            "{}: the linearization (A, B) at the equilibrium is not stabilizable",
            sys.file
        )));
    }
    let (p, k, status) = match settings.design {
        Design::Sdp => {
            let rbox: Vec<f64> = sys
                .x_eq
                .iter()
                .zip(&sys.domain)
                .map(|(x, d)| (x - d.lo).min(d.hi - x))
                .collect();
            let d = sdp::design(&a, &b, settings.kappa_design, &ub, &rbox)
                .map_err(|e| CliError::Failed(format!("{}: {e}", sys.file)))?;
            let qinv = d.q.clone().cholesky().map(|c| c.inverse()).ok_or_else(|| {
                CliError::Failed(format!(
                    "{}: the SDP returned a Q that is not positive definite ({})",
                    sys.file, d.status
                ))
            })?;
            let k = &d.y * &qinv;
            (
                qinv,
                k,
                format!("{} in {} iterations", d.status, d.iterations),
            )
        }
        Design::Lqr => {
            let d = lqr::design(&a, &b, settings.lqr_q, settings.lqr_r, 100_000)
                .map_err(|e| CliError::Failed(format!("{}: {e}", sys.file)))?;
            // Scale P so that E_1 is the largest level where u*+Ke stays in U.
            let pinv = d.p.clone().try_inverse().ok_or_else(|| {
                CliError::Failed(format!("{}: LQR returned a singular P", sys.file))
            })?;
            let mut cu = f64::INFINITY;
            for (i, &u) in ub.iter().enumerate() {
                let ki = d.k.row(i);
                let s = (ki * &pinv * ki.transpose())[(0, 0)];
                if s > 0.0 {
                    cu = cu.min(u * u / s);
                }
            }
            let scale = if cu.is_finite() && cu > 0.0 { cu } else { 1.0 };
            (
                &d.p / scale,
                d.k.clone(),
                format!("Riccati converged in {} iterations", d.iterations),
            )
        }
    };
    let mut p = rows(&p);
    linalg::symmetrize(&mut p);
    let k = rows(&k);
    if !p.iter().chain(&k).flatten().all(|v| v.is_finite()) {
        return Err(CliError::Failed(format!(
            "{}: the design returned non-finite values",
            sys.file
        )));
    }
    Ok((p, k, status))
}

/// Design (SDP or LQR) and then the proofs of C1 and C2.
pub fn compute(sys: &System, settings: &BaselineSettings) -> Result<BaselineResult, CliError> {
    let t = Instant::now();
    let (p, k, status) = design(sys, settings)?;
    let td = t.elapsed().as_secs_f64();
    let mut r = prove_for(sys, &p, &k, settings)?;
    r.report.design_status = status;
    r.report.seconds_design = td;
    r.report.seconds_total += td;
    Ok(r)
}

/// Prove C1 and C2 for the given `P`, `K` (deterministic: same inputs, same result).
pub fn prove_for(
    sys: &System,
    p: &[Vec<f64>],
    k: &[Vec<f64>],
    settings: &BaselineSettings,
) -> Result<BaselineResult, CliError> {
    settings.validate(&sys.file)?;
    let t0 = Instant::now();
    let proof = quadratic::prove_ellipsoids(sys, p, k, settings, None)
        .map_err(|e| CliError::Failed(format!("{}: {e}", sys.file)))?;
    let f = &proof.facts;
    let c2_grid = f.c2_grid.unwrap_or(f64::NAN);
    let nu = Quadratic::at_point(p, &sys.x_eq);
    let vf = |c: f64| nu.volume_fraction(c, &sys.domain);
    let report = BaselineReport {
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
