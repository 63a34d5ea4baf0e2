//! Closed-loop simulation under the certified controller (or, uncertified, the greedy rule).
//! Guarantees: trajectories are deterministic (initial states from one seed, one ChaCha8 stream
//! per sample index, independent of thread count); every step records the input, the mode and
//! whether `u ∈ U` and `x ∈ X` hold in f64; a controller failure ends the trajectory and is
//! reported, never hidden. Simulation is evidence, not proof: the certificate is the proof.

use crate::controller::{Controller, Mode};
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
    /// Initial state `x1,x2,...` (repeat for several); default: `--samples` states sampled in D.
    #[arg(long = "from", value_name = "X1,X2,...")]
    pub from: Vec<String>,
    /// Number of initial states sampled in D (rejection sampling) when no `--from` is given.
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
    /// step had `ν(x_{k+1}) ≤ (1−κ)ν(x_k)` (up to a relative 1e-9 for rounding).
    pub contracting: bool,
}

impl Trajectory {
    pub fn ok(&self) -> bool {
        self.error.is_none() && self.inputs_in_u && self.states_in_x && self.converged
    }
    pub fn mode_count(&self, m: Mode) -> usize {
        self.modes.iter().filter(|x| **x == Some(m)).count()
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
    };
    let mut y = vec![0.0; ctrl.n];
    for k in 0..steps {
        if t.steps_to_ec1.is_none() && ctrl.nu(&x) <= ctrl.c1 {
            t.steps_to_ec1 = Some(k);
        }
        let (u, mode) = match policy {
            Policy::Certified => match ctrl.input(&x) {
                Ok((u, m)) => (u, Some(m)),
                Err(e) => {
                    t.error = Some(format!("step {k}: {e}"));
                    break;
                }
            },
            Policy::Greedy { grid } => (ctrl.greedy_input(&x, grid), None),
        };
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
    }
    if t.steps_to_ec1.is_none() && t.error.is_none() && ctrl.nu(&x) <= ctrl.c1 {
        t.steps_to_ec1 = Some(t.inputs.len());
    }
    if let (Some(k1), None) = (t.steps_to_ec1, &t.error) {
        let f = 1.0 - ctrl.kappa;
        t.contracting = t.states[k1..].windows(2).all(|w| {
            let (a, b) = (ctrl.nu(&w[0]), ctrl.nu(&w[1]));
            b <= f * a + 1e-9 * a + 1e-300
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
/// input there (`x ∈ D`, as evaluated in f64). Sample `i` uses its own ChaCha8 stream derived
/// from `(seed, i)`; a sample that finds no state in `max_tries` draws is skipped.
pub fn sample_initial_states(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    max_tries: usize,
) -> Vec<Vec<f64>> {
    sample_where(ctrl, count, seed, 0, max_tries, &|_| true)
}

/// Like `sample_initial_states`, but from `D \ E_c2` (the part the neural certificate adds to
/// the ellipsoid), on streams of their own.
pub fn sample_beyond_ellipsoid(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    max_tries: usize,
) -> Vec<Vec<f64>> {
    sample_where(ctrl, count, seed, 1 << 32, max_tries, &|x| {
        ctrl.nu(x) > ctrl.c2
    })
}

/// Initial states for figures: half from `D \ E_c2` (so the C4 witnesses show), the rest from
/// all of `D`; if `D \ E_c2` yields nothing, all from `D`.
pub fn sample_for_report(
    ctrl: &Controller,
    count: usize,
    seed: u64,
    max_tries: usize,
) -> Vec<Vec<f64>> {
    let mut xs = sample_beyond_ellipsoid(ctrl, count / 2, seed, max_tries);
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
) -> Vec<Vec<f64>> {
    let dom = &ctrl.system.domain;
    (0..count)
        .into_par_iter()
        .filter_map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(stream0 + i as u64 + 1);
            for _ in 0..max_tries {
                let x: Vec<f64> = dom.iter().map(|b| rng.gen_range(b.lo..=b.hi)).collect();
                if pred(&x) && ctrl.input(&x).is_ok() {
                    return Some(x);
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
/// last state).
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
                Some(Some(m)) => m.name(),
                Some(None) => "greedy",
                None => "",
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

/// A plain-text table of the trajectories.
pub fn table(trajs: &[Trajectory]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>4}  {:<28} {:>6} {:>6} {:>6} {:>8} {:>11}  {:>3} {:>3} {:>3} {:>5}",
        "#", "x0", "lin", "c2", "c4", "→E_c1", "|x_T−x*|", "u∈U", "x∈X", "ν↓", "conv"
    );
    let yn = |b: bool| if b { "yes" } else { "NO" };
    for (i, t) in trajs.iter().enumerate() {
        let _ = writeln!(
            s,
            "{:>4}  {:<28} {:>6} {:>6} {:>6} {:>8} {:>11.3e}  {:>3} {:>3} {:>3} {:>5}",
            i,
            fmt_vec(&t.states[0]),
            t.mode_count(Mode::Linear),
            t.mode_count(Mode::EllipsoidWitness),
            t.mode_count(Mode::ValueWitness),
            t.steps_to_ec1
                .map(|k| k.to_string())
                .unwrap_or_else(|| "-".into()),
            t.final_distance,
            yn(t.inputs_in_u),
            yn(t.states_in_x),
            yn(t.contracting),
            yn(t.converged)
        );
        if let Some(e) = &t.error {
            let _ = writeln!(s, "      stopped: {e}");
        }
    }
    s
}

pub fn run(args: &SimulateArgs) -> Result<(), CliError> {
    let file = args.file.display().to_string();
    let cert: Certificate = crate::error::read_json(&args.file)?;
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
            return Err(CliError::Failed(
                "no initial state in the certified set D was found by sampling X".into(),
            ));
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
    if args.greedy {
        println!(
            "policy: greedy argmin ω(f(x,u)) over a {}-point grid per input (UNCERTIFIED)",
            args.grid
        );
    } else {
        println!(
            "policy: certified switching controller (lin = u*+K(x−x*), c2/c4 = leaf witnesses)"
        );
    }
    print!("{}", table(&trajs));
    let good = trajs.iter().filter(|t| t.ok()).count();
    println!(
        "{good}/{} trajectories converged (|x_T−x*| < {:e}) with inputs in U and states in X",
        trajs.len(),
        args.tol
    );
    if let Some(p) = &args.csv {
        write_csv(p, &ctrl, &trajs)?;
        println!("wrote {}", p.display());
    }
    if !args.greedy && args.from.is_empty() && good < trajs.len() {
        // Sampled states are in D, where the certificate promises convergence: a failure is a
        // finding (f64 rounding at a level set, too few steps, or a certificate that does not
        // pass the checker), so the command says so by its exit code.
        return Err(CliError::Failed(format!(
            "{} of {} trajectories from D did not converge within {} steps",
            trajs.len() - good,
            trajs.len(),
            args.steps
        )));
    }
    Ok(())
}
