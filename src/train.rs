//! `dosverify train`: value-function data (via `crate::data`) and physics-informed training of
//! the ReLU network `ω̃` on the hyper-interval embedding (paper §V-B), written as `MODEL.json`.
//! Guarantees: settings are validated (errors name the field, exit 2); the model file is a
//! deterministic function of the system, the baseline, the settings and the seed (thread count
//! does not matter; wall-clock times are the only varying part and can be switched off with
//! `record_times: false`); floats are written so they read back bit for bit. Nothing here is a
//! proof: the grid levels `ω1`, `ω2` are the paper's non-formal ones, for comparison only.

use crate::data::{self, Alpha, DataSettings, InputFamily};
use crate::error::{CliError, InputError};
use crate::nn::{Adam, Mlp};
use crate::schema::{AlphaSpec, BaselineSpec, ModelFile, MODEL_SCHEMA_VERSION};
use crate::system::System;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

/// Automatic `α` scale: `α` reaches this value at the farthest corner of `X`. Measured on the
/// paper's 2-D system at the paper's settings (SDP baseline, seed 0): peak 1 gave held-out RMSE
/// 0.021, grid ω2 0.19, 22.9% of the grid below ω2; peak 4 gave 0.013, 0.57, 22.3%; peak 16 gave
/// 0.009, 0.945, 20.7%. The estimate's size barely moves; larger peaks push ω2 towards 1 (as in
/// the paper) by saturating W̃, which shrinks the decrease margins `ξ(1 − ω(f))` left for C4.
pub const ALPHA_AUTO_PEAK: f64 = 4.0;

/// The automatic `α` scale: `peak` over the largest value of the unscaled `α` (`unit`) at the
/// corners of `X`, so that `α` reaches `peak` at the farthest corner.
pub fn auto_alpha_scale(sys: &System, unit: &Alpha, peak: f64) -> Result<f64, String> {
    let n = sys.n;
    let worst = (0..1usize << n)
        .map(|c| {
            let x: Vec<f64> = (0..n)
                .map(|i| {
                    if c >> i & 1 == 1 {
                        sys.domain[i].hi
                    } else {
                        sys.domain[i].lo
                    }
                })
                .collect();
            unit.eval(&x)
        })
        .fold(0.0, f64::max);
    if worst.is_finite() && worst > 0.0 {
        Ok(peak / worst)
    } else {
        Err(format!(
            "cannot scale α automatically (max over the corners of X is {worst})"
        ))
    }
}

/// Training settings. `Default` is the paper's setting (§VI); the system file's optional
/// `"training"` section overrides fields, command-line flags override the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSettings {
    /// The time training may still take (from the run-wide budget; not a file setting): the
    /// epochs stop when it runs out and the best network so far is kept.
    #[serde(skip)]
    pub clock: crate::clock::Clock,
    /// Horizon `N_s`.
    pub n_s: usize,
    /// Sampled input signals per data point, `N_traj`.
    pub n_traj: usize,
    /// Data points `N_d` (training).
    pub n_d: usize,
    /// Collocation points `N_pi`.
    pub n_pi: usize,
    /// Extra data points held out for early stopping and the reported RMSE.
    pub n_holdout: usize,
    /// Extra training data points uniform in `x* + 0.1·(X − x*)`: resolution where `ω` should
    /// follow the level sets of `ν` (without them the fit undershoots at `x*`). 0 disables.
    pub n_near: usize,
    /// Input-signal family for the data (see `crate::data::InputFamily`).
    pub input_family: InputFamily,
    /// Mean dwell time of the bang-bang family (steps).
    pub mean_dwell: f64,
    /// `"nu"` (`α = scale·ν`, the baseline's P) or `"euclidean"` (`α = scale·|x−x*|²`).
    pub alpha: String,
    /// `None`: `alpha_peak / max` of the unscaled `α` over the corners of `X`.
    pub alpha_scale: Option<f64>,
    /// The value `α` reaches at the farthest corner of `X` when `alpha_scale` is automatic.
    pub alpha_peak: f64,
    /// Hidden widths; `None`: `[20, 20]` for n ≤ 2, `[30, 30]` otherwise.
    pub hidden: Option<Vec<usize>>,
    pub lambda_d: f64,
    pub lambda_pi: f64,
    /// Weight of the one-step decrease term (not in the paper; 0 disables it): at points `x`
    /// with `ω(x) < DEC_CAP` (`n_pi` fresh uniform points in `X` at every refresh), the hinge
    /// `max(0, min_j ω(f(x,u_j)) − ω(x) + dec_margin·ξ(x)·(1 − ω(x)))²` over the grid inputs `u_j`
    /// with `f(x,u_j) ∈ X`. The paper's set-valued residual constrains `ω̃` on the box `F{x}`,
    /// not `ω` at the points of it, so nothing else makes `ω` decrease along some input, which
    /// is what condition C4 needs.
    pub lambda_dec: f64,
    /// Fraction of the exact value function's decrease `ξ(x)(1 − W)` the term asks for.
    pub dec_margin: f64,
    /// Maximum number of epochs (passes over the collocation points).
    pub epochs: usize,
    /// Collocation points per mini-batch; data points are spread evenly over the batches.
    pub batch_size: usize,
    /// Adam learning rate, cosine-annealed from `lr` to `lr_final` over `epochs`.
    pub lr: f64,
    pub lr_final: f64,
    /// Early stopping: stop after this many epochs without a better held-out error.
    pub patience: usize,
    /// Grid points per dimension for the levels `ω1`, `ω2`; `None`: about 40 000 points in all.
    pub grid: Option<usize>,
    /// Grid values per input dimension for the `ω2` decrease test.
    pub u_grid: usize,
    /// Write wall-clock times into the model (turn off for byte-identical files).
    pub record_times: bool,
    /// Train the closed-loop policy too (SCHEMA.md "The policy"; `None`: from 4 states on,
    /// where one constant input per box forces tiny boxes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub policy: Option<bool>,
    /// Residual neurons per hidden layer of the policy, and its training epochs.
    pub policy_hidden: usize,
    pub policy_epochs: usize,
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            n_s: 30,
            n_traj: 5000,
            n_d: 5000,
            n_pi: 10000,
            n_holdout: 500,
            n_near: 250,
            input_family: InputFamily::Hybrid,
            mean_dwell: 5.0,
            alpha: "nu".into(),
            alpha_scale: None,
            alpha_peak: ALPHA_AUTO_PEAK,
            hidden: None,
            lambda_d: 0.1,
            lambda_pi: 1.0,
            lambda_dec: 1.0,
            dec_margin: 0.5,
            epochs: 300,
            batch_size: 100,
            lr: 1e-2,
            lr_final: 1e-5,
            patience: 60,
            grid: None,
            u_grid: 11,
            record_times: true,
            policy: None,
            policy_hidden: 16,
            policy_epochs: 60,
            clock: crate::clock::Clock::unlimited(),
        }
    }
}

impl TrainSettings {
    /// Read the `"training"` section of a system file (absent: defaults).
    pub fn from_system(sys: &System) -> Result<TrainSettings, InputError> {
        crate::error::parse_section(sys.spec.training.as_ref(), &sys.file, "training")
    }

    /// Hidden widths after defaults.
    pub fn hidden_for(&self, n: usize) -> Vec<usize> {
        self.hidden
            .clone()
            .unwrap_or_else(|| if n <= 2 { vec![20, 20] } else { vec![30, 30] })
    }

    /// Check every field; `file` names the source in messages.
    pub fn validate(&self, file: &str) -> Result<(), InputError> {
        let err = |f: &str, m: String| Err(InputError::new(file, format!("training.{f}"), m));
        if self.policy_hidden > 512 {
            return err(
                "policy_hidden",
                format!("{} must be at most 512", self.policy_hidden),
            );
        }
        if self.policy_epochs > 100_000 {
            return err(
                "policy_epochs",
                format!("{} must be at most 100000", self.policy_epochs),
            );
        }
        for (name, v) in [
            ("n_traj", self.n_traj),
            ("n_d", self.n_d),
            ("n_pi", self.n_pi),
            ("n_holdout", self.n_holdout),
            ("epochs", self.epochs),
            ("batch_size", self.batch_size),
            ("u_grid", self.u_grid),
        ] {
            if v == 0 {
                return err(name, "must be at least 1".into());
            }
        }
        if self.n_s > 100_000 {
            return err("n_s", format!("{} is unreasonably large", self.n_s));
        }
        for (name, v, lo_ok) in [
            ("mean_dwell", self.mean_dwell, self.mean_dwell >= 1.0),
            ("lambda_d", self.lambda_d, self.lambda_d >= 0.0),
            ("lambda_pi", self.lambda_pi, self.lambda_pi >= 0.0),
            ("lambda_dec", self.lambda_dec, self.lambda_dec >= 0.0),
            ("alpha_peak", self.alpha_peak, self.alpha_peak > 0.0),
            ("dec_margin", self.dec_margin, self.dec_margin >= 0.0),
            ("lr", self.lr, self.lr > 0.0),
            ("lr_final", self.lr_final, self.lr_final > 0.0),
        ] {
            if !v.is_finite() || !lo_ok {
                return err(
                    name,
                    format!("{v} is not a finite value in the allowed range"),
                );
            }
        }
        if self.lambda_d + self.lambda_pi <= 0.0 {
            return err("lambda_d", "lambda_d and lambda_pi cannot both be 0".into());
        }
        if let Some(s) = self.alpha_scale {
            if !(s.is_finite() && s > 0.0) {
                return err("alpha_scale", format!("{s} must be finite and > 0"));
            }
        }
        if self.alpha != "nu" && self.alpha != "euclidean" {
            return err(
                "alpha",
                format!("\"{}\" must be \"nu\" or \"euclidean\"", self.alpha),
            );
        }
        if let Some(h) = &self.hidden {
            if h.is_empty() {
                return err("hidden", "needs at least one hidden layer".into());
            }
            if let Some(i) = h.iter().position(|&w| w == 0) {
                return err(&format!("hidden[{i}]"), "width 0".into());
            }
        }
        if let Some(g) = self.grid {
            if g < 2 {
                return err("grid", "needs at least 2 points per dimension".into());
            }
        }
        Ok(())
    }
}

/// The baseline used for `α = c·ν` and the hybrid input family: the certified SDP/LQR design of
/// `crate::baseline` with the settings of the system file's `baseline` section.
pub fn baseline_for_training(sys: &System) -> Result<BaselineSpec, CliError> {
    let settings = crate::baseline::BaselineSettings::from_system(sys)?;
    Ok(crate::baseline::compute(sys, &settings)?.spec)
}

/// Grid points per dimension giving about 40 000 points in all (at least 3).
pub fn default_grid(n: usize) -> usize {
    ((40_000f64).powf(1.0 / n as f64).floor() as usize).max(3)
}

/// The full tensor grid of `X` with `g` points per dimension (ends included).
pub fn grid_points(sys: &System, g: usize) -> Vec<Vec<f64>> {
    crate::grid::points(&sys.domain, g)
}

/// The paper's non-formal grid levels (§VI).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridLevels {
    /// Largest attained grid level with `ω ≤ ω1 ⇒ ν ≤ c2` on the grid.
    pub omega1: f64,
    /// Largest attained grid level such that every grid point with `ω1 ≤ ω ≤ ω2` has a grid
    /// input with `ω(f(x,u)) < ω(x)` and `f(x,u) ∈ X`.
    pub omega2: f64,
    pub grid: usize,
    pub u_grid: usize,
    pub grid_points: usize,
    /// Fraction of grid points with `ω ≤ ω2` (a sampled estimate of vol(D_nn)/vol(X)).
    pub fraction_below_omega2: f64,
    /// The first grid point (by increasing ω) where no grid input decreases ω: `(x, ω(x))`.
    pub omega2_blocked_at: Option<(Vec<f64>, f64)>,
}

/// Compute `ω1`, `ω2` on a grid (parallel, deterministic).
pub fn grid_levels(
    sys: &System,
    net: &Mlp,
    baseline: &BaselineSpec,
    g: usize,
    u_per_dim: usize,
) -> GridLevels {
    let n = sys.n;
    let nu = crate::quadratic::Quadratic::at_point(&baseline.p, &sys.x_eq);
    let pts = grid_points(sys, g);
    let ug = crate::grid::input_grid(&sys.input_box, u_per_dim);
    let vals: Vec<(f64, f64)> = pts
        .par_iter()
        .map_init(
            || net.workspace(),
            |ws, x| (net.omega_ws(x, ws), nu.eval(x)),
        )
        .collect();
    let bad_min = vals
        .iter()
        .filter(|(_, v)| *v > baseline.c2)
        .map(|(w, _)| *w)
        .fold(f64::INFINITY, f64::min);
    let omega1 = vals
        .iter()
        .map(|(w, _)| *w)
        .filter(|w| *w < bad_min)
        .fold(f64::NEG_INFINITY, f64::max);
    let mut idx: Vec<usize> = (0..pts.len()).filter(|&i| vals[i].0 >= omega1).collect();
    idx.sort_by(|&a, &b| vals[a].0.total_cmp(&vals[b].0).then(a.cmp(&b)));
    let dec: Vec<bool> = idx
        .par_iter()
        .map_init(
            || (net.workspace(), vec![0.0; n]),
            |(ws, f), &i| {
                let w = vals[i].0;
                ug.iter().any(|u| {
                    sys.step(&pts[i], u, f);
                    sys.in_domain(f) && net.omega_ws(f, ws) < w
                })
            },
        )
        .collect();
    let omega2 = match dec.iter().position(|d| !d) {
        Some(0) => omega1,
        Some(p) => vals[idx[p - 1]].0,
        None => idx.last().map(|&i| vals[i].0).unwrap_or(omega1),
    };
    let below = vals.iter().filter(|(w, _)| *w <= omega2).count();
    let blocked = dec
        .iter()
        .position(|d| !d)
        .map(|p| (pts[idx[p]].clone(), vals[idx[p]].0));
    GridLevels {
        omega1,
        omega2,
        grid: g,
        u_grid: ug.len(),
        grid_points: pts.len(),
        fraction_below_omega2: below as f64 / pts.len() as f64,
        omega2_blocked_at: blocked,
    }
}

/// Mix a seed with a purpose tag (splitmix64 finalizer) so sub-streams are independent.
pub fn derive_seed(seed: u64, tag: u64) -> u64 {
    let mut z = seed ^ tag.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Training samples in the embedding space.
struct Samples {
    /// Data: `z = (x, x)` and target `W̃(x)`.
    zd: Vec<Vec<f64>>,
    wd: Vec<f64>,
    /// Physics: `z = (x, x)`, `T(F{x}) = (lower, upper)`, `ξ(x)`.
    zp: Vec<Vec<f64>>,
    zf: Vec<Vec<f64>>,
    xi: Vec<f64>,
}

/// The decrease term's target at one point `x`: the embedded grid successor with the smallest
/// `ω` at the last refresh, and the margin asked for (both fixed between refreshes).
struct DecTarget {
    zx: Vec<f64>,
    zy: Vec<f64>,
    margin: f64,
}

/// Points with `ω(x)` at or above this are treated as outside the domain of stabilization: the
/// decrease term leaves them alone (there `W = 1` and nothing can decrease).
const DEC_CAP: f64 = 0.99;

/// Epochs between refreshes of the decrease targets (the arg-min over grid inputs).
const DEC_REFRESH: usize = 10;

/// Losses at the current parameters.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Losses {
    pub data: f64,
    pub physics: f64,
    /// Mean squared decrease hinge over the collocation points (0 when the term is off).
    pub decrease: f64,
    pub total: f64,
}

/// Decrease targets for the current network at `pts` (deterministic: one independent task per
/// point); points at or above `DEC_CAP` or without a successor in `X` get none.
fn dec_targets(
    sys: &System,
    net: &Mlp,
    alpha: &Alpha,
    pts: &[Vec<f64>],
    ug: &[Vec<f64>],
    margin: f64,
) -> Vec<DecTarget> {
    let n = sys.n;
    let all: Vec<Option<DecTarget>> = pts
        .par_iter()
        .map_init(
            || (net.workspace(), vec![0.0; 2 * n], vec![0.0; n]),
            |(ws, z, y), x| {
                z[..n].copy_from_slice(x);
                z[n..].copy_from_slice(x);
                let wx = net.forward_ws(z, ws);
                if wx.is_nan() || wx >= DEC_CAP {
                    return None;
                }
                let mut best: Option<(f64, Vec<f64>)> = None;
                for u in ug {
                    sys.step(x, u, y);
                    if !sys.in_domain(y) {
                        continue;
                    }
                    z[..n].copy_from_slice(y);
                    z[n..].copy_from_slice(y);
                    let w = net.forward_ws(z, ws);
                    if best.as_ref().is_none_or(|(bw, _)| w < *bw) {
                        best = Some((w, z.clone()));
                    }
                }
                best.map(|(_, zy)| DecTarget {
                    zx: x.iter().chain(x).copied().collect(),
                    zy,
                    margin: margin * alpha.xi(x) * (1.0 - wx).max(0.0),
                })
            },
        )
        .collect();
    all.into_iter().flatten().collect()
}

/// Samples per gradient work unit: fixed so the floating-point summation order (and so the
/// result) does not depend on the number of threads.
const UNIT: usize = 32;

#[derive(Clone, Copy)]
enum Item {
    D(usize),
    P(usize),
    /// A decrease target.
    H(usize),
}

/// Per-sample weights of the loss terms in one mini-batch.
#[derive(Clone, Copy)]
struct Weights {
    data: f64,
    physics: f64,
    decrease: f64,
}

/// Gradient of `λ_d·mean_d + λ_pi·mean_pi + λ_dec·mean_dec` over the given items
/// (deterministic reduction).
fn batch_grad(
    net: &Mlp,
    s: &Samples,
    dec: &[DecTarget],
    items: &[Item],
    w: Weights,
    grad: &mut [f64],
) {
    let parts: Vec<Vec<f64>> = items
        .par_chunks(UNIT)
        .map_init(
            || (net.workspace(), net.workspace(), net.workspace()),
            |(ws, wf, wy), chunk| {
                let mut g = vec![0.0; net.num_params()];
                for it in chunk {
                    match *it {
                        Item::D(i) => {
                            let r = net.forward_ws(&s.zd[i], ws) - s.wd[i];
                            net.backward(w.data * 2.0 * r, ws, &mut g);
                        }
                        Item::P(i) => {
                            let a = net.forward_ws(&s.zp[i], ws);
                            let bf = net.forward_ws(&s.zf[i], wf);
                            let xi = s.xi[i];
                            let r = a - bf - xi * (1.0 - bf);
                            net.backward(w.physics * 2.0 * r, ws, &mut g);
                            net.backward(-w.physics * 2.0 * r * (1.0 - xi), wf, &mut g);
                        }
                        Item::H(i) => {
                            let t = &dec[i];
                            let a = net.forward_ws(&t.zx, ws);
                            let h = net.forward_ws(&t.zy, wy) - a + t.margin;
                            if h > 0.0 {
                                net.backward(-w.decrease * 2.0 * h, ws, &mut g);
                                net.backward(w.decrease * 2.0 * h, wy, &mut g);
                            }
                        }
                    }
                }
                g
            },
        )
        .collect();
    grad.fill(0.0);
    for g in parts {
        for (x, y) in grad.iter_mut().zip(&g) {
            *x += y;
        }
    }
}

fn full_losses(
    net: &Mlp,
    s: &Samples,
    dec: &[DecTarget],
    n_dec: usize,
    set: &TrainSettings,
) -> Losses {
    let ld: f64 =
        s.zd.par_iter()
            .zip(&s.wd)
            .map(|(z, w)| (net.forward(z) - w).powi(2))
            .collect::<Vec<_>>()
            .iter()
            .sum::<f64>()
            / s.zd.len() as f64;
    let lp: f64 = (0..s.zp.len())
        .into_par_iter()
        .map(|i| {
            let bf = net.forward(&s.zf[i]);
            (net.forward(&s.zp[i]) - bf - s.xi[i] * (1.0 - bf)).powi(2)
        })
        .collect::<Vec<_>>()
        .iter()
        .sum::<f64>()
        / s.zp.len() as f64;
    let lh: f64 = dec
        .par_iter()
        .map(|t| {
            (net.forward(&t.zy) - net.forward(&t.zx) + t.margin)
                .max(0.0)
                .powi(2)
        })
        .collect::<Vec<_>>()
        .iter()
        .sum::<f64>()
        / n_dec.max(1) as f64;
    Losses {
        data: ld,
        physics: lp,
        decrease: lh,
        total: set.lambda_d * ld + set.lambda_pi * lp + set.lambda_dec * lh,
    }
}

fn mse(net: &Mlp, z: &[Vec<f64>], w: &[f64]) -> (f64, f64) {
    let errs: Vec<f64> = z
        .par_iter()
        .zip(w)
        .map_init(
            || net.workspace(),
            |ws, (z, w)| (net.forward_ws(z, ws) - w).abs(),
        )
        .collect();
    let m = errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64;
    (m, errs.iter().copied().fold(0.0, f64::max))
}

fn shuffle(v: &mut [usize], rng: &mut ChaCha8Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.gen_range(0..=i);
        v.swap(i, j);
    }
}

/// The running cost `α` of the settings: its kind, and its scale (`alpha_scale`, or the
/// automatic one of `alpha_peak`).
pub fn alpha_spec(
    sys: &System,
    baseline: &BaselineSpec,
    settings: &TrainSettings,
) -> Result<AlphaSpec, CliError> {
    let unit = AlphaSpec {
        kind: settings.alpha.clone(),
        scale: 1.0,
    };
    let a1 = Alpha::new(&unit, baseline, &sys.x_eq)
        .map_err(|e| InputError::new(&sys.file, "training.alpha", e))?;
    let scale = match settings.alpha_scale {
        Some(s) => s,
        None => auto_alpha_scale(sys, &a1, settings.alpha_peak).map_err(CliError::Failed)?,
    };
    Ok(AlphaSpec {
        kind: settings.alpha.clone(),
        scale,
    })
}

/// Generate data, train, compute grid levels; returns the model file (not yet written).
pub fn train_model(
    sys: &System,
    baseline: &BaselineSpec,
    settings: &TrainSettings,
    seed: u64,
    quiet: bool,
) -> Result<ModelFile, CliError> {
    settings.validate(&sys.file)?;
    let t0 = Instant::now();
    let n = sys.n;
    if sys.domain.iter().any(|d| d.hi <= d.lo) {
        return Err(InputError::new(&sys.file, "domain", "the domain box has zero volume").into());
    }
    let alpha_spec = alpha_spec(sys, baseline, settings)?;
    let scale = alpha_spec.scale;
    let alpha = Alpha::new(&alpha_spec, baseline, &sys.x_eq)
        .map_err(|e| InputError::new(&sys.file, "training.alpha_scale", e))?;
    let mut resolved = settings.clone();
    resolved.alpha_scale = Some(scale);
    resolved.hidden = Some(settings.hidden_for(n));
    let g = settings.grid.unwrap_or_else(|| default_grid(n));
    resolved.grid = Some(g);

    // Data.
    let ds = DataSettings {
        n_s: settings.n_s,
        n_traj: settings.n_traj,
        family: settings.input_family,
        mean_dwell: settings.mean_dwell,
    };
    let mut pts_d = data::sample_domain(sys, settings.n_d + settings.n_holdout, seed, 0);
    pts_d.extend(
        data::sample_domain(sys, settings.n_near, seed, 4)
            .into_iter()
            .map(|x| {
                x.iter()
                    .zip(&sys.x_eq)
                    .map(|(v, c)| c + 0.1 * (v - c))
                    .collect::<Vec<f64>>()
            }),
    );
    let pts_p = data::sample_domain(sys, settings.n_pi, seed, 1);
    let pb = crate::progress::bar(pts_d.len() as u64, "data", quiet);
    // The bars are invisible without a terminal: a line every 10 s instead (both phases can
    // take minutes in 6-D).
    let beat = (!quiet).then(|| crate::progress::heartbeat("train: value data"));
    let w_all = data::value_data(
        sys,
        &alpha,
        baseline,
        &pts_d,
        &ds,
        derive_seed(seed, 2),
        Some(&pb),
    );
    pb.finish_and_clear();
    drop(beat);
    let t_data = t0.elapsed().as_secs_f64();
    let state_steps = (pts_d.len() * settings.n_traj * settings.n_s) as f64;
    let emb = |x: &[f64]| -> Vec<f64> { x.iter().chain(x).copied().collect() };
    // Layout: [uniform training | uniform held-out | near x* (training)].
    let nh = settings.n_d + settings.n_holdout;
    let xh = &pts_d[settings.n_d..nh];
    let wh = &w_all[settings.n_d..nh];
    let zh: Vec<Vec<f64>> = xh.iter().map(|x| emb(x)).collect();
    let wd: Vec<f64> = w_all[..settings.n_d]
        .iter()
        .chain(&w_all[nh..])
        .copied()
        .collect();
    let samples = Samples {
        zd: pts_d[..settings.n_d]
            .iter()
            .chain(&pts_d[nh..])
            .map(|x| emb(x))
            .collect(),
        wd: wd.clone(),
        zp: pts_p.iter().map(|x| emb(x)).collect(),
        zf: pts_p
            .iter()
            .map(|x| {
                let h = sys.image_hull(x);
                h.iter()
                    .map(|i| i.lo)
                    .chain(h.iter().map(|i| i.hi))
                    .collect()
            })
            .collect(),
        xi: pts_p.iter().map(|x| alpha.xi(x)).collect(),
    };
    if let Some(i) = samples
        .zf
        .iter()
        .position(|z| z.iter().any(|v| !v.is_finite()))
    {
        return Err(CliError::Failed(format!(
            "F{{x}} is not finite at collocation point {:?}",
            pts_p[i]
        )));
    }

    // Network and training.
    let t1 = Instant::now();
    let mut widths = vec![2 * n];
    widths.extend(settings.hidden_for(n));
    widths.push(1);
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 3));
    let mut net = Mlp::new(&widths, &mut rng);
    let mut opt = Adam::new(net.num_params());
    let mut grad = vec![0.0; net.num_params()];
    let nb = settings.n_pi.div_ceil(settings.batch_size).max(1);
    let n_d = samples.zd.len();
    let mut perm_d: Vec<usize> = (0..n_d).collect();
    let mut perm_p: Vec<usize> = (0..settings.n_pi).collect();
    let mut best = (f64::INFINITY, net.clone(), 0usize);
    let mut stop = "max_epochs";
    // With a policy to train, the value network leaves it a third of the time.
    let with_policy = settings.policy.unwrap_or(sys.n >= 4) && sys.m > 0;
    let omega_clock = if with_policy {
        settings.clock.share(2.0, 3.0)
    } else {
        settings.clock.clone()
    };
    let pb = crate::progress::bar(settings.epochs as u64, "train", quiet);
    let beat = (!quiet).then(|| crate::progress::heartbeat("train: value network"));
    let mut epochs_run = 0;
    let ug = crate::grid::input_grid(&sys.input_box, settings.u_grid);
    // The decrease term starts once the fit has a shape (a random network's arg-min inputs mean
    // nothing) and its targets follow the network every DEC_REFRESH epochs.
    let dec_start = settings.epochs / 5;
    let mut dec: Vec<DecTarget> = Vec::new();
    let mut perm_h: Vec<usize> = Vec::new();
    // Fresh points at every refresh: over a run the term sees many times n_pi points. (Also
    // re-visiting, jittered, the points that violated the hinge was tried: over four seeds on
    // the 3-D system it certified less, not more.)
    let dec_points =
        |k: usize| data::sample_domain(sys, settings.n_pi, derive_seed(seed, 100 + k as u64), 5);
    for epoch in 0..settings.epochs {
        if settings.lambda_dec > 0.0
            && epoch >= dec_start
            && (epoch - dec_start).is_multiple_of(DEC_REFRESH)
        {
            let k = (epoch - dec_start) / DEC_REFRESH;
            dec = dec_targets(sys, &net, &alpha, &dec_points(k), &ug, settings.dec_margin);
            perm_h = (0..dec.len()).collect();
            if epoch == dec_start {
                // Keep only networks trained with the term (the held-out error alone would
                // prefer an earlier one).
                best = (f64::INFINITY, net.clone(), epoch);
            }
        }
        let frac = epoch as f64 / settings.epochs as f64;
        let lr = settings.lr_final
            + 0.5 * (settings.lr - settings.lr_final) * (1.0 + (std::f64::consts::PI * frac).cos());
        shuffle(&mut perm_d, &mut rng);
        shuffle(&mut perm_p, &mut rng);
        shuffle(&mut perm_h, &mut rng);
        for bi in 0..nb {
            let (d0, d1) = (bi * n_d / nb, (bi + 1) * n_d / nb);
            let (p0, p1) = (bi * settings.n_pi / nb, (bi + 1) * settings.n_pi / nb);
            let (h0, h1) = (bi * dec.len() / nb, (bi + 1) * dec.len() / nb);
            let items: Vec<Item> = perm_d[d0..d1]
                .iter()
                .map(|&i| Item::D(i))
                .chain(perm_p[p0..p1].iter().map(|&i| Item::P(i)))
                .chain(perm_h[h0..h1].iter().map(|&i| Item::H(i)))
                .collect();
            let per = |lambda: f64, k: usize| if k > 0 { lambda / k as f64 } else { 0.0 };
            let w = Weights {
                data: per(settings.lambda_d, d1 - d0),
                physics: per(settings.lambda_pi, p1 - p0),
                // Normalized by the points sampled, so points without a target count as 0.
                decrease: per(settings.lambda_dec, (p1 - p0).max(1)),
            };
            batch_grad(&net, &samples, &dec, &items, w, &mut grad);
            opt.step(net.params_mut(), &grad, lr);
        }
        epochs_run = epoch + 1;
        let (h, _) = mse(&net, &zh, wh);
        if !h.is_finite() {
            stop = "diverged";
            break;
        }
        if h < best.0 {
            best = (h, net.clone(), epoch);
        }
        pb.set_message(format!("rmse {:.4}", h.sqrt()));
        pb.inc(1);
        if epoch - best.2 >= settings.patience {
            stop = "early_stopping";
            break;
        }
        if omega_clock.expired() {
            stop = "time_budget";
            crate::progress::line(&format!(
                "  train: the time budget ran out after {epochs_run} epochs; the best network so far (epoch {}) is kept",
                best.2 + 1
            ));
            break;
        }
    }
    pb.finish_and_clear();
    drop(beat);
    let net = best.1;
    let t_train = t1.elapsed().as_secs_f64();
    // Report the decrease hinge (also when the term is off) against the kept network's own
    // targets at the collocation points: how far ω is from decreasing along a grid input.
    let dec = dec_targets(sys, &net, &alpha, &pts_p, &ug, settings.dec_margin);
    let losses = full_losses(&net, &samples, &dec, settings.n_pi, settings);
    let (h_mse, h_max) = mse(&net, &zh, wh);
    let t2 = Instant::now();
    let levels = grid_levels(sys, &net, baseline, g, settings.u_grid);
    let t_grid = t2.elapsed().as_secs_f64();
    let omega_eq = net.omega(&sys.x_eq);
    let policy = with_policy.then(|| {
        let ps = crate::policy::train::PolicyTraining {
            hidden: settings.policy_hidden,
            epochs: settings.policy_epochs,
            ..Default::default()
        };
        crate::progress::line("train: the closed-loop policy (from the saturated feedback)");
        let beat = crate::progress::heartbeat("train: policy");
        let r = crate::policy::train::train_policy(sys, baseline, &net, &ps, seed, &settings.clock);
        drop(beat);
        crate::progress::line(&format!(
            "  policy: {} epochs ({}); states brought into E_c1 (sampled): feedback {:.1} %, trained {:.1} %; kept: {}",
            r.1.epochs,
            r.1.stop,
            100.0 * r.1.feedback_success,
            100.0 * r.1.trained_success,
            r.1.kept
        ));
        r
    });

    let mut meta = serde_json::json!({
        "seed": seed,
        "settings": resolved,
        "widths": widths,
        "epochs_run": epochs_run,
        "best_epoch": best.2,
        "stop_reason": stop,
        "losses": losses,
        "holdout": {"points": settings.n_holdout, "rmse": h_mse.sqrt(), "max_abs_error": h_max},
        "data_mean": wd.iter().sum::<f64>() / wd.len() as f64,
        "omega_at_equilibrium": omega_eq,
        "grid_levels": levels,
        "baseline_source": baseline.design,
    });
    if let Some((_, r)) = &policy {
        let mut r = serde_json::to_value(r).expect("json");
        if !settings.record_times {
            r.as_object_mut().map(|o| o.remove("seconds"));
        }
        meta["policy"] = r;
    }
    if settings.record_times {
        meta["times"] = serde_json::json!({
            "data_s": t_data,
            "train_s": t_train,
            "grid_levels_s": t_grid,
            "total_s": t0.elapsed().as_secs_f64(),
            "data_state_steps": state_steps,
            "data_state_steps_per_s": state_steps / t_data.max(1e-9),
            "threads": rayon::current_num_threads(),
        });
    }
    Ok(ModelFile {
        format: "dosverify-model".into(),
        schema_version: MODEL_SCHEMA_VERSION,
        tool_version: crate::TOOL_VERSION.into(),
        system: sys.spec.clone(),
        alpha: alpha_spec,
        baseline: baseline.clone(),
        embedding: "hyper-interval".into(),
        network: net.to_spec(),
        policy: policy.map(|p| p.0),
        training: meta,
    })
}

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// System description (JSON); its optional "training" section sets defaults.
    pub file: PathBuf,
    /// Output model file.
    #[arg(short, long, default_value = "model.json")]
    pub output: PathBuf,
    /// Seed for all randomness.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// No progress bars or summary.
    #[arg(long)]
    pub quiet: bool,
    /// Override training.n_s.
    #[arg(long)]
    pub n_s: Option<usize>,
    /// Override training.n_traj.
    #[arg(long)]
    pub n_traj: Option<usize>,
    /// Override training.n_d.
    #[arg(long)]
    pub n_d: Option<usize>,
    /// Override training.n_pi.
    #[arg(long)]
    pub n_pi: Option<usize>,
    /// Override training.epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override training.input_family (uniform, bang_bang, hybrid).
    #[arg(long)]
    pub family: Option<String>,
    /// Override training.hidden, e.g. "20,20".
    #[arg(long)]
    pub hidden: Option<String>,
    /// Override training.alpha ("nu" or "euclidean").
    #[arg(long)]
    pub alpha: Option<String>,
    /// Override training.alpha_scale.
    #[arg(long)]
    pub alpha_scale: Option<f64>,
    /// Do not record wall-clock times (byte-identical output for a given seed).
    #[arg(long)]
    pub no_times: bool,
    /// Time budget in seconds (default: the system file's `time_budget_s`, else 900): the
    /// epochs stop when it runs out, keeping the best network so far (breaks run-to-run
    /// identity when hit).
    #[arg(long, value_name = "SECS")]
    pub time_budget: Option<f64>,
}

/// Settings from the system file, then the flags.
pub fn settings_from_args(sys: &System, args: &TrainArgs) -> Result<TrainSettings, InputError> {
    let mut s = TrainSettings::from_system(sys)?;
    let flag = |f: &str, m: String| InputError::new("command line", f, m);
    if let Some(v) = args.n_s {
        s.n_s = v;
    }
    if let Some(v) = args.n_traj {
        s.n_traj = v;
    }
    if let Some(v) = args.n_d {
        s.n_d = v;
    }
    if let Some(v) = args.n_pi {
        s.n_pi = v;
    }
    if let Some(v) = args.epochs {
        s.epochs = v;
    }
    if let Some(f) = &args.family {
        s.input_family =
            serde_json::from_value(serde_json::Value::String(f.clone())).map_err(|_| {
                flag(
                    "--family",
                    format!("\"{f}\" is not one of uniform, bang_bang, hybrid"),
                )
            })?;
    }
    if let Some(h) = &args.hidden {
        let w: Result<Vec<usize>, _> = h.split(',').map(|t| t.trim().parse::<usize>()).collect();
        s.hidden = Some(w.map_err(|e| flag("--hidden", format!("\"{h}\": {e}")))?);
    }
    if let Some(a) = &args.alpha {
        s.alpha = a.clone();
    }
    if let Some(a) = args.alpha_scale {
        s.alpha_scale = Some(a);
    }
    if args.no_times {
        s.record_times = false;
    }
    s.validate(&sys.file)?;
    let budget = crate::clock::resolve_budget(args.time_budget, sys.spec.time_budget_s)?;
    s.clock = crate::clock::Clock::with_budget(budget);
    Ok(s)
}

/// Serialize a model (pretty JSON; floats round-trip bit for bit).
pub fn model_to_string(model: &ModelFile) -> String {
    let mut s = serde_json::to_string_pretty(model).expect("model serializes");
    s.push('\n');
    s
}

pub fn run(args: &TrainArgs) -> Result<(), CliError> {
    let sys = System::load(&args.file)?;
    let settings = settings_from_args(&sys, args)?;
    let baseline = baseline_for_training(&sys)?;
    let model = train_model(&sys, &baseline, &settings, args.seed, args.quiet)?;
    crate::error::write_atomic(&args.output, model_to_string(&model))?;
    if !args.quiet {
        let t = &model.training;
        println!("model      {}", args.output.display());
        println!(
            "baseline   {} (c1 = {:.4e}, c2 = {:.4e})  alpha = {:.4e}·{}",
            baseline.design, baseline.c1, baseline.c2, model.alpha.scale, model.alpha.kind
        );
        println!(
            "losses     data {:.3e}  physics {:.3e}  held-out RMSE {:.4} (max {:.4})",
            t["losses"]["data"].as_f64().unwrap_or(f64::NAN),
            t["losses"]["physics"].as_f64().unwrap_or(f64::NAN),
            t["holdout"]["rmse"].as_f64().unwrap_or(f64::NAN),
            t["holdout"]["max_abs_error"].as_f64().unwrap_or(f64::NAN),
        );
        println!(
            "epochs     {} ({}, best {})",
            t["epochs_run"], t["stop_reason"], t["best_epoch"]
        );
        println!(
            "omega(x*)  {:.4}   grid levels (non-formal): omega1 = {:.4}, omega2 = {:.4}, {:.1}% of grid below omega2",
            t["omega_at_equilibrium"].as_f64().unwrap_or(f64::NAN),
            t["grid_levels"]["omega1"].as_f64().unwrap_or(f64::NAN),
            t["grid_levels"]["omega2"].as_f64().unwrap_or(f64::NAN),
            100.0 * t["grid_levels"]["fraction_below_omega2"].as_f64().unwrap_or(f64::NAN),
        );
        if let Some(tm) = t.get("times") {
            println!(
                "times      data {:.2} s ({:.1} M state-steps/s), training {:.2} s, total {:.2} s",
                tm["data_s"].as_f64().unwrap_or(0.0),
                tm["data_state_steps_per_s"].as_f64().unwrap_or(0.0) / 1e6,
                tm["train_s"].as_f64().unwrap_or(0.0),
                tm["total_s"].as_f64().unwrap_or(0.0),
            );
        }
    }
    Ok(())
}
