//! Closed-loop simulation under the certified controller (or, uncertified, the greedy rule).
//! Guarantees: trajectories are deterministic (initial states from one seed, one ChaCha8 stream
//! per sample index, independent of thread count); every step records the input, the mode (with
//! the C5 layer in the extension) and whether `u ∈ U` and `x ∈ X` hold in f64; every step taken
//! in the extension `D⁺ \ D` is checked to land in `D` or in a strictly lower layer, and a step
//! that does not is reported as a violation (like leaving `X`); a controller failure ends the
//! trajectory and is reported, never hidden. Simulation is evidence, not proof: the certificate
//! is the proof.

use crate::controller::{ControlError, Controller, Mode};
use crate::error::{CliError, InputError};
use crate::schema::Certificate;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Certificate (JSON).
    pub file: PathBuf,
    /// Initial state `x1,x2,...` (repeat for several); default: `--samples` states sampled in
    /// the certified set (D, or D⁺ with an extension).
    #[arg(long = "from", value_name = "X1,X2,...")]
    pub from: Vec<String>,
    /// Number of initial states sampled in the certified set (rejection sampling) when no
    /// `--from` is given.
    #[arg(long, default_value_t = 10)]
    pub samples: usize,
    /// Steps per trajectory.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Seed of the initial-state sampler.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write every step as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Use the paper's greedy rule argmin ω(f(x,u)) over a grid of U (UNCERTIFIED).
    #[arg(long)]
    pub greedy: bool,
    /// Grid points per input dimension for --greedy.
    #[arg(long, default_value_t = 101)]
    pub grid: usize,
    /// Convergence tolerance on |x_T − x*| (Euclidean).
    #[arg(long, default_value_t = 1e-3)]
    pub tol: f64,
}

/// How inputs are chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Policy {
    /// The certificate's switching controller.
    Certified,
    /// The paper's greedy rule over `grid` points per input dimension (uncertified).
    Greedy { grid: usize },
}

/// A step of the extension that reached neither `D` nor a strictly lower C5 layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerViolation {
    /// The step `k` (from `x_k` to `x_{k+1}`; for a held witness, the hold's last step).
    pub step: usize,
    /// The layer of `x_k`.
    pub from: u32,
    /// The lowest layer of a reach leaf containing `x_{k+1}` (`None`: in no reach leaf, and
    /// not in D).
    pub to: Option<u32>,
}

impl std::fmt::Display for LayerViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.to {
            Some(l) => write!(
                f,
                "step {}: from C5 layer {} to layer {l}, not D or a lower layer",
                self.step, self.from
            ),
            None => write!(
                f,
                "step {}: from C5 layer {} to a state in neither D nor a C5 reach leaf",
                self.step, self.from
            ),
        }
    }
}

/// Steps per branch of the switching rule.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ModeCounts {
    pub linear: usize,
    pub c2: usize,
    pub c4: usize,
    /// Steps in the extension (all layers).
    pub c5: usize,
}

/// Relative to `c1`, the level of `ν` below which the contraction seen in f64 is not checked
/// (distance to `x*` about `1e-10` of `E_c1`'s radius).
pub const NU_FLOOR: f64 = 1e-20;

/// One closed-loop trajectory.
#[derive(Clone, Debug)]
pub struct Trajectory {
    /// `states[0]` is the initial state; `states.len() == inputs.len() + 1`.
    pub states: Vec<Vec<f64>>,
    pub inputs: Vec<Vec<f64>>,
    /// The mode of each input (`None` under the greedy rule).
    pub modes: Vec<Option<Mode>>,
    /// Why the controller stopped early, if it did.
    pub error: Option<String>,
    /// Every input lies in `U` (f64 comparison).
    pub inputs_in_u: bool,
    /// Every state lies in `X` (f64 comparison).
    pub states_in_x: bool,
    /// `|x_T − x*| < tol` and the controller never failed.
    pub converged: bool,
    pub final_distance: f64,
    /// First step at which `ν(x_k) ≤ c1`.
    pub steps_to_ec1: Option<usize>,
    /// What the theorem promises after that step, seen in f64: `E_c1` was reached and every later
    /// step had `ν(x_{k+1}) ≤ (1−κ)ν(x_k)` (up to a relative 1e-9 for rounding), down to
    /// `ν = NU_FLOOR·c1`: below it f64 noise in `f` dominates (the PVTOL's thrust `(u1 + u2)/m`
    /// cancels `g`, and its trajectories stall at `|x| ≈ 1e-15` where the step is noise).
    pub contracting: bool,
    /// First step at which the state is in `D` (D's controller applies); `Some(0)` for a start
    /// in `D`. Under the certified policy only.
    pub steps_to_d: Option<usize>,
    /// Extension steps whose successor was classified (D, a layer, or neither).
    pub extension_checked: usize,
    /// The extension steps that reached neither `D` nor a strictly lower layer (C5 promises
    /// none).
    pub layer_violations: Vec<LayerViolation>,
}

impl Trajectory {
    pub fn ok(&self) -> bool {
        self.error.is_none()
            && self.inputs_in_u
            && self.states_in_x
            && self.converged
            && self.layers_drop()
    }
    pub fn mode_count(&self, m: Mode) -> usize {
        self.modes.iter().filter(|x| **x == Some(m)).count()
    }
    /// Steps per branch (extension steps of every layer together).
    pub fn mode_counts(&self) -> ModeCounts {
        let mut c = ModeCounts::default();
        for m in self.modes.iter().flatten() {
            match m {
                Mode::Linear => c.linear += 1,
                Mode::EllipsoidWitness | Mode::Saturated => c.c2 += 1,
                Mode::ValueWitness | Mode::ValuePolicy => c.c4 += 1,
                Mode::Extension { .. } | Mode::ExtensionPolicy { .. } => c.c5 += 1,
            }
        }
        c
    }
    /// The C5 layer of each step (`None` in D or under the greedy rule).
    pub fn layers(&self) -> Vec<Option<u32>> {
        self.modes
            .iter()
            .map(|m| m.and_then(|m| m.layer()))
            .collect()
    }
    /// Every extension step reached `D` or a strictly lower layer.
    pub fn layers_drop(&self) -> bool {
        self.layer_violations.is_empty()
    }
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Simulate one trajectory for `steps` steps.
pub fn simulate_one(
    ctrl: &Controller,
    x0: &[f64],
    steps: usize,
    policy: Policy,
    tol: f64,
) -> Trajectory {
    let sys = &ctrl.system;
    let mut x = x0.to_vec();
    let mut t = Trajectory {
        states: vec![x.clone()],
        inputs: Vec::with_capacity(steps),
        modes: Vec::with_capacity(steps),
        error: None,
        inputs_in_u: true,
        states_in_x: sys.in_domain(&x),
        converged: false,
        final_distance: f64::NAN,
        steps_to_ec1: None,
        contracting: false,
        steps_to_d: None,
        extension_checked: 0,
        layer_violations: Vec::new(),
    };
    let mut y = vec![0.0; ctrl.n];
    // The controller's decision for the current state, when the previous step computed it.
    let mut next: Option<Result<(Vec<f64>, Mode), ControlError>> = None;
    // A C5 witness held for more steps: the input, its mode and the steps still to hold. The
    // states inside a hold need not be in D⁺; only the state after it is checked.
    let mut held: Option<(Vec<f64>, Mode, u32)> = None;
    for k in 0..steps {
        if t.steps_to_ec1.is_none() && ctrl.nu(&x) <= ctrl.c1 {
            t.steps_to_ec1 = Some(k);
        }
        let (u, mode) = match policy {
            Policy::Certified => match held.take() {
                Some((u, m, left)) => {
                    if left > 1 {
                        held = Some((u.clone(), m, left - 1));
                    }
                    // A held policy is applied at every step of its hold.
                    let u = match m {
                        Mode::ExtensionPolicy { .. } => ctrl.policy_input(&x),
                        _ => u,
                    };
                    (u, Some(m))
                }
                None => match next.take().unwrap_or_else(|| ctrl.input(&x)) {
                    Ok((u, m)) => {
                        if let Mode::Extension { hold, .. } | Mode::ExtensionPolicy { hold, .. } = m
                        {
                            if hold > 1 {
                                held = Some((u.clone(), m, hold - 1));
                            }
                        }
                        (u, Some(m))
                    }
                    Err(e) => {
                        t.error = Some(format!("step {k}: {e}"));
                        break;
                    }
                },
            },
            Policy::Greedy { grid } => (ctrl.greedy_input(&x, grid), None),
        };
        if t.steps_to_d.is_none() && mode.is_some_and(|m| m.in_d()) {
            t.steps_to_d = Some(k);
        }
        if !u.iter().zip(&sys.input_box).all(|(v, b)| b.contains(*v)) {
            t.inputs_in_u = false;
        }
        sys.step(&x, &u, &mut y);
        x.copy_from_slice(&y);
        if !sys.in_domain(&x) {
            t.states_in_x = false;
        }
        t.inputs.push(u);
        t.modes.push(mode);
        t.states.push(x.clone());
        if !x.iter().all(|v| v.is_finite()) {
            t.error = Some(format!("step {k}: the state is not finite"));
            break;
        }
        if policy == Policy::Certified && held.is_none() {
            let decision = ctrl.input(&x);
            if let Some(Mode::Extension { layer, .. } | Mode::ExtensionPolicy { layer, .. }) = mode
            {
                // C5: the witness (after its hold) maps into D or into a strictly lower layer.
                t.extension_checked += 1;
                let to = match &decision {
                    Ok((_, m)) => m.layer(),
                    Err(_) => ctrl.extension_leaf(&x).map(|(l, ..)| l),
                };
                let dropped = match &decision {
                    Ok((_, m)) => m.layer().is_none_or(|l| l < layer),
                    Err(_) => false,
                };
                if !dropped {
                    t.layer_violations.push(LayerViolation {
                        step: k,
                        from: layer,
                        to,
                    });
                }
            }
            next = Some(decision);
        }
    }
    if t.steps_to_ec1.is_none() && t.error.is_none() && ctrl.nu(&x) <= ctrl.c1 {
        t.steps_to_ec1 = Some(t.inputs.len());
    }
    if t.steps_to_d.is_none() && t.error.is_none() && policy == Policy::Certified {
        if let Some(Ok((_, m))) = &next {
            if m.in_d() {
                t.steps_to_d = Some(t.inputs.len());
            }
        }
    }
    if let (Some(k1), None) = (t.steps_to_ec1, &t.error) {
        let f = 1.0 - ctrl.kappa;
        let floor = NU_FLOOR * ctrl.c1;
        t.contracting = t.states[k1..].windows(2).all(|w| {
            let (a, b) = (ctrl.nu(&w[0]), ctrl.nu(&w[1]));
            a < floor || b <= f * a + 1e-9 * a + 1e-300
        });
    }
    t.final_distance = dist(&x, &ctrl.x_eq);
    t.converged = t.error.is_none() && t.final_distance < tol;
    t
}

/// Simulate from each initial state (in parallel; output in input order).
pub fn simulate_with(
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    steps: usize,
    policy: Policy,
    tol: f64,
) -> Vec<Trajectory> {
    x0s.par_iter()
        .map(|x0| simulate_one(ctrl, x0, steps, policy, tol))
        .collect()
}

/// Certified closed loop from each initial state, tolerance `1e-3`.
pub fn simulate(
    cert: &Certificate,
    x0s: &[Vec<f64>],
    steps: usize,
) -> Result<Vec<Trajectory>, InputError> {
    let ctrl = Controller::from_certificate(cert)?;
    Ok(simulate_with(&ctrl, x0s, steps, Policy::Certified, 1e-3))
}

/// `count` initial states drawn uniformly from `X` and kept when the certified controller has an
/// input there (`x ∈ D⁺`, which is `D` without an extension, as evaluated in f64). Sample `i`
/// uses its own ChaCha8 stream derived from `(seed, i)`; a sample that finds no state in
/// `max_tries` draws goes on with up to `max_tries` draws from the bounding box of `E_c2 ⊆ D`
/// (so a certified set too small to hit from X, as the PVTOL's `E_c2` of 4e-16 of X, still gets
/// its trajectories: then from around `E_c2`, not uniformly from D), and is skipped if those
/// fail too.
pub fn sample_initial_states(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    max_tries: usize,
) -> Vec<Vec<f64>> {
    let near: Option<Vec<crate::interval::Interval>> = ctrl.nu.bbox(ctrl.c2, 0.0).map(|b| {
        b.iter()
            .zip(&ctrl.system.domain)
            .map(|(e, d)| e.intersect(d).unwrap_or(*d))
            .collect()
    });
    sample_where(ctrl, count, seed, 0, max_tries, &|_| true, near.as_deref())
}

/// Like `sample_initial_states`, but from `D \ E_c2` (the part the neural certificate adds to
/// the ellipsoid; D's controller applies there), on streams of their own.
pub fn sample_beyond_ellipsoid(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    max_tries: usize,
) -> Vec<Vec<f64>> {
    let beyond = |x: &[f64]| ctrl.nu(x) > ctrl.c2 && ctrl.in_d(x);
    sample_where(ctrl, count, seed, 1 << 32, max_tries, &beyond, None)
}

/// Initial states in `D⁺ \ D` (the extension's reach leaves outside D), on streams of their
/// own: a reach leaf drawn with probability proportional to its volume, then a uniform point in
/// it, kept when the controller uses the extension there. Empty without an extension.
pub fn sample_extension(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    max_tries: usize,
) -> Vec<Vec<f64>> {
    let Some(idx) = &ctrl.c5_index else {
        return Vec::new();
    };
    // The reach leaves' boxes, flat (`n` intervals each: no allocation per leaf), and their
    // cumulative volumes.
    let n = idx.region.len();
    let mut boxes: Vec<[f64; 2]> = Vec::new();
    let mut cum = Vec::new();
    let mut total = 0.0;
    idx.for_each_leaf(|_, l, b| {
        if l.t == crate::schema::LeafKind::Reach {
            boxes.extend_from_slice(b);
            total += b.iter().map(|[lo, hi]| hi - lo).product::<f64>();
            cum.push(total);
        }
    });
    let count_leaves = cum.len();
    if count_leaves == 0 || total.is_nan() || total <= 0.0 {
        return Vec::new();
    }
    (0..count)
        .into_par_iter()
        .filter_map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream((2u64 << 32) + i as u64 + 1);
            for _ in 0..max_tries {
                let r = rng.gen_range(0.0..total);
                let j = cum.partition_point(|c| *c <= r).min(count_leaves - 1);
                let x: Vec<f64> = boxes[j * n..(j + 1) * n]
                    .iter()
                    .map(|[lo, hi]| rng.gen_range(*lo..=*hi))
                    .collect();
                if matches!(
                    ctrl.input(&x),
                    Ok((_, Mode::Extension { .. } | Mode::ExtensionPolicy { .. }))
                ) {
                    return Some(x);
                }
            }
            None
        })
        .collect()
}

/// Initial states for figures. Without an extension: half from `D \ E_c2` (so the C4
/// witnesses show), the rest from all of `D`. With one: a third (rounded up) from `D⁺ \ D` (so
/// the C5 witnesses show), half of the others from `D \ E_c2`, the rest from all of `D⁺`. A
/// part that yields too few states leaves its share to the next.
pub fn sample_for_report(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    max_tries: usize,
) -> Vec<Vec<f64>> {
    let mut xs = if ctrl.has_extension() {
        sample_extension(ctrl, count.div_ceil(3), seed, max_tries)
    } else {
        Vec::new()
    };
    let beyond = (count - xs.len()) / 2;
    xs.extend(sample_beyond_ellipsoid(ctrl, beyond, seed, max_tries));
    let rest = count - xs.len();
    xs.extend(sample_initial_states(ctrl, rest, seed, max_tries));
    xs
}

fn sample_where(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    stream0: u64,
    max_tries: usize,
    pred: &(dyn Fn(&[f64]) -> bool + Sync),
    fallback: Option<&[crate::interval::Interval]>,
) -> Vec<Vec<f64>> {
    let dom = &ctrl.system.domain;
    (0..count)
        .into_par_iter()
        .filter_map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(stream0 + i as u64 + 1);
            for b in std::iter::once(&dom[..]).chain(fallback) {
                for _ in 0..max_tries {
                    let x: Vec<f64> = b.iter().map(|b| rng.gen_range(b.lo..=b.hi)).collect();
                    if pred(&x) && ctrl.input(&x).is_ok() {
                        return Some(x);
                    }
                }
            }
            None
        })
        .collect()
}

/// Parse `x1,x2,...` with `n` entries.
pub fn parse_state(s: &str, n: usize) -> Result<Vec<f64>, String> {
    let v: Result<Vec<f64>, _> = s.split(',').map(|t| t.trim().parse::<f64>()).collect();
    let v = v.map_err(|e| format!("'{s}' is not a comma-separated list of numbers ({e})"))?;
    if v.len() != n {
        return Err(format!(
            "'{s}' has {} components but the system has {n} states",
            v.len()
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{s}' has a non-finite component"));
    }
    Ok(v)
}

/// CSV: one row per (trajectory, step): `traj,k,x..,u..,mode,nu,omega` (`u`, `mode` empty on the
/// last state; the mode of an extension step names its layer, `c5_witness_layer_3`; a system
/// without inputs has no `u` columns).
pub fn to_csv(ctrl: &Controller, trajs: &[Trajectory]) -> String {
    let spec = &ctrl.system.spec;
    let mut s = String::from("traj,k");
    for name in spec.states.iter().chain(&spec.inputs) {
        s.push(',');
        s.push_str(name);
    }
    s.push_str(",mode,nu,omega\n");
    for (ti, t) in trajs.iter().enumerate() {
        for (k, x) in t.states.iter().enumerate() {
            let _ = write!(s, "{ti},{k}");
            for v in x {
                let _ = write!(s, ",{v}");
            }
            match t.inputs.get(k) {
                Some(u) => {
                    for v in u {
                        let _ = write!(s, ",{v}");
                    }
                }
                None => s.push_str(&",".repeat(ctrl.m)),
            }
            let mode = match t.modes.get(k) {
                Some(Some(m)) => m.label(),
                Some(None) => "greedy".to_string(),
                None => String::new(),
            };
            let _ = writeln!(s, ",{mode},{},{}", ctrl.nu(x), ctrl.omega(x));
        }
    }
    s
}

/// Write `to_csv` to `path`.
pub fn write_csv(path: &Path, ctrl: &Controller, trajs: &[Trajectory]) -> Result<(), CliError> {
    std::fs::write(path, to_csv(ctrl, trajs))
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))
}

fn fmt_vec(v: &[f64]) -> String {
    let s: Vec<String> = v.iter().map(|x| format!("{x:+.4}")).collect();
    format!("({})", s.join(", "))
}

/// A plain-text table of the trajectories: steps per mode (`c5` = extension steps, `L0` = the
/// starting C5 layer), steps to D and to `E_c1`, and the f64 checks (`L↓`: every extension step
/// reached D or a lower layer).
pub fn table(trajs: &[Trajectory]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>4}  {:<28} {:>5} {:>5} {:>5} {:>5} {:>3} {:>4} {:>6} {:>11}  {:>3} {:>3} {:>3} {:>3} {:>5}",
        "#", "x0", "lin", "c2", "c4", "c5", "L0", "→D", "→E_c1", "|x_T−x*|", "u∈U", "x∈X", "L↓",
        "ν↓", "conv"
    );
    let yn = |b: bool| if b { "yes" } else { "NO" };
    let opt = |k: Option<usize>| k.map(|k| k.to_string()).unwrap_or_else(|| "-".into());
    for (i, t) in trajs.iter().enumerate() {
        let c = t.mode_counts();
        let l0 = t
            .modes
            .first()
            .and_then(|m| m.and_then(|m| m.layer()))
            .map(|l| l.to_string())
            .unwrap_or_else(|| "-".into());
        let _ = writeln!(
            s,
            "{:>4}  {:<28} {:>5} {:>5} {:>5} {:>5} {:>3} {:>4} {:>6} {:>11.3e}  {:>3} {:>3} {:>3} {:>3} {:>5}",
            i,
            fmt_vec(&t.states[0]),
            c.linear,
            c.c2,
            c.c4,
            c.c5,
            l0,
            opt(t.steps_to_d),
            opt(t.steps_to_ec1),
            t.final_distance,
            yn(t.inputs_in_u),
            yn(t.states_in_x),
            yn(t.layers_drop()),
            yn(t.contracting),
            yn(t.converged)
        );
        if let Some(v) = t.layer_violations.first() {
            let more = t.layer_violations.len() - 1;
            let _ = write!(s, "      C5 violation: {v}");
            if more > 0 {
                let _ = write!(s, " (and {more} more)");
            }
            s.push('\n');
        }
        if let Some(e) = &t.error {
            let _ = writeln!(s, "      stopped: {e}");
        }
    }
    s
}

pub fn run(args: &SimulateArgs) -> Result<(), CliError> {
    let file = args.file.display().to_string();
    let cert: crate::partition::Cert = crate::error::read_json(&args.file)?;
    let ctrl = Controller::from_certificate_named(&cert, &file)?;
    if args.steps == 0 {
        return Err(InputError::new("command line", "--steps", "must be at least 1").into());
    }
    if !(args.tol > 0.0 && args.tol.is_finite()) {
        return Err(InputError::new("command line", "--tol", "must be positive").into());
    }
    if args.greedy && args.grid < 2 {
        return Err(InputError::new("command line", "--grid", "must be at least 2").into());
    }
    let x0s: Vec<Vec<f64>> = if args.from.is_empty() {
        if args.samples == 0 {
            return Err(InputError::new("command line", "--samples", "must be at least 1").into());
        }
        let xs = sample_initial_states(&ctrl, args.samples, args.seed, 100_000);
        if xs.is_empty() {
            return Err(CliError::Failed(format!(
                "no initial state in the certified set {} was found by sampling X",
                ctrl.set_name()
            )));
        }
        xs
    } else {
        args.from
            .iter()
            .map(|s| parse_state(s, ctrl.n))
            .collect::<Result<_, _>>()
            .map_err(|e| InputError::new("command line", "--from", e))?
    };
    let policy = if args.greedy {
        Policy::Greedy { grid: args.grid }
    } else {
        Policy::Certified
    };
    let trajs = simulate_with(&ctrl, &x0s, args.steps, policy, args.tol);
    if ctrl.m == 0 {
        println!("system without inputs: x+ = f(x) (the modes name the condition that applies)");
    } else if args.greedy {
        println!(
            "policy: greedy argmin ω(f(x,u)) over a {}-point grid per input (UNCERTIFIED)",
            args.grid
        );
    } else {
        println!(
            "policy: certified switching controller (lin = u*+K(x−x*), c2/c4/c5 = leaf witnesses)"
        );
    }
    print!("{}", table(&trajs));
    let good = trajs.iter().filter(|t| t.ok()).count();
    println!(
        "{good}/{} trajectories converged (|x_T−x*| < {:e}) with inputs in U and states in X",
        trajs.len(),
        args.tol
    );
    let checked: usize = trajs.iter().map(|t| t.extension_checked).sum();
    if checked > 0 {
        let bad: usize = trajs.iter().map(|t| t.layer_violations.len()).sum();
        println!(
            "{} of {checked} extension steps reached D or a lower C5 layer",
            checked - bad
        );
    }
    if let Some(p) = &args.csv {
        write_csv(p, &ctrl, &trajs)?;
        println!("wrote {}", p.display());
    }
    if !args.greedy && args.from.is_empty() && good < trajs.len() {
        // Sampled states are in D⁺, where the certificate promises convergence: a failure is a
        // finding (f64 rounding at a level set, too few steps, or a certificate that does not
        // pass the checker), so the command says so by its exit code.
        return Err(CliError::Failed(format!(
            "{} of {} trajectories from {} did not converge within {} steps",
            trajs.len() - good,
            trajs.len(),
            ctrl.set_name(),
            args.steps
        )));
    }
    Ok(())
}
