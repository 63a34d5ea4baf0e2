//! Trajectory-sampled finite-horizon value data (paper §V-A): `W̃_Ns(x) = 1 − exp(−Ṽ)`,
//! `Ṽ = Σ_{k=0..Ns} min_j α(φ_j(k))` over `N_traj` sampled input signals from each point.
//! Guarantees: every counted state is truly reachable with inputs in `U` by a trajectory that
//! stayed in `X`, so each `min_j α` is an upper bound of the exact `inf` over that reachable set
//! (`Ṽ ≥ V_Ns`, up to f64 rounding);
//! results depend only on the seed and the point index (one ChaCha8 stream per point), never on
//! the thread count; memory is `O(N_traj_chunk · (n + m))` per worker, never `N_d × N_traj × N_s`.
//! These values are training data, not claims.
//!
//! Frozen trajectories: a trajectory whose state leaves the working domain `X` or the sane
//! range (`|x_i| > 1e6`, NaN or infinity) is frozen: it stops contributing to every later
//! `min_j`. The DOS estimated and certified is the set steerable to `x*` while staying in `X`,
//! and a state that blew up is not close to `x*` anyway. Its state is parked at `x*` only to keep
//! the batch arithmetic finite. If all trajectories of a point are frozen at some step, that
//! step's minimum is `+∞` and `W̃ = 1` (outside the DOS estimate).

use crate::quadratic::Quadratic;
use crate::schema::{AlphaSpec, BaselineSpec};
use crate::system::{BatchScratch, System};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// States with a component beyond this magnitude (or non-finite) are treated as diverged.
pub const SANE_LIMIT: f64 = 1e6;
/// Trajectories of one point are simulated in chunks of this many (bounded memory; part of the
/// deterministic RNG consumption order, so it is a constant, not a setting).
pub const CHUNK: usize = 1024;

/// How the random input signals are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputFamily {
    /// The paper's signals: `u(k)` i.i.d. uniform in `U` at every step.
    Uniform,
    /// Piecewise constant at a random corner of `U`: at each step the signal switches with
    /// probability `1/mean_dwell` (geometric dwell times), the corner redrawn at each switch
    /// (so a "switch" may keep the same corner).
    BangBang,
    /// A mixture by trajectory index `t`: `t ≡ 0 (mod 3)` bang-bang; `t ≡ 1` bang-bang until the
    /// trajectory first enters `E_c1 = {ν ≤ c1}`, then the baseline's local feedback
    /// `u* + K(x − x*)` clipped to `U` for the rest of the horizon; `t ≡ 2` i.i.d. uniform.
    /// (Handing over every trajectory loses exploration: the minimum is taken per step, so
    /// open-loop trajectories passing closer to `x*` still count; uniform inputs average out
    /// near `u*`, which is what helps right next to `x*`.)
    Hybrid,
}

impl InputFamily {
    pub fn name(&self) -> &'static str {
        match self {
            InputFamily::Uniform => "uniform",
            InputFamily::BangBang => "bang_bang",
            InputFamily::Hybrid => "hybrid",
        }
    }
}

/// Settings of the data generator.
#[derive(Clone, Debug, PartialEq)]
pub struct DataSettings {
    /// Horizon `N_s` (steps `k = 0..=N_s` are summed).
    pub n_s: usize,
    /// Sampled input signals per point, `N_traj` (≥ 1).
    pub n_traj: usize,
    pub family: InputFamily,
    /// Mean dwell time (steps, ≥ 1) of the bang-bang family.
    pub mean_dwell: f64,
}

impl Default for DataSettings {
    fn default() -> Self {
        DataSettings {
            n_s: 30,
            n_traj: 5000,
            family: InputFamily::Hybrid,
            mean_dwell: 5.0,
        }
    }
}

/// The running cost `α(x) = scale · (x−x*)ᵀ M (x−x*)` with `M = P` (`"nu"`) or `M = I`
/// (`"euclidean"`), held as the quadratic form with matrix `scale·M`.
#[derive(Clone, Debug, PartialEq)]
pub struct Alpha {
    pub spec: AlphaSpec,
    pub form: Quadratic,
}

impl Alpha {
    pub fn new(spec: &AlphaSpec, baseline: &BaselineSpec, x_eq: &[f64]) -> Result<Alpha, String> {
        let n = x_eq.len();
        if !(spec.scale.is_finite() && spec.scale > 0.0) {
            return Err(format!(
                "alpha scale must be finite and > 0, got {}",
                spec.scale
            ));
        }
        let m: Vec<Vec<f64>> = match spec.kind.as_str() {
            "nu" => {
                let p = &baseline.p;
                if p.len() != n
                    || p.iter()
                        .any(|r| r.len() != n || r.iter().any(|v| !v.is_finite()))
                {
                    return Err("baseline P is not a finite n×n matrix".into());
                }
                p.iter()
                    .map(|r| r.iter().map(|v| spec.scale * v).collect())
                    .collect()
            }
            "euclidean" => (0..n)
                .map(|i| {
                    (0..n)
                        .map(|j| if i == j { spec.scale } else { 0.0 })
                        .collect()
                })
                .collect(),
            other => {
                return Err(format!(
                    "alpha kind must be \"nu\" or \"euclidean\", got \"{other}\""
                ))
            }
        };
        Ok(Alpha {
            spec: spec.clone(),
            form: Quadratic::at_point(&m, x_eq),
        })
    }

    pub fn eval(&self, x: &[f64]) -> f64 {
        self.form.eval(x)
    }

    /// `ξ(x) = 1 − exp(−α(x))`.
    pub fn xi(&self, x: &[f64]) -> f64 {
        -(-self.eval(x)).exp_m1()
    }
}

/// `W̃ = 1 − exp(−Σ profile)` (`+∞` sums give 1).
pub fn value_from_profile(profile: &[f64]) -> f64 {
    let v: f64 = profile.iter().sum();
    if v.is_infinite() {
        1.0
    } else {
        -(-v).exp_m1()
    }
}

/// `count` points uniform in the domain box, from the stream `stream` of `seed`.
pub fn sample_domain(sys: &System, count: usize, seed: u64, stream: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    (0..count)
        .map(|_| {
            sys.domain
                .iter()
                .map(|d| d.lo + (d.hi - d.lo) * rng.gen::<f64>())
                .collect()
        })
        .collect()
}

/// The per-point RNG: stream `index` of the ChaCha8 generator keyed by `seed`.
pub fn point_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// `W̃_Ns` at every point (parallel over points; order and values independent of threads).
/// `progress` is advanced by one per finished point.
pub fn value_data(
    sys: &System,
    alpha: &Alpha,
    baseline: &BaselineSpec,
    points: &[Vec<f64>],
    settings: &DataSettings,
    seed: u64,
    progress: Option<&indicatif::ProgressBar>,
) -> Vec<f64> {
    let sim = Simulator::new(sys, alpha, baseline, settings);
    points
        .par_iter()
        .enumerate()
        .map_init(
            || sim.buffers(),
            |buf, (i, x)| {
                let mut rng = point_rng(seed, i);
                let mut prof = vec![0.0; settings.n_s + 1];
                sim.profile(x, &mut rng, buf, &mut prof);
                if let Some(p) = progress {
                    p.inc(1);
                }
                value_from_profile(&prof)
            },
        )
        .collect()
}

/// `min_j α(φ_j(k))` for `k = 0..=N_s` from one start point (for comparisons of families).
pub fn min_alpha_profile(
    sys: &System,
    alpha: &Alpha,
    baseline: &BaselineSpec,
    x0: &[f64],
    settings: &DataSettings,
    rng: &mut ChaCha8Rng,
) -> Vec<f64> {
    let sim = Simulator::new(sys, alpha, baseline, settings);
    let mut buf = sim.buffers();
    let mut prof = vec![0.0; settings.n_s + 1];
    sim.profile(x0, rng, &mut buf, &mut prof);
    prof
}

/// Precomputed data of the batched simulator.
pub struct Simulator<'a> {
    sys: &'a System,
    settings: &'a DataSettings,
    alpha: Quadratic,
    /// `1/scale` when `α = scale·ν` (then ν is read off α).
    nu_per_alpha: Option<f64>,
    /// `ν` (for the hybrid hand-over test) and its level `c1`.
    nu: Quadratic,
    c1: f64,
    /// m×n gain.
    k: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

/// Per-worker buffers (structure of arrays, `CHUNK` trajectories).
pub struct Buffers {
    xs: Vec<f64>,
    next: Vec<f64>,
    us: Vec<f64>,
    e: Vec<f64>,
    acc: Vec<f64>,
    nu: Vec<f64>,
    /// 0 for live trajectories, +inf for frozen ones.
    pen: Vec<f64>,
    feedback: Vec<bool>,
    rand: Vec<u32>,
    scratch: BatchScratch,
}

impl<'a> Simulator<'a> {
    pub fn new(
        sys: &'a System,
        alpha: &Alpha,
        baseline: &BaselineSpec,
        settings: &'a DataSettings,
    ) -> Self {
        let n = sys.n;
        let nu = if baseline.p.len() == n && baseline.p.iter().all(|r| r.len() == n) {
            Quadratic::at_point(&baseline.p, &sys.x_eq)
        } else {
            Quadratic::at_point(&vec![vec![0.0; n]; n], &sys.x_eq)
        };
        let k: Vec<f64> = baseline.k.iter().flatten().copied().collect();
        let k = if k.len() == sys.m * n {
            k
        } else {
            vec![0.0; sys.m * n]
        };
        Simulator {
            sys,
            settings,
            alpha: alpha.form.clone(),
            nu_per_alpha: (alpha.spec.kind == "nu").then(|| 1.0 / alpha.spec.scale),
            nu,
            c1: baseline.c1,
            k,
            lo: sys.input_box.iter().map(|b| b.lo).collect(),
            hi: sys.input_box.iter().map(|b| b.hi).collect(),
        }
    }

    pub fn buffers(&self) -> Buffers {
        let (n, m, l) = (self.sys.n, self.sys.m, CHUNK);
        Buffers {
            xs: vec![0.0; n * l],
            next: vec![0.0; n * l],
            us: vec![0.0; m * l],
            e: vec![0.0; n * l],
            acc: vec![0.0; l],
            nu: vec![0.0; l],
            pen: vec![0.0; l],
            feedback: vec![false; l],
            rand: vec![0; (m + 1) * l],
            scratch: BatchScratch::default(),
        }
    }

    /// Fill `prof[k] = min_j α(φ_j(k))`.
    pub fn profile(&self, x0: &[f64], rng: &mut ChaCha8Rng, b: &mut Buffers, prof: &mut [f64]) {
        let (n, m) = (self.sys.n, self.sys.m);
        let ns = self.settings.n_s;
        let x_eq = &self.sys.x_eq;
        prof[0] = self.alpha.eval(x0);
        for p in prof[1..].iter_mut() {
            *p = f64::INFINITY;
        }
        let hybrid = self.settings.family == InputFamily::Hybrid;
        let nu0 = self.nu.eval(x0);
        // Bang-bang: switch with probability 1/mean_dwell at each step (geometric dwell
        // times); the corner comes from the low bits of the same 32-bit draw.
        let p_switch = 1.0 / self.settings.mean_dwell.max(1.0);
        let thresh = (p_switch * 4294967296.0).min(4294967295.0) as u32;
        // Without inputs every trajectory from x0 is the same one: simulate it once.
        let mut remaining = if m == 0 { 1 } else { self.settings.n_traj };
        while remaining > 0 {
            let len = remaining.min(CHUNK);
            remaining -= len;
            for i in 0..n {
                b.xs[i * len..(i + 1) * len].fill(x0[i]);
                b.e[i * len..(i + 1) * len].fill(x0[i] - x_eq[i]);
            }
            b.pen[..len].fill(0.0);
            b.nu[..len].fill(nu0);
            b.feedback[..len].fill(false);
            for (step, slot) in prof.iter_mut().take(ns + 1).skip(1).enumerate() {
                // Inputs for this step.
                match self.settings.family {
                    InputFamily::Uniform => {
                        rng.fill(&mut b.rand[..m * len]);
                        for j in 0..m {
                            let (lo, hi) = (self.lo[j], self.hi[j]);
                            let w = hi - lo;
                            for (u, &r) in b.us[j * len..(j + 1) * len]
                                .iter_mut()
                                .zip(&b.rand[j * len..(j + 1) * len])
                            {
                                *u = (lo + w * (r as f64 * (1.0 / 4294967296.0))).min(hi);
                            }
                        }
                    }
                    InputFamily::BangBang | InputFamily::Hybrid => {
                        // Hybrid: one extra draw per input for every third trajectory.
                        let third = len.div_ceil(3);
                        let nr = if hybrid { len + m * third } else { len };
                        rng.fill(&mut b.rand[..nr]);
                        for j in 0..m {
                            let (lo, hi) = (self.lo[j], self.hi[j]);
                            // Branch-free so that it vectorizes.
                            let th = if step == 0 { u32::MAX } else { thresh };
                            let sh = (j % 31) as u32;
                            for (u, &r) in
                                b.us[j * len..(j + 1) * len].iter_mut().zip(&b.rand[..len])
                            {
                                let corner = if (r >> sh) & 1 == 0 { lo } else { hi };
                                *u = if r < th || step == 0 { corner } else { *u };
                            }
                            if hybrid {
                                // Every third trajectory (index ≡ 2 mod 3) is i.i.d. uniform.
                                let w = hi - lo;
                                let rr = &b.rand[len + j * third..len + (j + 1) * third];
                                for t in (2..len).step_by(3) {
                                    b.us[j * len + t] = (lo
                                        + w * (rr[t / 3] as f64 * (1.0 / 4294967296.0)))
                                        .min(hi);
                                }
                            }
                        }
                    }
                }
                if hybrid {
                    // Latch the hand-over on entering E_c1, then u = clip(u* + K(x − x*)).
                    // (`nu` is +inf for frozen trajectories.)
                    // Only trajectories with index ≡ 1 mod 3 hand over; the others keep exploring
                    // (the per-step minimum takes the best of the three sub-families).
                    for (fb, &v) in b.feedback[..len]
                        .iter_mut()
                        .zip(&b.nu[..len])
                        .skip(1)
                        .step_by(3)
                    {
                        *fb |= v <= self.c1;
                    }
                    for j in 0..m {
                        let (lo, hi) = (self.lo[j], self.hi[j]);
                        b.acc[..len].fill(self.sys.u_eq[j]);
                        for i in 0..n {
                            let kji = self.k[j * n + i];
                            for (a, &e) in b.acc[..len].iter_mut().zip(&b.e[i * len..(i + 1) * len])
                            {
                                *a += kji * e;
                            }
                        }
                        for ((u, &a), &fb) in b.us[j * len..(j + 1) * len]
                            .iter_mut()
                            .zip(&b.acc[..len])
                            .zip(&b.feedback[..len])
                        {
                            let c = a.max(lo).min(hi);
                            *u = if fb { c } else { *u };
                        }
                    }
                }
                self.sys
                    .step_batch(&b.xs, &b.us, len, &mut b.scratch, &mut b.next);
                std::mem::swap(&mut b.xs, &mut b.next);
                // Sanity: freeze diverged trajectories (`!(|v| <= L)` is also true for NaN);
                // `pen` is +inf for frozen ones, so `α + pen` drops them from the minimum.
                // A trajectory that leaves the working domain X is frozen too: the DOS we
                // estimate and certify is the set steerable to x* while staying in X.
                for i in 0..n {
                    let (dlo, dhi) = (self.sys.domain[i].lo, self.sys.domain[i].hi);
                    for (p, &v) in b.pen[..len].iter_mut().zip(&b.xs[i * len..(i + 1) * len]) {
                        *p = if v.abs() <= SANE_LIMIT && v >= dlo && v <= dhi {
                            *p
                        } else {
                            f64::INFINITY
                        };
                    }
                }
                // Park frozen states at x* (keeps the arithmetic finite) and form x − x*.
                for (i, &c) in x_eq.iter().enumerate() {
                    for ((x, e), &p) in b.xs[i * len..(i + 1) * len]
                        .iter_mut()
                        .zip(&mut b.e[i * len..(i + 1) * len])
                        .zip(&b.pen[..len])
                    {
                        let v = if p == 0.0 { *x } else { c };
                        *x = v;
                        *e = v - c;
                    }
                }
                self.alpha.eval_batch(&b.e, len, &mut b.acc);
                if hybrid {
                    match self.nu_per_alpha {
                        // α = scale·ν: reuse it (rounding differences are irrelevant here).
                        Some(f) => {
                            for (v, &a) in b.nu[..len].iter_mut().zip(&b.acc[..len]) {
                                *v = a * f;
                            }
                        }
                        None => self.nu.eval_batch(&b.e, len, &mut b.nu),
                    }
                    for (v, &p) in b.nu[..len].iter_mut().zip(&b.pen[..len]) {
                        *v += p;
                    }
                }
                // Lane-wise minimum (vectorizes; min is exact, so the order does not matter).
                let mut lanes = [f64::INFINITY; 8];
                let mut it = b.acc[..len]
                    .chunks_exact(8)
                    .zip(b.pen[..len].chunks_exact(8));
                for (a, p) in &mut it {
                    for k in 0..8 {
                        let v = a[k] + p[k];
                        lanes[k] = if v < lanes[k] { v } else { lanes[k] };
                    }
                }
                let mut mn = *slot;
                for l in lanes {
                    mn = mn.min(l);
                }
                for t in (len / 8) * 8..len {
                    mn = mn.min(b.acc[t] + b.pen[t]);
                }
                *slot = mn;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::SystemSpec;
    use rand::RngCore;

    fn sys2() -> System {
        let spec: SystemSpec = serde_json::from_str(
            r#"{"name":"t","states":["x1","x2"],"inputs":["u"],"params":{"dt":0.1},
            "dynamics":["x1 + dt*x2","x2 + dt*(x1 + x1^3 + x2 + u)"],
            "input_box":[[-0.5,0.5]],"domain":[[-1,1],[-1,1]]}"#,
        )
        .unwrap();
        System::from_spec(spec, "t").unwrap()
    }

    fn base() -> BaselineSpec {
        BaselineSpec {
            design: "test".into(),
            p: vec![vec![2.0, 0.5], vec![0.5, 1.0]],
            k: vec![vec![-3.0, -3.0]],
            c1: 0.05,
            kappa: 0.0,
            c2: 0.1,
            delta_nu: 0.0,
            c2_grid: None,
        }
    }

    fn alpha(kind: &str) -> Alpha {
        Alpha::new(
            &AlphaSpec {
                kind: kind.into(),
                scale: 0.5,
            },
            &base(),
            &[0.0, 0.0],
        )
        .unwrap()
    }

    /// Reference implementation, one trajectory at a time with `System::step`.
    fn naive(sys: &System, a: &Alpha, st: &DataSettings, x0: &[f64], seed: u64) -> Vec<f64> {
        // Uses the same RNG consumption as the uniform family with a single chunk of 1.
        let mut rng = point_rng(seed, 0);
        let mut prof = vec![f64::INFINITY; st.n_s + 1];
        prof[0] = a.eval(x0);
        let mut x = x0.to_vec();
        let mut out = vec![0.0; 2];
        for p in prof.iter_mut().skip(1) {
            let r: u32 = rng.next_u32();
            let u = -0.5 + 1.0 * (r as f64 / 4294967296.0);
            sys.step(&x, &[u], &mut out);
            x.copy_from_slice(&out);
            *p = a.eval(&x);
        }
        prof
    }

    #[test]
    fn batch_matches_naive_single_trajectory() {
        let sys = sys2();
        let a = alpha("nu");
        let st = DataSettings {
            n_s: 12,
            n_traj: 1,
            family: InputFamily::Uniform,
            mean_dwell: 5.0,
        };
        let x0 = [0.3, -0.4];
        let p = min_alpha_profile(&sys, &a, &base(), &x0, &st, &mut point_rng(9, 0));
        let q = naive(&sys, &a, &st, &x0, 9);
        for (u, v) in p.iter().zip(&q) {
            assert!((u - v).abs() <= 1e-12 * (1.0 + v.abs()), "{p:?} vs {q:?}");
        }
    }

    #[test]
    fn values_are_in_unit_interval_and_zero_at_equilibrium() {
        let sys = sys2();
        let st = DataSettings {
            n_s: 20,
            n_traj: 300,
            ..DataSettings::default()
        };
        for fam in [
            InputFamily::Uniform,
            InputFamily::BangBang,
            InputFamily::Hybrid,
        ] {
            let st = DataSettings {
                family: fam,
                ..st.clone()
            };
            let pts = vec![vec![0.0, 0.0], vec![0.1, 0.0], vec![0.9, 0.9]];
            let w = value_data(&sys, &alpha("nu"), &base(), &pts, &st, 1, None);
            assert!(w.iter().all(|v| (0.0..=1.0).contains(v)), "{w:?}");
            // From x* the hybrid family stays at x* (feedback from step 0); the others move.
            if fam == InputFamily::Hybrid {
                assert_eq!(w[0], 0.0);
            }
            // Open-loop signals cannot hold x* (only the hybrid can), so W̃(x*) > 0 for them.
            assert!(w[0] < w[2] && w[1] < w[2], "{fam:?}: {w:?}");
        }
    }

    #[test]
    fn more_trajectories_never_increase_the_minimum() {
        // Chunks after the first only lower the running minima, so Ṽ is monotone in N_traj
        // given the same stream prefix.
        let sys = sys2();
        let a = alpha("euclidean");
        let x0 = [0.5, 0.2];
        let mk = |n_traj| DataSettings {
            n_s: 15,
            n_traj,
            family: InputFamily::Uniform,
            mean_dwell: 5.0,
        };
        let p1 = min_alpha_profile(&sys, &a, &base(), &x0, &mk(CHUNK), &mut point_rng(3, 0));
        let p2 = min_alpha_profile(&sys, &a, &base(), &x0, &mk(3 * CHUNK), &mut point_rng(3, 0));
        for (u, v) in p1.iter().zip(&p2) {
            assert!(v <= u);
        }
    }

    #[test]
    fn diverging_trajectories_are_frozen() {
        // x+ = 10 x + u blows up within the horizon from x = 1: every step after the blow-up has
        // minimum +inf, so W̃ = 1 exactly, and nothing is NaN.
        let spec: SystemSpec = serde_json::from_str(
            r#"{"name":"b","states":["x"],"inputs":["u"],"dynamics":["10*x + u"],
            "input_box":[[-0.1,0.1]],"domain":[[-1,1]]}"#,
        )
        .unwrap();
        let sys = System::from_spec(spec, "b").unwrap();
        let bl = BaselineSpec {
            p: vec![vec![1.0]],
            k: vec![vec![-10.0]],
            c1: 1e-6,
            ..base()
        };
        let a = Alpha::new(
            &AlphaSpec {
                kind: "nu".into(),
                scale: 1.0,
            },
            &bl,
            &[0.0],
        )
        .unwrap();
        let st = DataSettings {
            n_s: 30,
            n_traj: 50,
            family: InputFamily::Uniform,
            mean_dwell: 5.0,
        };
        let p = min_alpha_profile(&sys, &a, &bl, &[1.0], &st, &mut point_rng(1, 0));
        assert!(p.iter().all(|v| !v.is_nan()));
        assert!(p[29].is_infinite());
        assert_eq!(value_from_profile(&p), 1.0);
    }

    #[test]
    fn deterministic_across_thread_counts() {
        let sys = sys2();
        let pts = sample_domain(&sys, 40, 5, 0);
        let st = DataSettings {
            n_s: 10,
            n_traj: 200,
            ..DataSettings::default()
        };
        let run = |k| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(k)
                .build()
                .unwrap()
                .install(|| value_data(&sys, &alpha("nu"), &base(), &pts, &st, 11, None))
        };
        let (a, b) = (run(1), run(2));
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
}
