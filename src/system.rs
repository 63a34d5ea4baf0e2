//! The system `x+ = f(x, u)` a user describes in JSON: loading, validation and compiled
//! evaluation. Guarantees: a `System` that loads has finite, non-empty boxes `U` and `X` (`U`
//! has no intervals exactly when there are no inputs: an autonomous system), an equilibrium
//! inside them whose residual `|f(x*, u*) − x*|` is within the stated tolerance, and
//! dynamics that parse and have a finite Jacobian at the equilibrium; every error names the file
//! and the field.

use crate::error::InputError;
use crate::expr::{self, Expr};
use crate::interval::Interval;
use crate::schema::SystemSpec;
use crate::tape::{GradScratch, Tape};
use nalgebra::{Complex, DMatrix, Schur, SVD};
use std::cell::RefCell;
use std::path::Path;

/// Relative tolerance for the equilibrium residual `|f(x*,u*) − x*|∞ ≤ tol·(1 + |x*|∞)`.
pub const EQUILIBRIUM_TOL: f64 = 1e-9;

#[derive(Clone, Debug)]
pub struct System {
    pub spec: SystemSpec,
    /// Where it was read from (for messages).
    pub file: String,
    pub n: usize,
    pub m: usize,
    pub x_eq: Vec<f64>,
    pub u_eq: Vec<f64>,
    pub input_box: Vec<Interval>,
    pub domain: Vec<Interval>,
    pub exprs: Vec<Expr>,
    /// `max_i |f_i(x*, u*) − x*_i|` in f64.
    pub equilibrium_residual: f64,
    /// Whether `image_hull` is exact: each input occurs at most once in each component, and
    /// only affinely (then interval evaluation over `U` is the exact range, up to rounding).
    pub hull_exact: bool,
    tape: Tape,
}

thread_local! {
    static SCRATCH: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
    static ISCRATCH: RefCell<Vec<Interval>> = const { RefCell::new(Vec::new()) };
    // The interval Jacobian runs in the extension's inner loop: its scratch is reused.
    static GSCRATCH: RefCell<GradScratch<Interval>> = RefCell::new(GradScratch::new());
}

fn check_box(
    file: &str,
    field: &str,
    b: &[[f64; 2]],
    len: usize,
    what: &str,
) -> Result<Vec<Interval>, InputError> {
    if b.len() != len {
        return Err(InputError::new(
            file,
            field,
            format!("has {} entries but there are {len} {what}", b.len()),
        ));
    }
    b.iter()
        .enumerate()
        .map(|(i, [lo, hi])| {
            if !lo.is_finite() || !hi.is_finite() {
                Err(InputError::new(
                    file,
                    format!("{field}[{i}]"),
                    "bounds must be finite",
                ))
            } else if lo > hi {
                Err(InputError::new(
                    file,
                    format!("{field}[{i}]"),
                    format!("empty interval [{lo}, {hi}] (lower end above upper end)"),
                ))
            } else {
                Ok(Interval::new(*lo, *hi))
            }
        })
        .collect()
}

fn check_names(
    file: &str,
    field: &str,
    names: &[String],
    taken: &mut Vec<String>,
) -> Result<(), InputError> {
    for (i, s) in names.iter().enumerate() {
        let ok = !s.is_empty()
            && s.chars()
                .next()
                .is_some_and(|c| c.is_alphabetic() || c == '_')
            && s.chars().all(|c| c.is_alphanumeric() || c == '_');
        if !ok {
            return Err(InputError::new(
                file,
                format!("{field}[{i}]"),
                format!("'{s}' is not a valid name"),
            ));
        }
        if expr::Func::from_name(s).is_some() || s == "pi" {
            return Err(InputError::new(
                file,
                format!("{field}[{i}]"),
                format!("'{s}' is reserved"),
            ));
        }
        if taken.contains(s) {
            return Err(InputError::new(
                file,
                format!("{field}[{i}]"),
                format!("'{s}' is defined twice"),
            ));
        }
        taken.push(s.clone());
    }
    Ok(())
}

/// Whether input variable `v` enters `e` at most once and only affinely: one forward pass over
/// the arena, with the per-subtree occurrence counts and answers of the operands at hand.
fn affine_once(e: &Expr, v: usize) -> bool {
    use crate::expr::{BinOp, Node};
    let nodes = e.nodes();
    let mut occ = Vec::with_capacity(nodes.len());
    let mut ok = Vec::with_capacity(nodes.len());
    for node in nodes {
        let (o, a) = match *node {
            Node::Num(_) => (0, true),
            Node::Var(i) => (usize::from(i == v), true),
            Node::Neg(a) => (occ[a], ok[a]),
            Node::Bin(op, a, b) => {
                let o: usize = occ[a] + occ[b];
                let fine = match op {
                    BinOp::Add | BinOp::Sub => o <= 1 && ok[a] && ok[b],
                    BinOp::Mul => (occ[a] == 0 && ok[b]) || (occ[b] == 0 && ok[a]),
                    BinOp::Div => occ[b] == 0 && ok[a],
                };
                (o, fine)
            }
            Node::PowI(a, _) | Node::Call1(_, a) => (occ[a], occ[a] == 0),
            Node::Pow(a, b) | Node::Call2(_, a, b) => {
                let o = occ[a] + occ[b];
                (o, o == 0)
            }
        };
        occ.push(o);
        ok.push(a);
    }
    ok[nodes.len() - 1]
}

/// The checker's limits, applied by the tool before anything is sized by the file: `n + m` at
/// most `dosverify_check::eval::MAXD` (the checker refuses larger systems, so no certificate
/// of one could pass), and each dynamics expression at most `expr::MAX_EXPR_LEN` bytes (the
/// shared parser's limit). `prefix` is the path of the system inside the file (`""` for a
/// system file, `"system."` for a model). Errors name the file and the field.
pub fn check_limits(spec: &SystemSpec, file: &str, prefix: &str) -> Result<(), InputError> {
    let (n, m) = (spec.states.len(), spec.inputs.len());
    if n + m > dosverify_check::eval::MAXD {
        return Err(InputError::new(
            file,
            format!(
                "{prefix}{}",
                if n > dosverify_check::eval::MAXD {
                    "states"
                } else {
                    "inputs"
                }
            ),
            format!(
                "{n} states and {m} inputs: n + m = {} exceeds the limit of {} (the checker's: \
                 it refuses larger systems)",
                n + m,
                dosverify_check::eval::MAXD
            ),
        ));
    }
    for (i, src) in spec.dynamics.iter().enumerate() {
        if src.len() > expr::MAX_EXPR_LEN {
            return Err(InputError::new(
                file,
                format!("{prefix}dynamics[{i}]"),
                format!(
                    "{} bytes exceed the expression limit of {} bytes (the checker's)",
                    src.len(),
                    expr::MAX_EXPR_LEN
                ),
            ));
        }
    }
    Ok(())
}

impl System {
    /// Read and validate a system file.
    pub fn load(path: &Path) -> Result<System, InputError> {
        let mut spec: SystemSpec = crate::error::read_json(path)?;
        if spec.name.is_empty() {
            // `name` is optional: the file's stem.
            spec.name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "system".into());
        }
        System::from_spec(spec, &path.display().to_string())
    }

    /// Validate a parsed description; `file` is used in messages. A system without inputs
    /// (`x+ = f(x)`, SCHEMA.md "Systems without inputs") is accepted: every stage handles
    /// `m = 0` (a domain of attraction).
    pub fn from_spec(spec: SystemSpec, file: &str) -> Result<System, InputError> {
        Self::build(spec, file, true)
    }

    /// Like `from_spec`, but a system without inputs (`x+ = f(x)`, SCHEMA.md "Systems without
    /// inputs") is accepted: `m = 0`, `U` is the single empty input. For the readers of a
    /// certificate (controller, simulation, report), which must handle domains of attraction.
    pub fn from_spec_autonomous_ok(spec: SystemSpec, file: &str) -> Result<System, InputError> {
        Self::build(spec, file, true)
    }

    fn build(spec: SystemSpec, file: &str, autonomous_ok: bool) -> Result<System, InputError> {
        // First: the name checks below are quadratic in n, the linearization n × n.
        check_limits(&spec, file, "")?;
        let n = spec.states.len();
        let m = spec.inputs.len();
        if n == 0 {
            return Err(InputError::new(
                file,
                "states",
                "at least one state is needed",
            ));
        }
        if m == 0 && !autonomous_ok {
            return Err(InputError::new(
                file,
                "inputs",
                "at least one input is needed",
            ));
        }
        if let Some(t) = spec.time_budget_s {
            if !(t.is_finite() && t > 0.0) {
                return Err(InputError::new(
                    file,
                    "time_budget_s",
                    format!("{t} must be a positive number of seconds"),
                ));
            }
        }
        let mut taken = Vec::new();
        check_names(file, "states", &spec.states, &mut taken)?;
        check_names(file, "inputs", &spec.inputs, &mut taken)?;
        for (k, v) in &spec.params {
            if taken.contains(k) {
                return Err(InputError::new(
                    file,
                    format!("params.{k}"),
                    "shadows a state or input",
                ));
            }
            if !v.is_finite() {
                return Err(InputError::new(
                    file,
                    format!("params.{k}"),
                    "must be finite",
                ));
            }
        }
        if spec.dynamics.len() != n {
            return Err(InputError::new(
                file,
                "dynamics",
                format!(
                    "has {} expressions but there are {n} states",
                    spec.dynamics.len()
                ),
            ));
        }
        let vars: Vec<String> = spec.states.iter().chain(&spec.inputs).cloned().collect();
        let mut exprs = Vec::with_capacity(n);
        for (i, src) in spec.dynamics.iter().enumerate() {
            let e = expr::parse(src, &vars, &spec.params).map_err(|e| {
                InputError::new(
                    file,
                    format!("dynamics[{i}]"),
                    format!("{e}\n{}", e.caret(src)),
                )
            })?;
            exprs.push(e);
        }
        let input_box = check_box(file, "input_box", &spec.input_box, m, "inputs")?;
        let domain = check_box(file, "domain", &spec.domain, n, "states")?;
        let (x_eq, u_eq) = match &spec.equilibrium {
            Some(eq) => (eq.x.clone(), eq.u.clone()),
            None => (vec![0.0; n], vec![0.0; m]),
        };
        if x_eq.len() != n {
            return Err(InputError::new(
                file,
                "equilibrium.x",
                format!("needs {n} entries"),
            ));
        }
        if u_eq.len() != m {
            return Err(InputError::new(
                file,
                "equilibrium.u",
                format!("needs {m} entries"),
            ));
        }
        for (i, (x, d)) in x_eq.iter().zip(&domain).enumerate() {
            if !(x.is_finite() && d.lo < *x && *x < d.hi) {
                return Err(InputError::new(
                    file,
                    format!("equilibrium.x[{i}]"),
                    format!(
                        "{x} is not in the interior of the domain [{}, {}]",
                        d.lo, d.hi
                    ),
                ));
            }
        }
        for (i, (u, b)) in u_eq.iter().zip(&input_box).enumerate() {
            if !u.is_finite() || !b.contains(*u) {
                return Err(InputError::new(
                    file,
                    format!("equilibrium.u[{i}]"),
                    format!("{u} is not in the input box [{}, {}]", b.lo, b.hi),
                ));
            }
        }
        let tape = Tape::compile(&exprs, n + m);
        let hull_exact = exprs.iter().all(|e| (n..n + m).all(|v| affine_once(e, v)));
        let mut sys = System {
            spec,
            file: file.to_string(),
            n,
            m,
            x_eq,
            u_eq,
            input_box,
            domain,
            exprs,
            equilibrium_residual: 0.0,
            hull_exact,
            tape,
        };
        let mut fx = vec![0.0; n];
        sys.step(&sys.x_eq.clone(), &sys.u_eq.clone(), &mut fx);
        let (worst, res) = fx
            .iter()
            .zip(&sys.x_eq)
            .map(|(a, b)| (a - b).abs())
            .enumerate()
            .fold(
                (0, 0.0f64),
                |(wi, w), (i, r)| {
                    if !(r <= w) {
                        (i, r)
                    } else {
                        (wi, w)
                    }
                },
            );
        let scale = 1.0 + sys.x_eq.iter().map(|x| x.abs()).fold(0.0, f64::max);
        if !res.is_finite() || res > EQUILIBRIUM_TOL * scale {
            return Err(InputError::new(
                file,
                format!("equilibrium.x[{worst}]"),
                format!(
                    "(x*, u*) is not an equilibrium: f(x*, u*) differs from x* in state \
                     component {worst} ('{}') by {res:.3e}, beyond the rounding tolerance \
                     {:.1e}·(1+|x*|∞) = {:.1e}",
                    sys.spec.states[worst],
                    EQUILIBRIUM_TOL,
                    EQUILIBRIUM_TOL * scale
                ),
            ));
        }
        sys.equilibrium_residual = res;
        // Every later stage starts from the linearization at the equilibrium (and nalgebra's
        // decompositions panic on NaN), so a derivative there that is not finite, such as that
        // of sqrt(x) at x = 0, is an input error.
        let (_, jx, ju) = sys.jacobian(&sys.x_eq, &sys.u_eq);
        let names: Vec<&String> = sys.spec.states.iter().chain(&sys.spec.inputs).collect();
        for i in 0..n {
            let row = jx[i * n..(i + 1) * n].iter().chain(&ju[i * m..(i + 1) * m]);
            if let Some((j, d)) = row.enumerate().find(|(_, d)| !d.is_finite()) {
                return Err(InputError::new(
                    file,
                    format!("dynamics[{i}]"),
                    format!(
                        "has no finite Jacobian at the equilibrium (∂f{}/∂{} evaluates to {d} \
                         at (x*, u*), e.g. sqrt or a real power at 0); the linearization there \
                         must be finite",
                        i + 1,
                        names[j]
                    ),
                ));
            }
        }
        Ok(sys)
    }

    pub fn tape(&self) -> &Tape {
        &self.tape
    }

    /// `f(x, u)` in f64; allocation-free after the first call on a thread.
    #[inline]
    pub fn step(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        SCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            let mut vars = [0.0f64; 16];
            let nv = self.n + self.m;
            if nv <= 16 {
                vars[..self.n].copy_from_slice(x);
                vars[self.n..nv].copy_from_slice(u);
                self.tape.eval(&vars[..nv], &mut s, out);
            } else {
                let v: Vec<f64> = x.iter().chain(u).copied().collect();
                self.tape.eval(&v, &mut s, out);
            }
        })
    }

    /// Batched `f(x, u)`: structure-of-arrays, `xs[i*len + b]` is state `i` of point `b`,
    /// `us[j*len + b]` input `j`, result in `out[i*len + b]`. `work` holds the variables and
    /// `scratch` the tape registers; both are reused across calls.
    pub fn step_batch(
        &self,
        xs: &[f64],
        us: &[f64],
        len: usize,
        work: &mut BatchScratch,
        out: &mut [f64],
    ) {
        work.vars.clear();
        work.vars.extend_from_slice(&xs[..self.n * len]);
        work.vars.extend_from_slice(&us[..self.m * len]);
        self.tape.eval_batch(&work.vars, len, &mut work.regs, out);
    }

    /// Interval enclosure of `f(x, u)` over boxes `x`, `u`.
    pub fn step_interval(&self, x: &[Interval], u: &[Interval], out: &mut [Interval]) {
        ISCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            let v: Vec<Interval> = x.iter().chain(u).copied().collect();
            self.tape.eval(&v, &mut s, out);
        })
    }

    /// Value and Jacobians at a point: `jx` is n×n (∂f/∂x), `ju` n×m (∂f/∂u), row-major.
    pub fn jacobian(&self, x: &[f64], u: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let nv = self.n + self.m;
        let v: Vec<f64> = x.iter().chain(u).copied().collect();
        let mut fx = vec![0.0; self.n];
        let mut jac = vec![0.0; self.n * nv];
        self.tape
            .eval_grad(&v, &mut GradScratch::new(), &mut fx, &mut jac);
        split_jac(&jac, self.n, self.m, fx)
    }

    /// Interval value and Jacobian enclosures over boxes `x`, `u` (for mean-value forms).
    pub fn jacobian_interval(
        &self,
        x: &[Interval],
        u: &[Interval],
    ) -> (Vec<Interval>, Vec<Interval>, Vec<Interval>) {
        let nv = self.n + self.m;
        let v: Vec<Interval> = x.iter().chain(u).copied().collect();
        let mut fx = vec![Interval::ZERO; self.n];
        let mut jac = vec![Interval::ZERO; self.n * nv];
        GSCRATCH.with(|g| {
            self.tape
                .eval_grad(&v, &mut g.borrow_mut(), &mut fx, &mut jac)
        });
        split_jac(&jac, self.n, self.m, fx)
    }

    /// Enclosure of the interval hull of `F{x} = f(x, U)` at a point `x` (natural interval
    /// extension over `U`). Exact up to rounding when `hull_exact` (each input enters each
    /// component once and affinely, as in the paper's examples); otherwise an over-approximation.
    pub fn image_hull(&self, x: &[f64]) -> Vec<Interval> {
        let xi: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
        let mut out = vec![Interval::ZERO; self.n];
        self.step_interval(&xi, &self.input_box, &mut out);
        out
    }

    /// Linearization at the equilibrium: `A = ∂f/∂x`, `B = ∂f/∂u` at `(x*, u*)`.
    pub fn linearization(&self) -> (DMatrix<f64>, DMatrix<f64>) {
        let (_, jx, ju) = self.jacobian(&self.x_eq, &self.u_eq);
        (
            DMatrix::from_row_slice(self.n, self.n, &jx),
            DMatrix::from_row_slice(self.n, self.m, &ju),
        )
    }

    /// Whether `x` lies in the domain box `X`.
    pub fn in_domain(&self, x: &[f64]) -> bool {
        x.iter().zip(&self.domain).all(|(v, d)| d.contains(*v))
    }

    /// Volume of `X`.
    pub fn domain_volume(&self) -> f64 {
        self.domain.iter().map(|d| d.hi - d.lo).product()
    }
}

fn split_jac<T: Copy>(jac: &[T], n: usize, m: usize, fx: Vec<T>) -> (Vec<T>, Vec<T>, Vec<T>) {
    let nv = n + m;
    let mut jx = Vec::with_capacity(n * n);
    let mut ju = Vec::with_capacity(n * m);
    for r in 0..n {
        jx.extend_from_slice(&jac[r * nv..r * nv + n]);
        ju.extend_from_slice(&jac[r * nv + n..(r + 1) * nv]);
    }
    (fx, jx, ju)
}

/// Reusable buffers for `System::step_batch`.
#[derive(Clone, Debug, Default)]
pub struct BatchScratch {
    vars: Vec<f64>,
    regs: Vec<f64>,
}

/// A power of two `c` with `c·max|a_ij| ≤ 1` (1 if the entries are already that small), so that
/// decompositions of the scaled matrix cannot overflow (`None` for non-finite entries). Scaling
/// by a power of two is exact.
fn pow2_scale<'a>(entries: impl Iterator<Item = &'a f64>) -> Option<f64> {
    let big = entries.fold(0.0f64, |s, v| s.max(v.abs()));
    if !big.is_finite() {
        return None;
    }
    if big <= 1.0 {
        return Some(1.0);
    }
    let e = big.log2().ceil() as i32;
    Some(2f64.powi(-e))
}

/// Bound on the QR / SVD sweeps (nalgebra's default is unbounded: a matrix that does not
/// converge would hang the caller).
fn max_sweeps(n: usize) -> usize {
    1000 * (n + 1)
}

/// Eigenvalues of a square matrix (complex). Hostile input cannot hang or panic here: the matrix
/// is scaled by a power of two before the Schur decomposition (undone exactly afterwards), whose
/// iterations are bounded; non-finite entries or no convergence give NaN eigenvalues.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let nan = || vec![Complex::new(f64::NAN, f64::NAN); a.nrows()];
    let Some(c) = pow2_scale(a.iter()) else {
        return nan();
    };
    match Schur::try_new(a * c, f64::EPSILON, max_sweeps(a.nrows())) {
        Some(s) => s.complex_eigenvalues().iter().map(|l| l / c).collect(),
        None => nan(),
    }
}

/// PBH test: `(A, B)` is stabilizable iff `rank [A − λI, B] = n` for every eigenvalue with
/// `|λ| ≥ 1` (discrete time). Numerical (a hint for users; the baseline proves what it uses).
/// The pair is scaled by one power of two first (`rank [cA − cλI, cB]` is the same rank, and
/// nothing overflows); if a decomposition fails the answer is `false`.
pub fn stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>) -> bool {
    let n = a.nrows();
    let m = b.ncols();
    let Some(c) = pow2_scale(a.iter().chain(b.iter())) else {
        return false;
    };
    let (a, b) = (a * c, b * c);
    let Some(schur) = Schur::try_new(a.clone(), f64::EPSILON, max_sweeps(n)) else {
        return false;
    };
    // Eigenvalues of cA are c times those of A.
    for lam in schur.complex_eigenvalues().iter().copied() {
        if !lam.norm().is_finite() {
            return false;
        }
        if lam.norm() < c * (1.0 - 1e-12) {
            continue;
        }
        let mut mat = DMatrix::<Complex<f64>>::zeros(n, n + m);
        for i in 0..n {
            for j in 0..n {
                mat[(i, j)] = Complex::new(a[(i, j)], 0.0)
                    - if i == j { lam } else { Complex::new(0.0, 0.0) };
            }
            for j in 0..m {
                mat[(i, n + j)] = Complex::new(b[(i, j)], 0.0);
            }
        }
        let Some(svd) = SVD::try_new(mat, false, false, f64::EPSILON, max_sweeps(n + m)) else {
            return false;
        };
        let sv = svd.singular_values;
        let smax = sv.iter().fold(0.0f64, |a, &s| a.max(s));
        // The unscaled test is s > 1e-10·max(smax, 1); every value here is c times larger.
        let rank = sv.iter().filter(|&&s| s > 1e-10 * smax.max(c)).count();
        if rank < n {
            return false;
        }
    }
    true
}
