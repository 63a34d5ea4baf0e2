//! Building and training the policy (SCHEMA.md "The policy"). The network starts as the
//! saturated linear feedback of the baseline, exactly (`π̃(x) = K(x − x*)` carried by ReLU pairs,
//! `relu(a) − relu(−a) = a`, beside a residual part whose output weights start at zero), so the
//! untrained policy is `clamp_U(u* + K(x − x*))`, which C2's matrix argument already certifies
//! on `E_cm`. Training then fits the residual to the value function (imitation of the greedy
//! input `argmin_u ω(f(x, u))` outside `E_c2`, of the feedback inside, plus the penalty
//! `max(0, ω(f(x, π(x))) − ω(x) + δ)²` on the band), and the trained network is kept only if it
//! brings at least as many sampled states into `E_c1` as the feedback does. Nothing here is a
//! proof: the certifier proves what the policy does.

use super::Policy;
use crate::nn::{Adam, Mlp, Workspace};
use crate::schema::{BaselineSpec, LayerSpec, MlpSpec, PolicySpec};
use crate::system::System;
use rand::{Rng, SeedableRng};

/// Settings of the policy's training (the `"training"` section's `policy_*` keys).
#[derive(Clone, Debug)]
pub struct PolicyTraining {
    /// Residual neurons per hidden layer (besides the `2m` of the linear channel).
    pub hidden: usize,
    pub points: usize,
    pub epochs: usize,
    pub lr: f64,
    /// Weight of the decrease penalty against the imitation loss.
    pub lambda_dec: f64,
    /// Grid points per input of the greedy teacher.
    pub u_grid: usize,
    /// Closed-loop steps of the acceptance test.
    pub accept_steps: usize,
    pub accept_samples: usize,
}

impl Default for PolicyTraining {
    fn default() -> Self {
        PolicyTraining {
            hidden: 16,
            points: 4000,
            epochs: 60,
            lr: 3e-3,
            lambda_dec: 1.0,
            u_grid: 7,
            accept_steps: 1000,
            accept_samples: 400,
        }
    }
}

/// The network `n → 2m + h → 2m + h → m` that computes `K(x − x*) + r(x)` with the residual
/// `r` random in its hidden part and zero at the output (so `r ≡ 0` at the start).
pub fn linear_channel_network(k: &[Vec<f64>], x_eq: &[f64], hidden: usize, seed: u64) -> MlpSpec {
    let m = k.len();
    let n = x_eq.len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x9011_c1e5);
    let mut normal = |std: f64| -> f64 {
        let u1: f64 = 1.0 - rng.gen::<f64>();
        let u2: f64 = rng.gen::<f64>();
        std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let w1 = 2 * m + hidden;
    // Layer 1: ±K_i(x − x*), then the residual's first layer.
    let mut l1w = Vec::with_capacity(w1);
    let mut l1b = Vec::with_capacity(w1);
    for sign in [1.0, -1.0] {
        for row in k {
            l1w.push(row.iter().map(|v| sign * v).collect::<Vec<f64>>());
            l1b.push(-sign * row.iter().zip(x_eq).map(|(a, b)| a * b).sum::<f64>());
        }
    }
    for _ in 0..hidden {
        l1w.push((0..n).map(|_| normal((2.0 / n as f64).sqrt())).collect());
        l1b.push(0.0);
    }
    // Layer 2: relu(h⁺ − h⁻) = relu(K e), relu(h⁻ − h⁺) = relu(−K e); the residual part reads
    // only the residual neurons.
    let mut l2w = Vec::with_capacity(w1);
    for sign in [1.0, -1.0] {
        for i in 0..m {
            let mut row = vec![0.0; w1];
            row[i] = sign;
            row[m + i] = -sign;
            l2w.push(row);
        }
    }
    for _ in 0..hidden {
        let mut row = vec![0.0; w1];
        for v in row.iter_mut().skip(2 * m) {
            *v = normal((2.0 / hidden.max(1) as f64).sqrt());
        }
        l2w.push(row);
    }
    let l2b = vec![0.0; w1];
    // Output: z⁺_i − z⁻_i + 0·residual.
    let l3w: Vec<Vec<f64>> = (0..m)
        .map(|i| {
            let mut row = vec![0.0; w1];
            row[i] = 1.0;
            row[m + i] = -1.0;
            row
        })
        .collect();
    MlpSpec {
        layers: vec![
            LayerSpec {
                weights: l1w,
                biases: l1b,
            },
            LayerSpec {
                weights: l2w,
                biases: l2b,
            },
            LayerSpec {
                weights: l3w,
                biases: vec![0.0; m],
            },
        ],
    }
}

/// The untrained policy: the saturated linear feedback of the baseline.
pub fn linear_policy(
    sys: &System,
    baseline: &BaselineSpec,
    hidden: usize,
    seed: u64,
) -> PolicySpec {
    PolicySpec {
        network: linear_channel_network(&baseline.k, &sys.x_eq, hidden, seed),
        centre: "equilibrium".into(),
    }
}

/// The share of `samples` seeded states of `X` that `rule` brings into `E_c1` (by `ν` of the
/// baseline, f64) within `steps` steps, every state in `X`.
pub fn success_rate(
    sys: &System,
    nu: &crate::quadratic::Quadratic,
    c1: f64,
    samples: usize,
    steps: usize,
    seed: u64,
    rule: impl Fn(&[f64]) -> Vec<f64> + Sync,
) -> f64 {
    use rayon::prelude::*;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x00ac_ce97);
    let pts: Vec<Vec<f64>> = (0..samples)
        .map(|_| {
            sys.domain
                .iter()
                .map(|d| rng.gen_range(d.lo..=d.hi))
                .collect()
        })
        .collect();
    let ok = pts
        .par_iter()
        .filter(|x0| {
            let mut x = x0.to_vec();
            let mut y = vec![0.0; x.len()];
            for _ in 0..steps {
                if nu.eval(&x) <= c1 {
                    return true;
                }
                sys.step(&x, &rule(&x), &mut y);
                if !sys.in_domain(&y) {
                    return false;
                }
                std::mem::swap(&mut x, &mut y);
            }
            nu.eval(&x) <= c1
        })
        .count();
    ok as f64 / samples.max(1) as f64
}

/// What `train_policy` did (informational).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PolicyReport {
    pub epochs: usize,
    pub stop: String,
    /// Sampled share of `X` brought into `E_c1`: by the saturated feedback, by the trained
    /// policy; which one was kept.
    pub feedback_success: f64,
    pub trained_success: f64,
    pub kept: String,
    pub seconds: f64,
}

/// Train the policy for a model (its `ω`, its baseline) and return it with a report. The
/// value network `omega` takes the hyper-interval embedding `(x, x)`.
pub fn train_policy(
    sys: &System,
    baseline: &BaselineSpec,
    omega: &Mlp,
    s: &PolicyTraining,
    seed: u64,
    clock: &crate::clock::Clock,
) -> (PolicySpec, PolicyReport) {
    let t0 = std::time::Instant::now();
    let (n, m) = (sys.n, sys.m);
    let start = linear_policy(sys, baseline, s.hidden, seed);
    let pol0 = Policy::from_spec(&start, sys).expect("the linear policy fits its system");
    let nu = crate::quadratic::Quadratic::at_point(&baseline.p, &sys.x_eq);
    let fb_rate = success_rate(
        sys,
        &nu,
        baseline.c1,
        s.accept_samples,
        s.accept_steps,
        seed,
        |x| pol0.eval(x),
    );
    // Training points with their teacher inputs.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x7ea_c4e5);
    let grid = crate::grid::input_grid(&sys.input_box, s.u_grid);
    let ubar: Vec<f64> = sys
        .input_box
        .iter()
        .map(|b| 0.5 * (b.hi - b.lo).max(1e-12))
        .collect();
    let mut data: Vec<(Vec<f64>, Vec<f64>, bool)> = Vec::with_capacity(s.points);
    let mut ws = omega.workspace();
    let mut y = vec![0.0; n];
    while data.len() < s.points {
        let x: Vec<f64> = sys
            .domain
            .iter()
            .map(|d| rng.gen_range(d.lo..=d.hi))
            .collect();
        if nu.eval(&x) <= baseline.c2 {
            data.push((x.clone(), pol0.eval(&x), false));
            continue;
        }
        let wx = omega.omega_ws(&x, &mut ws);
        let mut best: Option<(f64, Vec<f64>)> = None;
        for u in &grid {
            sys.step(&x, u, &mut y);
            if !sys.in_domain(&y) {
                continue;
            }
            let w = omega.omega_ws(&y, &mut ws);
            if best.as_ref().is_none_or(|b| w < b.0) {
                best = Some((w, u.clone()));
            }
        }
        if let Some((w, u)) = best {
            data.push((x, u, w < wx));
        } else {
            data.push((x.clone(), pol0.eval(&x), false));
        }
    }
    let mut net = pol0.net.clone();
    let mut opt = Adam::new(net.num_params());
    let mut grad = vec![0.0; net.num_params()];
    let mut pws = Workspace::default();
    let mut stop = "epochs".to_string();
    let mut epochs = 0;
    let batch = 100usize;
    for epoch in 0..s.epochs {
        if clock.expired() {
            stop = "time budget".into();
            break;
        }
        epochs = epoch + 1;
        let lr = s.lr * (1.0 - epoch as f64 / s.epochs as f64).max(0.05);
        for chunk in data.chunks(batch) {
            grad.iter_mut().for_each(|g| *g = 0.0);
            // The policy as it would be written (its `π̃(x*)` follows the network).
            let spec = PolicySpec {
                network: net.to_spec(),
                centre: start.centre.clone(),
            };
            let pol = Policy::from_spec(&spec, sys).expect("same shapes");
            for (x, target, band) in chunk {
                let (v, slope) = pol.eval_parts(x, &mut pws);
                let u = pol.clamp(&v);
                // Imitation: |(u − target)/ū|², through the clamp.
                let mut seeds: Vec<f64> = (0..m)
                    .map(|i| 2.0 * (u[i] - target[i]) / (ubar[i] * ubar[i]) * slope[i])
                    .collect();
                if *band && s.lambda_dec > 0.0 {
                    sys.step(x, &u, &mut y);
                    if sys.in_domain(&y) {
                        let wy = omega.omega_ws(&y, &mut ws);
                        let wx = omega.omega_ws(x, &mut ws);
                        let gap = wy - wx + 1e-3;
                        if gap > 0.0 {
                            omega.omega_ws(&y, &mut ws);
                            let g = omega.input_gradient(&[1.0], &ws);
                            let (_, _, ju) = sys.jacobian(x, &u);
                            for (i, sd) in seeds.iter_mut().enumerate() {
                                let mut d = 0.0;
                                for r in 0..n {
                                    d += (g[r] + g[n + r]) * ju[r * m + i];
                                }
                                *sd += s.lambda_dec * 2.0 * gap * d * slope[i];
                            }
                        }
                    }
                }
                let inv = 1.0 / chunk.len() as f64;
                seeds.iter_mut().for_each(|v| *v *= inv);
                net.backward_vec(&seeds, &mut pws, &mut grad);
            }
            opt.step(net.params_mut(), &grad, lr);
        }
    }
    let spec = PolicySpec {
        network: net.to_spec(),
        centre: start.centre.clone(),
    };
    let written = Policy::from_spec(&spec, sys).expect("same shapes");
    let tr_rate = success_rate(
        sys,
        &nu,
        baseline.c1,
        s.accept_samples,
        s.accept_steps,
        seed,
        |x| written.eval(x),
    );
    let keep_trained = tr_rate >= fb_rate && tr_rate.is_finite();
    let report = PolicyReport {
        epochs,
        stop,
        feedback_success: fb_rate,
        trained_success: tr_rate,
        kept: if keep_trained {
            "trained".into()
        } else {
            "saturated feedback".into()
        },
        seconds: t0.elapsed().as_secs_f64(),
    };
    (if keep_trained { spec } else { start }, report)
}
