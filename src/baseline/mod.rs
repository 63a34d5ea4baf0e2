//! Quadratic Lyapunov baseline: a linear gain `K` and `ν(x) = (x−x*)ᵀP(x−x*)` designed by an LMI
//! SDP (own log-barrier interior point, see `sdp.rs`) or LQR, then certified levels `c1` (condition C1: the linear feedback works on
//! `E_c1`, with a local box around `x*` and no hole) and `c2` (condition C2: some constant input
//! decreases `ν` by `δν` on each leaf box of the annulus `c1 ≤ ν ≤ c2`), and the paper's
//! non-formal grid `c2` for comparison. Guarantees: the design is only a hint; `prove_for`
//! re-verifies `P ≻ 0` (bitwise symmetric, interval Cholesky), `f(x*,u*) = x*` exactly, and
//! returns partitions whose every leaf satisfies its SCHEMA.md rule; it is deterministic (same
//! inputs, same levels and partitions, any thread count) unless a time limit is set.

// `!(x > 0.0)` is deliberate throughout: a NaN must fail every test. Index loops mirror the
// matrix formulas of SCHEMA.md.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod levels;
pub mod linalg;
pub mod lmi;
pub mod lqr;
pub mod sdp;

use crate::bnb::{self, Budget, Outcome};
use crate::error::{CliError, InputError};
use crate::interval::Interval;
use crate::schema::{BaselineSpec, C1Proof, Partition, SystemSpec};
use crate::system::System;
use levels::{Attempt, C2Params, Quad};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use linalg::{nu, nu_interval};

/// How `K` and `P` are designed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Design {
    /// LMI synthesis by SDP (log-barrier interior point), maximizing log det of the ellipsoid.
    Sdp,
    /// Discrete LQR (Riccati iteration), `P` scaled so that `E_1` is the input-feasible level.
    Lqr,
}

impl Design {
    pub fn name(&self) -> &'static str {
        match self {
            Design::Sdp => "sdp",
            Design::Lqr => "lqr",
        }
    }
}

/// Settings of the baseline, read from the system file's optional `"baseline"` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineSettings {
    pub design: Design,
    /// Certified decay margin of C1: `ν(f) ≤ (1−κ)ν` on `E_c1`.
    pub kappa: f64,
    /// Decay margin asked of the linearization in the SDP (must exceed `kappa`; the gap pays
    /// for the nonlinearity in the local argument).
    pub kappa_design: f64,
    /// Certified decrease of C2: `ν(f(x,u)) ≤ ν(x) − δν`; absolute if given, else
    /// `delta_nu_rel · c1` (the linear feedback decreases ν by about `κ·c1` at the inner edge
    /// of the annulus, so δν must stay well below that).
    pub delta_nu: Option<f64>,
    pub delta_nu_rel: f64,
    /// Bisection depth limit of C1 and C2 (default `10·n` and `12·n`).
    pub max_depth_c1: Option<usize>,
    pub max_depth_c2: Option<usize>,
    /// Relative back-off of each level search below its sampled hint (the non-formal grid
    /// levels), and the first step of the descending search when that fails.
    pub level_backoff: f64,
    /// Back-off of the `c1` search below its sampled hint: near the largest provable `c1` the
    /// C1 partition needs many tiny boxes (the decay margin vanishes there), and the annulus
    /// it gives up is covered by C2 anyway.
    pub c1_backoff: f64,
    /// LQR weights `Q = q·I`, `R = r·I`.
    pub lqr_q: f64,
    pub lqr_r: f64,
    /// Non-formal grid `c2`: points per state dimension (default: about 250 000 points in all)
    /// and per input dimension.
    pub grid_points: Option<usize>,
    pub grid_inputs: usize,
    /// Candidate witness inputs per input dimension (tensor grid of `U`) and the denser grid
    /// used only to give up early.
    pub witness_grid: usize,
    pub dense_grid: usize,
    /// Wall-clock limit per branch-and-bound run, seconds (breaks run-to-run identity).
    pub time_limit_s: Option<f64>,
}

impl Default for BaselineSettings {
    fn default() -> Self {
        BaselineSettings {
            design: Design::Sdp,
            kappa: 0.005,
            kappa_design: 0.03,
            delta_nu: None,
            delta_nu_rel: 1e-3,
            max_depth_c1: None,
            max_depth_c2: None,
            level_backoff: 0.02,
            c1_backoff: 0.3,
            lqr_q: 1.0,
            lqr_r: 1.0,
            grid_points: None,
            grid_inputs: 101,
            witness_grid: 11,
            dense_grid: 201,
            time_limit_s: None,
        }
    }
}

impl BaselineSettings {
    /// Parse the `"baseline"` section of a system (defaults when absent).
    pub fn from_system(sys: &System) -> Result<Self, InputError> {
        Self::from_spec(&sys.spec, &sys.file)
    }

    /// Parse the `"baseline"` section of a system description; `file` is used in messages.
    pub fn from_spec(spec: &SystemSpec, file: &str) -> Result<Self, InputError> {
        let s: BaselineSettings =
            crate::error::parse_section(spec.baseline.as_ref(), file, "baseline")?;
        s.validate(file)?;
        Ok(s)
    }

    /// Check ranges; errors name the field.
    pub fn validate(&self, file: &str) -> Result<(), InputError> {
        let err = |f: &str, m: String| Err(InputError::new(file, format!("baseline.{f}"), m));
        if !(self.kappa > 0.0 && self.kappa < 1.0) {
            return err("kappa", format!("{} must lie in (0, 1)", self.kappa));
        }
        if !(self.kappa_design > self.kappa && self.kappa_design < 1.0) {
            return err(
                "kappa_design",
                format!(
                    "{} must lie in (kappa, 1) = ({}, 1)",
                    self.kappa_design, self.kappa
                ),
            );
        }
        if let Some(d) = self.delta_nu {
            if !(d > 0.0 && d.is_finite()) {
                return err("delta_nu", format!("{d} must be positive"));
            }
        }
        if !(self.delta_nu_rel > 0.0 && self.delta_nu_rel < 1.0) {
            return err(
                "delta_nu_rel",
                format!("{} must lie in (0, 1)", self.delta_nu_rel),
            );
        }
        for (f, v) in [
            ("max_depth_c1", self.max_depth_c1),
            ("max_depth_c2", self.max_depth_c2),
        ] {
            if let Some(d) = v {
                if d == 0 || d > 200 {
                    return err(f, format!("{d} must lie in 1..=200"));
                }
            }
        }
        if !(self.level_backoff > 0.0 && self.level_backoff < 0.5) {
            return err(
                "level_backoff",
                format!("{} must lie in (0, 0.5)", self.level_backoff),
            );
        }
        if !(self.c1_backoff > 0.0 && self.c1_backoff < 1.0) {
            return err(
                "c1_backoff",
                format!("{} must lie in (0, 1)", self.c1_backoff),
            );
        }
        for (f, v) in [("lqr_q", self.lqr_q), ("lqr_r", self.lqr_r)] {
            if !(v > 0.0 && v.is_finite()) {
                return err(f, format!("{v} must be positive"));
            }
        }
        if let Some(g) = self.grid_points {
            if !(2..=100_000).contains(&g) {
                return err("grid_points", format!("{g} must lie in 2..=100000"));
            }
        }
        for (f, v) in [
            ("grid_inputs", self.grid_inputs),
            ("witness_grid", self.witness_grid),
            ("dense_grid", self.dense_grid),
        ] {
            if !(2..=100_000).contains(&v) {
                return err(f, format!("{v} must lie in 2..=100000"));
            }
        }
        if let Some(t) = self.time_limit_s {
            if !(t > 0.0 && t.is_finite()) {
                return err("time_limit_s", format!("{t} must be positive"));
            }
        }
        Ok(())
    }

    fn budget(&self, depth: usize) -> Budget {
        Budget {
            max_depth: depth,
            time_limit: self.time_limit_s.map(Duration::from_secs_f64),
            stop_on_failure: true,
        }
    }
}

/// Leaf counts of a partition.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LeafCounts {
    pub proved: u64,
    pub excluded: u64,
    pub local: u64,
    pub unknown: u64,
    pub refuted: u64,
    pub max_depth: usize,
}

impl LeafCounts {
    fn of(s: &bnb::Stats) -> Self {
        LeafCounts {
            proved: s.proved,
            excluded: s.excluded,
            local: s.local,
            unknown: s.unknown,
            refuted: s.refuted,
            max_depth: s.max_depth_reached,
        }
    }
}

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
    pub c1_proof: C1Proof,
    pub c2_proof: Partition,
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

/// Design (SDP or LQR) and then `prove_for`.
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

fn default_grid_points(n: usize) -> usize {
    match n {
        1 => 10_001,
        2 => 501,
        3 => 63,
        _ => ((250_000f64).powf(1.0 / n as f64).floor() as usize).max(3),
    }
}

/// Re-prove C1 and C2 for the given `P`, `K` (deterministic: same inputs, same result).
pub fn prove_for(
    sys: &System,
    p: &[Vec<f64>],
    k: &[Vec<f64>],
    settings: &BaselineSettings,
) -> Result<BaselineResult, CliError> {
    settings.validate(&sys.file)?;
    let t0 = Instant::now();
    let n = sys.n;
    let fail = |m: String| CliError::Failed(format!("{}: {m}", sys.file));
    if p.len() != n || p.iter().any(|r| r.len() != n) {
        return Err(fail(format!("P must be {n}×{n}")));
    }
    if k.len() != sys.m || k.iter().any(|r| r.len() != n) {
        return Err(fail(format!("K must be {}×{n}", sys.m)));
    }
    if !linalg::is_spd(p) {
        return Err(fail(
            "P is not bitwise symmetric and provably positive definite".into(),
        ));
    }
    if !k.iter().flatten().all(|v| v.is_finite()) {
        return Err(fail("K has non-finite entries".into()));
    }
    // f(x*, u*) = x* exactly in interval arithmetic (the local argument relies on it).
    let xi: Vec<Interval> = sys.x_eq.iter().map(|&v| Interval::point(v)).collect();
    let ui: Vec<Interval> = sys.u_eq.iter().map(|&v| Interval::point(v)).collect();
    let mut fe = vec![Interval::ZERO; n];
    sys.step_interval(&xi, &ui, &mut fe);
    if fe.iter().zip(&xi).any(|(a, b)| a != b) {
        return Err(fail(
            "f(x*, u*) = x* does not hold exactly in interval arithmetic, so C1 cannot be proved"
                .into(),
        ));
    }
    let q = Quad { sys, p, k };
    let kappa = settings.kappa;
    let c_dom = levels::c_domain_cap(&q);
    let c_in = levels::c_input_cap(&q);
    let c_hi = c_dom.min(c_in);
    if !(c_hi > 0.0) {
        return Err(fail(format!(
            "no level fits: bbox(E_c) ⊆ X needs c ≤ {c_dom:.3e}, inputs in U need c ≤ {c_in:.3e}"
        )));
    }
    let t = Instant::now();
    let (mut r, c_l) = levels::local_radius(&q, kappa, c_hi).ok_or_else(|| {
        fail(format!(
            "the C1 local argument fails for every local box: the closed loop has no decay \
             margin kappa = {kappa} that survives the nonlinearity (try a smaller kappa or a \
             larger kappa_design)"
        ))
    })?;
    levels::grow_local_box(&q, kappa, &mut r);
    let t_local = t.elapsed().as_secs_f64();
    let gp = settings
        .grid_points
        .unwrap_or_else(|| default_grid_points(n));

    // C1: from the sampled hint down.
    let t = Instant::now();
    let c1_hint = levels::sampled_c1(&q, kappa, c_hi, gp);
    let d1 = settings.max_depth_c1.unwrap_or(10 * n).min(200);
    let b1 = settings.budget(d1);
    let mut c1_attempts = Vec::new();
    let found = levels::level_search(
        c_l,
        c1_hint * (1.0 - settings.c1_backoff),
        settings.level_backoff,
        |c| levels::run_c1(&q, c, kappa, &r, &b1).map(|(_, o)| o),
        &mut c1_attempts,
    );
    let Some((c1, out1)) = found else {
        return Err(fail(format!(
            "C1 could not be proved even at the local level c = {c_l:.3e}"
        )));
    };
    let reg1 = levels::region_in_domain(&q, c1).expect("proved level has a region");
    let cond1 = levels::C1Cond::new(&q, c1, kappa, &r);
    let c1_partition = bnb::to_partition(&cond1, &reg1, &out1);
    let t_c1 = t.elapsed().as_secs_f64();

    // The paper's non-formal grid c2 (also the hint of the C2 search).
    let t = Instant::now();
    let c2_grid = levels::grid_c2(&q, c1, gp, settings.grid_inputs);
    let t_grid = t.elapsed().as_secs_f64();

    // C2: from the grid hint (capped by bbox(E_c2) ⊆ X) down to c1.
    let t = Instant::now();
    let d2 = settings.max_depth_c2.unwrap_or(12 * n).min(200);
    let b2 = settings.budget(d2);
    let delta_nu = settings.delta_nu.unwrap_or(settings.delta_nu_rel * c1);
    let prm = C2Params {
        c1,
        delta_nu,
        witness_grid: settings.witness_grid,
        dense_grid: settings.dense_grid,
    };
    let mut c2_attempts = Vec::new();
    let c2_hi = (c2_grid * (1.0 - settings.level_backoff)).min(c_dom);
    let found = levels::level_search(
        c1,
        c2_hi.max(c1),
        settings.level_backoff,
        |c| levels::run_c2(&q, c, &prm, &b2).map(|(_, o)| o),
        &mut c2_attempts,
    );
    let Some((c2, out2)) = found else {
        return Err(fail(format!(
            "C2 could not be proved even on the level set nu = c1 = {c1:.6e} (try a smaller \
             delta_nu than {delta_nu})"
        )));
    };
    let reg2 = levels::region_in_domain(&q, c2).expect("proved level has a region");
    let cond2 = levels::C2Cond::new(
        &q,
        c1,
        c2,
        delta_nu,
        settings.witness_grid,
        settings.dense_grid,
    );
    let c2_partition = bnb::to_partition(&cond2, &reg2, &out2);
    let t_c2 = t.elapsed().as_secs_f64();

    let vf = |c: f64| linalg::ellipsoid_volume_fraction(p, c, &sys.domain);
    let report = BaselineReport {
        design: settings.design.name().into(),
        design_status: "given".into(),
        local_radius: r.clone(),
        local_level: c_l,
        c_input_cap: c_in,
        c_domain_cap: c_dom,
        c1_sampled: c1_hint,
        c1,
        c2,
        c2_grid,
        kappa,
        delta_nu,
        volume_fraction_c1: vf(c1),
        volume_fraction_c2: vf(c2),
        volume_fraction_c2_grid: vf(c2_grid.min(c_dom)),
        c1_leaves: LeafCounts::of(&out1.stats),
        c2_leaves: LeafCounts::of(&out2.stats),
        c1_attempts,
        c2_attempts,
        seconds_design: 0.0,
        seconds_local: t_local,
        seconds_c1: t_c1,
        seconds_c2: t_c2,
        seconds_grid: t_grid,
        seconds_total: t0.elapsed().as_secs_f64(),
    };
    Ok(BaselineResult {
        spec: BaselineSpec {
            design: settings.design.name().into(),
            p: p.to_vec(),
            k: k.to_vec(),
            c1,
            kappa,
            c2,
            delta_nu,
            c2_grid: Some(c2_grid),
        },
        c1_proof: C1Proof {
            local_radius: r,
            partition: c1_partition,
        },
        c2_proof: c2_partition,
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

#[derive(clap::Args, Debug)]
pub struct BaselineArgs {
    /// System description (JSON).
    pub file: PathBuf,
    /// Write the baseline (spec, proofs, report) as JSON.
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
    /// Machine-readable report on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override the design of the system file's `baseline` section.
    #[arg(long, value_enum)]
    pub design: Option<Design>,
}

fn fmt_rows(m: &[Vec<f64>]) -> String {
    let r: Vec<String> = m
        .iter()
        .map(|row| {
            let v: Vec<String> = row.iter().map(|x| format!("{x:.6}")).collect();
            format!("[{}]", v.join(", "))
        })
        .collect();
    format!("[{}]", r.join(", "))
}

pub fn run(args: &BaselineArgs) -> Result<(), CliError> {
    let sys = System::load(&args.file)?;
    let mut settings = BaselineSettings::from_system(&sys)?;
    if let Some(d) = args.design {
        settings.design = d;
    }
    let res = compute(&sys, &settings)?;
    let rep = &res.report;
    if let Some(path) = &args.output {
        let f = BaselineFile {
            format: "dosverify-baseline",
            tool_version: crate::TOOL_VERSION,
            system: &sys.spec.name,
            baseline: &res.spec,
            c1: &res.c1_proof,
            c2: &res.c2_proof,
            report: rep,
        };
        let text = serde_json::to_string(&f).map_err(|e| CliError::Failed(e.to_string()))?;
        std::fs::write(path, text)
            .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))?;
    }
    if args.json {
        let v = serde_json::json!({"baseline": res.spec, "report": rep});
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(());
    }
    println!("system     {}  ({})", sys.spec.name, sys.file);
    println!("design     {}  ({})", rep.design, rep.design_status);
    println!("K = {}", fmt_rows(&res.spec.k));
    println!("P = {}", fmt_rows(&res.spec.p));
    println!(
        "local box  x* ± {:?}  (level {:.6})",
        rep.local_radius, rep.local_level
    );
    println!(
        "c1 = {:.6}  (kappa = {}, certified; caps: inputs {:.6}, domain {:.6})",
        rep.c1, rep.kappa, rep.c_input_cap, rep.c_domain_cap
    );
    println!(
        "c2 = {:.6}  (delta_nu = {}, certified)   grid c2 = {:.6} (non-formal)",
        rep.c2, rep.delta_nu, rep.c2_grid
    );
    println!(
        "vol/vol(X) E_c1 {:.4}  E_c2 {:.4}  E_c2(grid, capped to X) {:.4}",
        rep.volume_fraction_c1, rep.volume_fraction_c2, rep.volume_fraction_c2_grid
    );
    let lc = |l: &LeafCounts| {
        format!(
            "{} proved, {} excluded, {} local, max depth {}",
            l.proved, l.excluded, l.local, l.max_depth
        )
    };
    println!(
        "C1 leaves  {}   ({} attempts)",
        lc(&rep.c1_leaves),
        rep.c1_attempts.len()
    );
    println!(
        "C2 leaves  {}   ({} attempts)",
        lc(&rep.c2_leaves),
        rep.c2_attempts.len()
    );
    println!(
        "time       design {:.3}s  local {:.3}s  c1 {:.3}s  c2 {:.3}s  grid {:.3}s  total {:.3}s",
        rep.seconds_design,
        rep.seconds_local,
        rep.seconds_c1,
        rep.seconds_c2,
        rep.seconds_grid,
        rep.seconds_total
    );
    Ok(())
}

/// The outcome type of the level searches (re-exported for the certifier).
pub type LevelOutcome = Outcome<Vec<f64>>;
