//! Gain-synthesis SDP (`Q = P⁻¹`, `Y = KQ`) solved by Clarabel; its results are hints only (the
//! certifier re-proves everything it uses), and every failure is an [`LmiStatus`], never a panic.
//!
//! Variables `Q = Qᵀ` (`n×n`) and `Y` (`m×n`), then `K = YQ⁻¹`, `P = Q⁻¹`. Constraints:
//!
//! * decrease, for every vertex `(A_v, B_v)`: `[[(1−κ)Q, (A_vQ+B_vY)ᵀ], [A_vQ+B_vY, Q]] ⪰ 0`,
//!   i.e. `(A_v+B_vK)ᵀP(A_v+B_vK) ⪯ (1−κ)P`. The block matrix is affine in `(A, B)`, so it
//!   then holds on the whole convex hull of the vertices;
//! * inputs, for each `i`: `[[ū_i², Y_i], [Y_iᵀ, Q]] ⪰ 0`, i.e. `|K_i e| ≤ ū_i` on the ellipsoid
//!   `E = {eᵀQ⁻¹e ≤ 1}`;
//! * state box: `Q_jj ≤ r_j²`, i.e. `bbox(E) ⊆ ∏[−r_j, r_j]`;
//! * strict positivity: `Q ⪰ ε·diag(r_j²)` with `ε = 1e-6` (`E` contains the box's inscribed
//!   ellipsoid shrunk by `√ε = 1e-3`). Without it `Q = 0` would be feasible and an infeasible
//!   problem would not be reported as such.
//!
//! With `m = 0` (an autonomous system: `B_v` has no columns) only `Q`, the Lyapunov inequality
//! `A_vᵀPA_v ⪯ (1−κ)P` in its `Q`-form, the box and positivity remain.
//!
//! Objectives: [`Objective::LogDet`] maximizes `log det Q` (the ellipsoid volume) by the standard
//! conic reformulation `max Σ t_i` s.t. `[[Q, Z], [Zᵀ, diag Z]] ⪰ 0`, `Z` lower triangular,
//! `(t_i, 1, Z_ii) ∈ K_exp` (`t_i ≤ log Z_ii`); [`Objective::ShapedBox`] maximizes `t` with
//! `Q ⪰ t·diag(r_j²)` (the largest ellipsoid of the state box's shape).
//!
//! Scaling: Clarabel sees the problem in normalised coordinates `e = D ẽ`, `u = U ũ` with
//! `D = diag(r)`, `U = diag(ū)`, where the box is the unit cube and the input bounds are 1:
//! `Q̃ = D⁻¹QD⁻¹`, `Ỹ = U⁻¹YD⁻¹`, `Ã = D⁻¹AD`, `B̃ = D⁻¹BU`. Every LMI is congruent to its
//! normalised form (so feasibility is unchanged) and all data are O(1) for any box width: the
//! normalised problem, hence Clarabel's path, is the same whatever the units.
//!
//! Infeasibility is decided by a phase-1 problem when needed (see [`solve_gain`]). Clarabel runs
//! with its default settings except `verbose = false`: the normalisation makes tuning
//! unnecessary, and its default chordal decomposition matters (without it the 64-vertex 2-D
//! problem ends in `NumericalError`).
//!
//! Accuracy: the answer is an interior-point optimum, so the active constraints hold only to
//! Clarabel's tolerance (margins around `−1e-9` relative, see [`margins`]); callers that need
//! strict feasibility design with a margin (`kappa_design > kappa`) and re-prove.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    SupportedConeT::{ExponentialConeT, NonnegativeConeT, PSDTriangleConeT},
};
use nalgebra::DMatrix;
use serde::Serialize;
use std::fmt;

/// Strict positivity margin: `Q̃ ⪰ ε·I` in normalised coordinates.
pub const EPS_POSITIVE: f64 = 1e-6;

/// Outcome of a solve (Clarabel's `SolverStatus`, condensed).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LmiStatus {
    /// Solved to Clarabel's full accuracy (gaps and residuals ≤ 1e-8).
    Solved,
    /// Solved to Clarabel's reduced accuracy (gaps ≤ 5e-5, residuals ≤ 1e-4).
    AlmostSolved,
    /// No `Q`, `Y` satisfy the constraints (with `Q̃ ⪰ εI`): Clarabel's certificate of primal
    /// infeasibility, or the phase-1 optimum `t* < ε` (see [`solve_gain`]).
    Infeasible,
    /// Numerical trouble or lack of progress.
    NumericalError,
    /// Iteration (or time) limit reached.
    MaxIterations,
    /// Anything else: invalid problem data, a setup error, an unexpected solver status.
    Other(String),
}

impl LmiStatus {
    /// Whether `q`, `y` are an (approximate) optimum: `Solved` or `AlmostSolved`.
    pub fn is_solution(&self) -> bool {
        matches!(self, LmiStatus::Solved | LmiStatus::AlmostSolved)
    }

    fn from_clarabel(s: SolverStatus) -> LmiStatus {
        use SolverStatus as S;
        match s {
            S::Solved => LmiStatus::Solved,
            S::AlmostSolved => LmiStatus::AlmostSolved,
            S::PrimalInfeasible | S::AlmostPrimalInfeasible => LmiStatus::Infeasible,
            S::NumericalError | S::InsufficientProgress => LmiStatus::NumericalError,
            S::MaxIterations | S::MaxTime => LmiStatus::MaxIterations,
            other => LmiStatus::Other(format!("clarabel status {other}")),
        }
    }
}

impl fmt::Display for LmiStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LmiStatus::Solved => write!(f, "solved"),
            LmiStatus::AlmostSolved => write!(f, "almost_solved"),
            LmiStatus::Infeasible => write!(f, "infeasible"),
            LmiStatus::NumericalError => write!(f, "numerical_error"),
            LmiStatus::MaxIterations => write!(f, "max_iterations"),
            LmiStatus::Other(s) => write!(f, "other: {s}"),
        }
    }
}

/// What the solve returned. `q`, `y` are meaningful only if `status.is_solution()`; otherwise
/// they are Clarabel's last iterate (unverified) or, for `Infeasible` and invalid data, zero.
#[derive(Clone, Debug)]
pub struct LmiSolution {
    pub status: LmiStatus,
    /// `Q = P⁻¹` (`n×n`, symmetric).
    pub q: DMatrix<f64>,
    /// `Y = KQ` (`m×n`).
    pub y: DMatrix<f64>,
    /// `log det Q` (`LogDet`) or `t` of `Q ⪰ t·diag(r_j²)` (`ShapedBox`), from the solver's
    /// primal cost; NaN when there is no solution.
    pub objective: f64,
    /// Clarabel iterations, summed over the solves (the phase-1 solve included when it ran).
    pub iterations: u32,
    /// Seconds, including building the problem.
    pub solve_time: f64,
}

/// What to maximize.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// `log det Q`: the ellipsoid volume.
    LogDet,
    /// `t` with `Q ⪰ t·diag(r_j²)`: the largest ellipsoid of the state box's shape.
    ShapedBox,
}

/// The synthesis problem (see the module documentation).
#[derive(Clone, Debug)]
pub struct GainProblem<'a> {
    /// `(A_v, B_v)`, `n×n` and `n×m`; at least one.
    pub vertices: &'a [(DMatrix<f64>, DMatrix<f64>)],
    /// Decay margin in `[0, 1)`.
    pub kappa: f64,
    /// `m` input half-ranges (`> 0`).
    pub ubar: &'a [f64],
    /// `n` state half-ranges (`> 0`).
    pub rbox: &'a [f64],
    pub objective: Objective,
}

impl GainProblem<'_> {
    fn dims(&self) -> (usize, usize) {
        (self.rbox.len(), self.ubar.len())
    }

    fn validate(&self) -> Result<(), String> {
        let (n, m) = self.dims();
        if n == 0 {
            return Err("no states (rbox is empty)".into());
        }
        if self.vertices.is_empty() {
            return Err("no vertices".into());
        }
        for (v, (a, b)) in self.vertices.iter().enumerate() {
            if a.shape() != (n, n) || b.shape() != (n, m) {
                return Err(format!(
                    "vertex {v}: A is {:?} and B is {:?}, expected ({n}, {n}) and ({n}, {m})",
                    a.shape(),
                    b.shape()
                ));
            }
            if !a.iter().chain(b.iter()).all(|x| x.is_finite()) {
                return Err(format!("vertex {v} has non-finite entries"));
            }
        }
        if !(0.0..1.0).contains(&self.kappa) {
            return Err(format!("kappa = {} is not in [0, 1)", self.kappa));
        }
        let pos = |x: &f64| x.is_finite() && *x > 0.0;
        if !self.ubar.iter().all(pos) {
            return Err(format!("ubar = {:?} must be positive", self.ubar));
        }
        if !self.rbox.iter().all(pos) {
            return Err(format!("rbox = {:?} must be positive", self.rbox));
        }
        Ok(())
    }
}

/// An affine scalar `c + Σ coef·x_var`.
#[derive(Clone, Debug, Default)]
struct Aff {
    c: f64,
    t: Vec<(usize, f64)>,
}

impl Aff {
    fn konst(c: f64) -> Aff {
        Aff { c, t: Vec::new() }
    }
    fn var(k: usize) -> Aff {
        Aff {
            c: 0.0,
            t: vec![(k, 1.0)],
        }
    }
    fn scaled(mut self, s: f64) -> Aff {
        self.c *= s;
        self.t.iter_mut().for_each(|(_, v)| *v *= s);
        self
    }
    fn add(&mut self, o: Aff, s: f64) {
        self.c += s * o.c;
        self.t.extend(o.t.into_iter().map(|(k, v)| (k, s * v)));
    }
}

/// Clarabel's `Ax + s = b, s ∈ K`, built row by row from `s = aff(x)`.
struct Conic {
    ai: Vec<usize>,
    aj: Vec<usize>,
    av: Vec<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl Conic {
    fn new() -> Conic {
        Conic {
            ai: Vec::new(),
            aj: Vec::new(),
            av: Vec::new(),
            b: Vec::new(),
            cones: Vec::new(),
        }
    }
    /// One slack row `s = e`: `b = e.c`, `A = −e.t`.
    fn row(&mut self, e: Aff) {
        let r = self.b.len();
        self.b.push(e.c);
        for (k, v) in e.t {
            if v != 0.0 {
                self.ai.push(r);
                self.aj.push(k);
                self.av.push(-v);
            }
        }
    }
    fn nonneg(&mut self, es: Vec<Aff>) {
        let d = es.len();
        es.into_iter().for_each(|e| self.row(e));
        self.cones.push(NonnegativeConeT(d));
    }
    fn exp(&mut self, x: Aff, y: Aff, z: Aff) {
        self.row(x);
        self.row(y);
        self.row(z);
        self.cones.push(ExponentialConeT());
    }
    /// `M ⪰ 0` for the symmetric `d×d` matrix with upper-triangle entries `entry(i, j)`, `i ≤ j`
    /// (Clarabel's svec: the upper triangle column by column, off-diagonal entries times √2).
    fn psd(&mut self, d: usize, entry: impl Fn(usize, usize) -> Aff) {
        for j in 0..d {
            for i in 0..=j {
                let s = if i == j {
                    1.0
                } else {
                    std::f64::consts::SQRT_2
                };
                self.row(entry(i, j).scaled(s));
            }
        }
        self.cones.push(PSDTriangleConeT(d));
    }
    fn matrix(&self, nvar: usize) -> CscMatrix<f64> {
        CscMatrix::new_from_triplets(
            self.b.len(),
            nvar,
            self.ai.clone(),
            self.aj.clone(),
            self.av.clone(),
        )
    }
}

fn failure(status: LmiStatus, n: usize, m: usize, t0: std::time::Instant) -> LmiSolution {
    LmiSolution {
        status,
        q: DMatrix::zeros(n, n),
        y: DMatrix::zeros(m, n),
        objective: f64::NAN,
        iterations: 0,
        solve_time: t0.elapsed().as_secs_f64(),
    }
}

/// One OpenBLAS thread per process: Clarabel's PSD cones call LAPACK on small matrices, where
/// OpenBLAS's own threads only spin-wait against rayon's workers (measured: both cores busy
/// for 15 minutes on the 6-state quadrotor's design without progress).
fn single_blas_thread() {
    extern "C" {
        fn openblas_set_num_threads(n: std::os::raw::c_int);
    }
    static ONCE: std::sync::Once = std::sync::Once::new();
    // SAFETY: a plain C call with an integer argument, made once, before any other BLAS call of
    // this module (OpenBLAS is linked by `openblas-src`).
    ONCE.call_once(|| unsafe { openblas_set_num_threads(1) });
}

/// Solve the synthesis SDP (see the module documentation). Never panics on bad data or a
/// failed solve: those come back as a non-`Solved` status.
///
/// Infeasibility: every constraint but the box, the input bounds and `Q̃ ⪰ εI` is homogeneous
/// in `(Q, Y)`, so an infeasible problem is only ε away from a feasible one and Clarabel's
/// certificate test (relative to `bᵀz ~ ε`) is fragile there. The `ShapedBox` problem is
/// therefore solved with `t` free (always feasible: `Q = 0`, `t = 0`; bounded: `t ≤ 1`) and
/// reported `Infeasible` when its optimum `t* < ε`, which is exactly when `Q̃ ⪰ εI` cannot hold.
/// When the `LogDet` solve ends in anything but `Solved`, that phase-1 problem is solved too and
/// decides `Infeasible` (`t* < ε`); if it finds a feasible point, the `LogDet` status is kept (a
/// Clarabel `Infeasible` contradicted by phase 1 becomes `NumericalError`).
pub fn solve_gain(p: &GainProblem) -> LmiSolution {
    solve_gain_within(p, None)
}

/// `solve_gain` with a wall-clock limit (seconds) on each Clarabel solve: a solve cut by it
/// ends with the status `time_limit` (a failed candidate, never a hang).
pub fn solve_gain_within(p: &GainProblem, time_limit: Option<f64>) -> LmiSolution {
    let t0 = std::time::Instant::now();
    let (n, m) = p.dims();
    if let Err(e) = p.validate() {
        return failure(LmiStatus::Other(format!("invalid problem: {e}")), n, m, t0);
    }
    let mut s = solve_once(p, p.objective, t0, time_limit);
    let infeasible = |iterations: u32| LmiSolution {
        iterations,
        ..failure(LmiStatus::Infeasible, n, m, t0)
    };
    match p.objective {
        Objective::ShapedBox => {
            if s.status.is_solution() && !(s.objective >= EPS_POSITIVE) {
                s = infeasible(s.iterations);
            }
        }
        Objective::LogDet => {
            if s.status != LmiStatus::Solved {
                let ph = solve_once(p, Objective::ShapedBox, t0, time_limit);
                let it = s.iterations + ph.iterations;
                if ph.status.is_solution() {
                    if !(ph.objective >= EPS_POSITIVE) {
                        s = infeasible(it);
                    } else if s.status == LmiStatus::Infeasible {
                        s.status = LmiStatus::NumericalError;
                    }
                }
                s.iterations = it;
            }
        }
    }
    s.solve_time = t0.elapsed().as_secs_f64();
    s
}

/// One Clarabel solve of `p` with objective `obj` (`ShapedBox` with `t` free).
fn solve_once(
    p: &GainProblem,
    obj: Objective,
    t0: std::time::Instant,
    time_limit: Option<f64>,
) -> LmiSolution {
    let (n, m) = p.dims();
    let r = p.rbox;
    let ub = p.ubar;

    // Variables: Q̃ (upper triangle), Ỹ (row-major), then the objective's own.
    let ntri = n * (n + 1) / 2;
    let qv = |i: usize, j: usize| {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        j * (j + 1) / 2 + i
    };
    let yv = |l: usize, j: usize| ntri + l * n + j;
    let base = ntri + m * n;
    let q = |i: usize, j: usize| Aff::var(qv(i, j));
    let y = |l: usize, j: usize| Aff::var(yv(l, j));

    let mut k = Conic::new();
    // Decrease LMI per vertex, in normalised data Ã = D⁻¹AD, B̃ = D⁻¹BU.
    for (a, b) in p.vertices {
        let at = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * r[j] / r[i]);
        let bt = DMatrix::from_fn(n, m, |i, l| b[(i, l)] * ub[l] / r[i]);
        // G = ÃQ̃ + B̃Ỹ.
        let g: Vec<Vec<Aff>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        let mut e = Aff::default();
                        for kk in 0..n {
                            e.add(q(kk, j), at[(i, kk)]);
                        }
                        for l in 0..m {
                            e.add(y(l, j), bt[(i, l)]);
                        }
                        e
                    })
                    .collect()
            })
            .collect();
        k.psd(2 * n, |i, j| {
            if j < n {
                q(i, j).scaled(1.0 - p.kappa)
            } else if i < n {
                g[j - n][i].clone()
            } else {
                q(i - n, j - n)
            }
        });
    }
    // Inputs: [[1, Ỹ_l], [Ỹ_lᵀ, Q̃]] ⪰ 0.
    for l in 0..m {
        k.psd(n + 1, |i, j| {
            if j == 0 {
                Aff::konst(1.0)
            } else if i == 0 {
                y(l, j - 1)
            } else {
                q(i - 1, j - 1)
            }
        });
    }
    // Box: 1 − Q̃_jj ≥ 0.
    k.nonneg(
        (0..n)
            .map(|j| {
                let mut e = Aff::konst(1.0);
                e.add(q(j, j), -1.0);
                e
            })
            .collect(),
    );

    let nvar;
    let mut cost;
    match obj {
        Objective::LogDet => {
            // Positivity Q̃ − εI ⪰ 0.
            k.psd(n, |i, j| {
                let mut e = q(i, j);
                if i == j {
                    e.c -= EPS_POSITIVE;
                }
                e
            });
            // Z lower triangular (i ≥ j), then t.
            let zv = |i: usize, j: usize| base + i * (i + 1) / 2 + j;
            let tv = |i: usize| base + ntri + i;
            nvar = base + ntri + n;
            k.psd(2 * n, |i, j| {
                if j < n {
                    q(i, j)
                } else if i < n {
                    let c = j - n;
                    if i >= c {
                        Aff::var(zv(i, c))
                    } else {
                        Aff::default()
                    }
                } else if i == j {
                    Aff::var(zv(i - n, i - n))
                } else {
                    Aff::default()
                }
            });
            for i in 0..n {
                k.exp(Aff::var(tv(i)), Aff::konst(1.0), Aff::var(zv(i, i)));
            }
            cost = vec![0.0; nvar];
            (0..n).for_each(|i| cost[tv(i)] = -1.0);
        }
        Objective::ShapedBox => {
            let tv = base;
            nvar = base + 1;
            // Q̃ − tI ⪰ 0, t free (see `solve_gain`).
            k.psd(n, |i, j| {
                let mut e = q(i, j);
                if i == j {
                    e.add(Aff::var(tv), -1.0);
                }
                e
            });
            cost = vec![0.0; nvar];
            cost[tv] = -1.0;
        }
    }

    let a = k.matrix(nvar);
    let pm = CscMatrix::zeros((nvar, nvar));
    // Default settings except silence. The normalisation above keeps the data O(1), so
    // Clarabel's own equilibration and tolerances need no tuning.
    let settings = DefaultSettings {
        verbose: false,
        time_limit: time_limit.map_or(f64::INFINITY, |t| (t - t0.elapsed().as_secs_f64()).max(0.1)),
        ..DefaultSettings::default()
    };
    single_blas_thread();
    let mut solver = match DefaultSolver::new(&pm, &cost, &a, &k.b, &k.cones, settings) {
        Ok(s) => s,
        Err(e) => return failure(LmiStatus::Other(format!("clarabel setup: {e}")), n, m, t0),
    };
    solver.solve();
    let sol = &solver.solution;
    let status = LmiStatus::from_clarabel(sol.status);
    let iterations = sol.iterations;
    if status == LmiStatus::Infeasible || sol.x.iter().any(|v| !v.is_finite()) {
        let mut f = failure(status, n, m, t0);
        f.iterations = iterations;
        return f;
    }
    let x = &sol.x;
    // Undo the normalisation: Q = DQ̃D, Y = UỸD.
    let qm = DMatrix::from_fn(n, n, |i, j| x[qv(i, j)] * r[i] * r[j]);
    let ym = DMatrix::from_fn(m, n, |l, j| x[yv(l, j)] * ub[l] * r[j]);
    let objective = if status.is_solution() {
        match obj {
            Objective::LogDet => -sol.obj_val + 2.0 * r.iter().map(|v| v.ln()).sum::<f64>(),
            Objective::ShapedBox => -sol.obj_val,
        }
    } else {
        f64::NAN
    };
    LmiSolution {
        status,
        q: qm,
        y: ym,
        objective,
        iterations,
        solve_time: t0.elapsed().as_secs_f64(),
    }
}

/// Margins of every constraint at `(q, y)`: one `(label, value)` per decrease LMI (vertex),
/// input LMI, box row and the positivity LMI, where the value is the smallest eigenvalue of the
/// constraint's matrix in normalised coordinates divided by its largest absolute eigenvalue
/// (so `≥ 0` means satisfied, scale-free). A numerical check for tests and diagnostics, not a
/// proof.
pub fn margins(p: &GainProblem, q: &DMatrix<f64>, y: &DMatrix<f64>) -> Vec<(String, f64)> {
    let (n, m) = p.dims();
    let r = p.rbox;
    let ub = p.ubar;
    let qt = DMatrix::from_fn(n, n, |i, j| 0.5 * (q[(i, j)] + q[(j, i)]) / (r[i] * r[j]));
    let yt = DMatrix::from_fn(m, n, |l, j| y[(l, j)] / (ub[l] * r[j]));
    let rel = |mm: DMatrix<f64>| {
        let ev = mm.symmetric_eigenvalues();
        let big = ev.amax();
        if big > 0.0 {
            ev.min() / big
        } else {
            0.0
        }
    };
    let block = |tl: &DMatrix<f64>, bl: &DMatrix<f64>, br: &DMatrix<f64>| {
        let (a, b) = (tl.nrows(), br.nrows());
        let mut mm = DMatrix::zeros(a + b, a + b);
        mm.view_mut((0, 0), (a, a)).copy_from(tl);
        mm.view_mut((a, 0), (b, a)).copy_from(bl);
        mm.view_mut((0, a), (a, b)).copy_from(&bl.transpose());
        mm.view_mut((a, a), (b, b)).copy_from(br);
        mm
    };
    let mut out = Vec::new();
    for (v, (a, b)) in p.vertices.iter().enumerate() {
        let at = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * r[j] / r[i]);
        let bt = DMatrix::from_fn(n, m, |i, l| b[(i, l)] * ub[l] / r[i]);
        let g = &at * &qt + &bt * &yt;
        out.push((
            format!("decrease[{v}]"),
            rel(block(&(&qt * (1.0 - p.kappa)), &g, &qt)),
        ));
    }
    for l in 0..m {
        let one = DMatrix::from_element(1, 1, 1.0);
        let row = yt.rows(l, 1).into_owned();
        out.push((
            format!("input[{l}]"),
            rel(block(&one, &row.transpose(), &qt)),
        ));
    }
    for j in 0..n {
        out.push((format!("box[{j}]"), 1.0 - qt[(j, j)]));
    }
    out.push((
        "positive".into(),
        rel(&qt - DMatrix::identity(n, n) * EPS_POSITIVE),
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat(r: usize, c: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(r, c, v)
    }

    fn logdet(q: &DMatrix<f64>) -> f64 {
        let ch = q.clone().cholesky().expect("Q positive definite");
        2.0 * ch.l().diagonal().iter().map(|d| d.ln()).sum::<f64>()
    }

    /// Asserts every margin ≥ −1e-7 and returns how many constraints were checked.
    fn assert_feasible(p: &GainProblem, s: &LmiSolution) -> usize {
        let ms = margins(p, &s.q, &s.y);
        let (n, m) = (p.rbox.len(), p.ubar.len());
        assert_eq!(ms.len(), p.vertices.len() + m + n + 1);
        for (name, v) in &ms {
            assert!(*v >= -1e-7, "{name}: margin {v:e}");
        }
        let worst = ms.iter().map(|(_, v)| *v).fold(f64::INFINITY, f64::min);
        eprintln!(
            "{:?}: {} in {} iterations, objective {:.9}, {} margins, worst {worst:.2e}",
            p.objective,
            s.status,
            s.iterations,
            s.objective,
            ms.len()
        );
        ms.len()
    }

    /// Independent check in the original coordinates: `(A+BK)ᵀP(A+BK) ⪯ (1−κ)P` and
    /// `K_i Q K_iᵀ ≤ ū_i²` for `K = YQ⁻¹`, `P = Q⁻¹` (relative tolerance 1e-7).
    fn assert_closed_loop(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        kappa: f64,
        ub: &[f64],
        s: &LmiSolution,
    ) -> usize {
        let p = s.q.clone().try_inverse().expect("Q invertible");
        let k = &s.y * &p;
        let acl = a + b * &k;
        let d = &p * (1.0 - kappa) - acl.transpose() * &p * &acl;
        let d = (&d + d.transpose()) * 0.5;
        let ev = d.symmetric_eigenvalues();
        let scale = p.symmetric_eigenvalues().amax();
        assert!(ev.min() >= -1e-7 * scale, "closed-loop decrease: {ev}");
        let mut checked = 1;
        for (i, &u) in ub.iter().enumerate() {
            let ki = k.rows(i, 1);
            let v = (ki * &s.q * ki.transpose())[(0, 0)];
            assert!(v <= u * u * (1.0 + 1e-7), "input {i}: {v} > {}", u * u);
            checked += 1;
        }
        checked
    }

    #[test]
    fn scalar_closed_form() {
        // x+ = 1.2x + u, κ = 0.19: |1.2 + k| ≤ 0.9 needs |k| ≥ 0.3; |k|·√q ≤ ū = 0.15 gives
        // q ≤ 0.25 < r² = 1. Optimum q = 0.25, k = −0.3, y = kq = −0.075.
        let v = [(mat(1, 1, &[1.2]), mat(1, 1, &[1.0]))];
        let p = GainProblem {
            vertices: &v,
            kappa: 0.19,
            ubar: &[0.15],
            rbox: &[1.0],
            objective: Objective::LogDet,
        };
        let s = solve_gain(&p);
        assert_eq!(s.status, LmiStatus::Solved);
        assert!((s.q[(0, 0)] - 0.25).abs() < 1e-6, "q = {}", s.q);
        assert!((s.y[(0, 0)] + 0.075).abs() < 1e-6, "y = {}", s.y);
        assert!((s.objective - 0.25f64.ln()).abs() < 1e-6, "{}", s.objective);
        let c = assert_feasible(&p, &s) + assert_closed_loop(&v[0].0, &v[0].1, 0.19, &[0.15], &s);
        assert_eq!(c, 4 + 2);
    }

    #[test]
    fn diagonal_closed_form_with_mixed_scales() {
        // Decoupled: x1+ = 1.2x1 + u (box 0.1, ū = 0.015), x2+ = 0.8x2 (box 50). By the sign
        // symmetry of x2 and strict concavity of log det, Q* = diag(q1, q2) with the scalar
        // optima: q1 = min(r1², ū²/0.3²) = 0.0025, q2 = r2² = 2500 (no input needed).
        let v = [(mat(2, 2, &[1.2, 0.0, 0.0, 0.8]), mat(2, 1, &[1.0, 0.0]))];
        let p = GainProblem {
            vertices: &v,
            kappa: 0.19,
            ubar: &[0.015],
            rbox: &[0.1, 50.0],
            objective: Objective::LogDet,
        };
        let s = solve_gain(&p);
        assert_eq!(s.status, LmiStatus::Solved);
        let want = mat(2, 2, &[0.0025, 0.0, 0.0, 2500.0]);
        for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let tol = 1e-5 * (want[(i, i)] * want[(j, j)]).sqrt();
            assert!((s.q[(i, j)] - want[(i, j)]).abs() < tol, "Q = {}", s.q);
        }
        assert!((s.objective - 6.25f64.ln()).abs() < 1e-5, "{}", s.objective);
        assert!((logdet(&s.q) - 6.25f64.ln()).abs() < 1e-5);
        let c = assert_feasible(&p, &s) + assert_closed_loop(&v[0].0, &v[0].1, 0.19, &[0.015], &s);
        assert_eq!(c, 5 + 2);
    }

    #[test]
    fn paper_2d_matches_the_barrier_sdp() {
        let a = mat(2, 2, &[1.0, 0.1, 0.1, 1.1]);
        let b = mat(2, 1, &[0.0, 0.1]);
        let v = [(a.clone(), b.clone())];
        let p = GainProblem {
            vertices: &v,
            kappa: 0.03,
            ubar: &[0.5],
            rbox: &[1.0, 1.0],
            objective: Objective::LogDet,
        };
        let s = solve_gain(&p);
        assert_eq!(s.status, LmiStatus::Solved);
        let c = assert_feasible(&p, &s) + assert_closed_loop(&a, &b, 0.03, &[0.5], &s);
        assert_eq!(c, 5 + 2);
        // The hand-written log-barrier SDP this module replaced returned log det Q =
        // -2.5458404330 on the same data (177 Newton steps).
        let (ld, ld_old) = (logdet(&s.q), -2.5458404330);
        assert!(
            (ld - ld_old).abs() <= 1e-4 * ld_old.abs(),
            "{ld} vs {ld_old}"
        );
        assert!(
            (s.objective - ld).abs() <= 1e-6 * ld.abs(),
            "{} vs {ld}",
            s.objective
        );
    }

    #[test]
    fn equivariant_under_state_and_input_scaling() {
        // x = S x', u = σ u': A' = S⁻¹AS, B' = S⁻¹Bσ, r' = r/s, ū' = ū/σ, so the optimum is
        // Q' = S⁻¹QS⁻¹, Y' = σ⁻¹YS⁻¹. Boxes from 0.2 to 100 wide, inputs from 0.01 to 100.
        let a = mat(2, 2, &[1.0, 0.1, 0.1, 1.1]);
        let b = mat(2, 1, &[0.0, 0.1]);
        let base = solve_gain(&GainProblem {
            vertices: &[(a.clone(), b.clone())],
            kappa: 0.03,
            ubar: &[0.5],
            rbox: &[1.0, 1.0],
            objective: Objective::LogDet,
        });
        assert_eq!(base.status, LmiStatus::Solved);
        let mut c = 0;
        for (s1, s2, sigma) in [
            (10.0, 10.0, 1.0),
            (0.02, 0.02, 1.0),
            (0.02, 10.0, 0.01),
            (10.0, 0.02, 100.0),
        ] {
            let sm = mat(2, 2, &[s1, 0.0, 0.0, s2]);
            let si = mat(2, 2, &[1.0 / s1, 0.0, 0.0, 1.0 / s2]);
            let v = [(&si * &a * &sm, &si * &b * sigma)];
            let (rbox, ubar) = ([1.0 / s1, 1.0 / s2], [0.5 / sigma]);
            let p = GainProblem {
                vertices: &v,
                kappa: 0.03,
                ubar: &ubar,
                rbox: &rbox,
                objective: Objective::LogDet,
            };
            let s = solve_gain(&p);
            assert_eq!(s.status, LmiStatus::Solved, "{s1} {s2} {sigma}");
            c += assert_feasible(&p, &s);
            let q_back = &sm * &s.q * &sm;
            let y_back = &s.y * &sm * sigma;
            let qn = base.q.norm();
            assert!(
                (&q_back - &base.q).norm() <= 1e-6 * qn,
                "{q_back} vs {}",
                base.q
            );
            assert!(
                (&y_back - &base.y).norm() <= 1e-6 * qn,
                "{y_back} vs {}",
                base.y
            );
            let ld = s.objective + 2.0 * (s1 * s2).ln();
            assert!((ld - base.objective).abs() <= 1e-7 * base.objective.abs());
            c += 3;
        }
        assert_eq!(c, 4 * (5 + 3));
    }

    #[test]
    fn several_vertices_hold_on_the_hull() {
        // A_21 ∈ [0.1, 0.16]: two vertices; the LMI is affine in A, so the midpoint holds too.
        let b = mat(2, 1, &[0.0, 0.1]);
        let v: Vec<_> = [0.1, 0.16]
            .iter()
            .map(|&a21| (mat(2, 2, &[1.0, 0.1, a21, 1.1]), b.clone()))
            .collect();
        let p = GainProblem {
            vertices: &v,
            kappa: 0.03,
            ubar: &[0.5],
            rbox: &[1.0, 1.0],
            objective: Objective::LogDet,
        };
        let s = solve_gain(&p);
        assert_eq!(s.status, LmiStatus::Solved);
        let mut c = assert_feasible(&p, &s);
        for (a, b) in &v {
            c += assert_closed_loop(a, b, 0.03, &[0.5], &s);
        }
        c += assert_closed_loop(&mat(2, 2, &[1.0, 0.1, 0.13, 1.1]), &b, 0.03, &[0.5], &s);
        assert_eq!(c, 6 + 3 * 2);
        // Robustness costs volume: the single-vertex optimum is larger.
        let single = solve_gain(&GainProblem {
            vertices: &v[..1],
            ..p.clone()
        });
        assert_eq!(single.status, LmiStatus::Solved);
        assert!(s.objective < single.objective);
    }

    #[test]
    fn infeasible_problems_are_a_status() {
        type Case = (Vec<(DMatrix<f64>, DMatrix<f64>)>, f64, Vec<f64>);
        let cases: Vec<Case> = vec![
            // x+ = 3x, no input authority.
            (
                vec![(mat(1, 1, &[3.0]), mat(1, 1, &[0.0]))],
                0.05,
                vec![1.0],
            ),
            // Unstabilisable: the 1.2 mode is not reachable.
            (
                vec![(mat(2, 2, &[1.2, 0.0, 0.0, 0.5]), mat(2, 1, &[0.0, 1.0]))],
                0.0,
                vec![1.0],
            ),
            // Autonomous and unstable.
            (
                vec![(mat(2, 2, &[1.01, 0.0, 0.0, 0.5]), DMatrix::zeros(2, 0))],
                0.0,
                vec![],
            ),
        ];
        let mut checked = 0;
        for (v, kappa, ub) in &cases {
            let n = v[0].0.nrows();
            let rbox = vec![1.0; n];
            for objective in [Objective::LogDet, Objective::ShapedBox] {
                let s = solve_gain(&GainProblem {
                    vertices: v,
                    kappa: *kappa,
                    ubar: ub,
                    rbox: &rbox,
                    objective,
                });
                eprintln!(
                    "{objective:?} {kappa}: {} in {} iterations",
                    s.status, s.iterations
                );
                assert_eq!(s.status, LmiStatus::Infeasible, "{objective:?} {v:?}");
                assert!(!s.status.is_solution() && s.objective.is_nan());
                checked += 1;
            }
        }
        // Invalid data is a status too.
        let v = [(mat(1, 1, &[0.5]), mat(1, 1, &[1.0]))];
        let s = solve_gain(&GainProblem {
            vertices: &v,
            kappa: 1.5,
            ubar: &[1.0],
            rbox: &[1.0],
            objective: Objective::LogDet,
        });
        assert!(matches!(s.status, LmiStatus::Other(_)), "{}", s.status);
        checked += 1;
        assert_eq!(checked, 7);
    }

    #[test]
    fn autonomous_system() {
        // m = 0, A stable and diagonal: the box itself is invariant, Q* = diag(r²).
        let v = [(mat(2, 2, &[0.9, 0.0, 0.0, -0.5]), DMatrix::zeros(2, 0))];
        let p = GainProblem {
            vertices: &v,
            kappa: 0.1,
            ubar: &[],
            rbox: &[2.0, 0.5],
            objective: Objective::LogDet,
        };
        let s = solve_gain(&p);
        assert_eq!(s.status, LmiStatus::Solved);
        assert_eq!(s.y.shape(), (0, 2));
        assert!((s.objective - 1.0f64.ln()).abs() < 1e-6, "{}", s.objective);
        let mut c = assert_feasible(&p, &s) + assert_closed_loop(&v[0].0, &v[0].1, 0.1, &[], &s);
        // A non-normal stable A: only the margins (no closed form).
        let v2 = [(mat(2, 2, &[0.9, 5.0, 0.0, 0.8]), DMatrix::zeros(2, 0))];
        let p2 = GainProblem {
            vertices: &v2,
            kappa: 0.02,
            ..p.clone()
        };
        let s2 = solve_gain(&p2);
        assert_eq!(s2.status, LmiStatus::Solved);
        c += assert_feasible(&p2, &s2) + assert_closed_loop(&v2[0].0, &v2[0].1, 0.02, &[], &s2);
        assert!(
            s2.objective < s.objective - 1e-3,
            "{} vs {}",
            s2.objective,
            s.objective
        );
        assert_eq!(c, 2 * (4 + 1));
    }

    #[test]
    fn shaped_box_objective() {
        // Same decoupled system as the diagonal test: in normalised coordinates q̃1 ≤ 0.25,
        // q̃2 ≤ 1, so the largest t with Q̃ ⪰ tI is 0.25.
        let v = [(mat(2, 2, &[1.2, 0.0, 0.0, 0.8]), mat(2, 1, &[1.0, 0.0]))];
        let rbox = [0.1, 50.0];
        let p = GainProblem {
            vertices: &v,
            kappa: 0.19,
            ubar: &[0.015],
            rbox: &rbox,
            objective: Objective::ShapedBox,
        };
        let s = solve_gain(&p);
        assert_eq!(s.status, LmiStatus::Solved);
        assert!((s.objective - 0.25).abs() < 1e-6, "t = {}", s.objective);
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&rbox).map(|r| r * r));
        let dinv = d.map(|v| if v != 0.0 { 1.0 / v.sqrt() } else { 0.0 });
        let qt = &dinv * &s.q * &dinv;
        assert!(qt.symmetric_eigenvalues().min() >= 0.25 - 1e-6, "{qt}");
        let mut c =
            assert_feasible(&p, &s) + assert_closed_loop(&v[0].0, &v[0].1, 0.19, &[0.015], &s);
        // On the paper's 2-D system: feasible, and no larger than the log-det ellipsoid allows.
        let v2 = [(mat(2, 2, &[1.0, 0.1, 0.1, 1.1]), mat(2, 1, &[0.0, 0.1]))];
        let p2 = GainProblem {
            vertices: &v2,
            kappa: 0.03,
            ubar: &[0.5],
            rbox: &[1.0, 1.0],
            objective: Objective::ShapedBox,
        };
        let s2 = solve_gain(&p2);
        assert_eq!(s2.status, LmiStatus::Solved);
        assert!(s2.objective > EPS_POSITIVE && s2.objective <= 1.0);
        c += assert_feasible(&p2, &s2) + assert_closed_loop(&v2[0].0, &v2[0].1, 0.03, &[0.5], &s2);
        let ld = solve_gain(&GainProblem {
            objective: Objective::LogDet,
            ..p2.clone()
        });
        assert!(2.0 * s2.objective.ln() <= ld.objective + 1e-6);
        assert_eq!(c, 2 * (5 + 2));
    }
}
