//! A grid-based backward-reachability ESTIMATE of the domain of stabilization inside `X`, for
//! `n ≤ 3`, used only to validate how much of the true DOS a certificate covers. It is NOT a
//! proof and never enters a certificate: cells are represented by their centres, so the
//! estimate can be wrong by about one cell near its boundary.
//!
//! Method (dynamic programming on a uniform grid of `X`): the seed is the set of cells whose
//! centre lies in `E_c1` (plus the cell of `x*`); a cell joins when, for some input on a grid of
//! `U`, the image of its centre lies in `X` and in a cell already in the set (another cell). The
//! input grid is sized per cell from the interval hull of `F{x} = f(x, U)` so that consecutive
//! images are at most half a cell apart (single input; several inputs use a fixed grid).
//! Deterministic (results do not depend on the thread count).

use crate::controller::Controller;
use crate::system::System;
use rayon::prelude::*;
use std::collections::VecDeque;

/// Grid resolution.
#[derive(Clone, Debug)]
pub struct ReferenceSettings {
    /// Cells per state dimension; default 2001 (n = 1), 401 (n = 2), 81 (n = 3).
    pub cells_per_dim: Option<usize>,
    /// Largest number of input samples per cell (single input) or per input dimension.
    pub max_u_samples: usize,
}

impl Default for ReferenceSettings {
    fn default() -> Self {
        ReferenceSettings {
            cells_per_dim: None,
            max_u_samples: 201,
        }
    }
}

/// The estimate: a mask over a uniform grid of `X` (dimension 0 varies fastest).
#[derive(Clone, Debug)]
pub struct ReferenceEstimate {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub cells: Vec<usize>,
    /// Grid steps from each cell to the seed set; `u32::MAX` when the cell is not in the estimate.
    pub depth: Vec<u32>,
    pub seed_cells: usize,
    pub in_cells: usize,
    /// `in_cells / total cells` (an estimate of vol(DOS)/vol(X)).
    pub volume_fraction: f64,
    pub max_depth: u32,
}

impl ReferenceEstimate {
    pub fn total_cells(&self) -> usize {
        self.cells.iter().product()
    }
    pub fn width(&self, d: usize) -> f64 {
        (self.hi[d] - self.lo[d]) / self.cells[d] as f64
    }
    /// Cell index of a point of `X` (`None` outside `X`).
    pub fn cell_of(&self, x: &[f64]) -> Option<usize> {
        let mut idx = 0;
        let mut stride = 1;
        for (d, &v) in x.iter().enumerate().take(self.cells.len()) {
            if !(v >= self.lo[d] && v <= self.hi[d]) {
                return None;
            }
            let i = (((v - self.lo[d]) / self.width(d)) as usize).min(self.cells[d] - 1);
            idx += i * stride;
            stride *= self.cells[d];
        }
        Some(idx)
    }
    /// Multi-index of a cell.
    pub fn coords(&self, mut idx: usize) -> Vec<usize> {
        self.cells
            .iter()
            .map(|&c| {
                let i = idx % c;
                idx /= c;
                i
            })
            .collect()
    }
    pub fn center(&self, idx: usize) -> Vec<f64> {
        self.coords(idx)
            .iter()
            .enumerate()
            .map(|(d, &i)| self.lo[d] + (i as f64 + 0.5) * self.width(d))
            .collect()
    }
    pub fn contains_cell(&self, idx: usize) -> bool {
        self.depth[idx] != u32::MAX
    }
    /// Whether the estimate contains the cell of `x`.
    pub fn contains(&self, x: &[f64]) -> bool {
        self.cell_of(x).is_some_and(|i| self.contains_cell(i))
    }
    /// Fraction of the estimate's cells whose centre satisfies `pred` (e.g. "in the certified
    /// set"): how much of the estimated DOS a certificate covers.
    pub fn covered_fraction<F: Fn(&[f64]) -> bool + Sync>(&self, pred: F) -> f64 {
        if self.in_cells == 0 {
            return 0.0;
        }
        let hit: usize = (0..self.total_cells())
            .into_par_iter()
            .filter(|&i| self.contains_cell(i) && pred(&self.center(i)))
            .count();
        hit as f64 / self.in_cells as f64
    }
}

/// Estimate the DOS of `sys` with seed cells `seed(centre)` (the cell of `x*` is always a seed).
pub fn estimate<F: Fn(&[f64]) -> bool + Sync>(
    sys: &System,
    seed: F,
    settings: &ReferenceSettings,
) -> Result<ReferenceEstimate, String> {
    let n = sys.n;
    if n == 0 || n > 3 {
        return Err(format!(
            "the reference estimate is available for n ≤ 3 (this system has n = {n})"
        ));
    }
    let per = settings
        .cells_per_dim
        .unwrap_or(match n {
            1 => 2001,
            2 => 401,
            _ => 81,
        })
        .max(1);
    let cells = vec![per; n];
    let mut est = ReferenceEstimate {
        lo: sys.domain.iter().map(|d| d.lo).collect(),
        hi: sys.domain.iter().map(|d| d.hi).collect(),
        cells,
        depth: Vec::new(),
        seed_cells: 0,
        in_cells: 0,
        volume_fraction: 0.0,
        max_depth: 0,
    };
    if est
        .lo
        .iter()
        .zip(&est.hi)
        .any(|(a, b)| a >= b || a.is_nan() || b.is_nan())
    {
        return Err("the domain X has an empty interior".into());
    }
    let total = est.total_cells();
    let m = sys.m;
    let maxu = settings.max_u_samples.max(2);
    let fixed_g = if m == 1 {
        0
    } else {
        ((441f64).powf(1.0 / m as f64).floor() as usize).clamp(2, maxu)
    };
    // Forward edges: the distinct cells reachable in one step from each cell's centre.
    let edges: Vec<Vec<u32>> = (0..total)
        .into_par_iter()
        .map(|s| {
            let c = est.center(s);
            let g = if m == 1 {
                let hull = sys.image_hull(&c);
                let spread = hull
                    .iter()
                    .enumerate()
                    .map(|(d, h)| {
                        if h.is_finite() {
                            h.width() / est.width(d)
                        } else {
                            0.0
                        }
                    })
                    .fold(0.0, f64::max);
                ((2.0 * spread).ceil() as usize + 1).clamp(2, maxu)
            } else {
                fixed_g
            };
            let count = g.pow(m as u32);
            let mut out: Vec<u32> = Vec::new();
            let mut u = vec![0.0; m];
            let mut y = vec![0.0; n];
            for k in 0..count {
                let mut r = k;
                for (j, uj) in u.iter_mut().enumerate() {
                    let b = sys.input_box[j];
                    let i = r % g;
                    r /= g;
                    *uj = if i == g - 1 {
                        b.hi
                    } else {
                        b.lo + (i as f64 / (g - 1) as f64) * (b.hi - b.lo)
                    };
                }
                sys.step(&c, &u, &mut y);
                if let Some(t) = est.cell_of(&y) {
                    if t != s && out.last() != Some(&(t as u32)) {
                        out.push(t as u32);
                    }
                }
            }
            out.sort_unstable();
            out.dedup();
            out
        })
        .collect();
    // Reverse adjacency (CSR).
    let mut count = vec![0u32; total + 1];
    for e in &edges {
        for &t in e {
            count[t as usize + 1] += 1;
        }
    }
    for i in 0..total {
        count[i + 1] += count[i];
    }
    let mut fill = count.clone();
    let mut rev = vec![0u32; count[total] as usize];
    for (s, e) in edges.iter().enumerate() {
        for &t in e {
            rev[fill[t as usize] as usize] = s as u32;
            fill[t as usize] += 1;
        }
    }
    drop(edges);
    // Seeds.
    let seeds: Vec<bool> = (0..total)
        .into_par_iter()
        .map(|i| seed(&est.center(i)))
        .collect();
    let mut depth = vec![u32::MAX; total];
    let mut queue = VecDeque::new();
    for (i, &s) in seeds.iter().enumerate() {
        if s {
            depth[i] = 0;
            queue.push_back(i);
        }
    }
    if let Some(i) = est.cell_of(&sys.x_eq) {
        if depth[i] != 0 {
            depth[i] = 0;
            queue.push_back(i);
        }
    }
    est.seed_cells = queue.len();
    // Breadth-first search backwards: a cell joins as soon as one input leads into the set.
    while let Some(t) = queue.pop_front() {
        let dt = depth[t];
        for &s in &rev[count[t] as usize..count[t + 1] as usize] {
            let s = s as usize;
            if depth[s] == u32::MAX {
                depth[s] = dt + 1;
                est.max_depth = est.max_depth.max(dt + 1);
                queue.push_back(s);
            }
        }
    }
    est.in_cells = depth.iter().filter(|&&d| d != u32::MAX).count();
    est.volume_fraction = est.in_cells as f64 / total as f64;
    est.depth = depth;
    Ok(est)
}

/// The estimate for a certificate's system, seeded by `E_c1` of its baseline.
pub fn estimate_for_controller(
    ctrl: &Controller,
    settings: &ReferenceSettings,
) -> Result<ReferenceEstimate, String> {
    estimate(&ctrl.system, |x| ctrl.nu(x) <= ctrl.c1, settings)
}

/// Settings of the sampled reference (`n ≥ 4`, or on request).
#[derive(Clone, Debug)]
pub struct SampledSettings {
    /// Initial states drawn uniformly from `X`.
    pub samples: usize,
    /// Closed-loop steps per controller and initial state.
    pub steps: usize,
    /// Grid points per input of the greedy rule on `ω` (tried where the saturated feedback
    /// fails).
    pub greedy_grid: usize,
    pub seed: u64,
    /// Wall-clock limit (the estimate then rests on the samples simulated so far, in chunks
    /// of `CHUNK`; the count is reported).
    pub time_limit: Option<std::time::Duration>,
}

impl Default for SampledSettings {
    fn default() -> Self {
        SampledSettings {
            samples: 2000,
            steps: 2000,
            greedy_grid: 5,
            seed: 0,
            time_limit: Some(std::time::Duration::from_secs(60)),
        }
    }
}

/// The sampled reference: the share of `X` from which one of the tool's controllers reaches
/// `E_c1` within the steps while staying in `X` — a NON-FORMAL estimate of the DOS (a lower
/// estimate: a better controller may reach more), with a 95 % Wilson interval — and the share
/// of those states that the certificate covers.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SampledReference {
    pub samples: usize,
    /// Samples that reached `E_c1`.
    pub reached: usize,
    pub volume_fraction: f64,
    pub ci95: [f64; 2],
    /// Of the reached samples, those in the certified set `D⁺`.
    pub certified: usize,
    pub covered: f64,
    pub covered_ci95: [f64; 2],
    /// Reached samples per controller that reached first (saturated feedback, greedy on ω).
    pub by_feedback: usize,
    pub by_greedy: usize,
    /// The time limit cut the sampling short.
    pub cut: bool,
    pub seconds: f64,
}

/// The 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (k as f64, n as f64);
    let z: f64 = 1.959_963_984_540_054;
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    [(c - h).max(0.0), (c + h).min(1.0)]
}

/// How many samples are simulated between two looks at the clock.
const CHUNK: usize = 64;

/// Whether `rule` brings `x0` into `E_c1` within `steps` steps, every state in `X`.
fn reaches(ctrl: &Controller, x0: &[f64], steps: usize, rule: impl Fn(&[f64]) -> Vec<f64>) -> bool {
    let sys = &ctrl.system;
    let mut x = x0.to_vec();
    let mut y = vec![0.0; x.len()];
    for _ in 0..steps {
        if ctrl.nu(&x) <= ctrl.c1 {
            return true;
        }
        let u = rule(&x);
        sys.step(&x, &u, &mut y);
        if !sys.in_domain(&y) || y.iter().any(|v| !v.is_finite()) {
            return false;
        }
        std::mem::swap(&mut x, &mut y);
    }
    ctrl.nu(&x) <= ctrl.c1
}

/// The sampled reference for a certificate's controller (deterministic for the seed when the
/// time limit is not hit; samples in fixed chunks, each sample's outcome independent of the
/// thread count).
pub fn sampled(ctrl: &Controller, s: &SampledSettings) -> SampledReference {
    use rand::{Rng, SeedableRng};
    let t0 = std::time::Instant::now();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed ^ 0x0005_eed0_f2ef);
    let dom = &ctrl.system.domain;
    let pts: Vec<Vec<f64>> = (0..s.samples)
        .map(|_| dom.iter().map(|d| rng.gen_range(d.lo..=d.hi)).collect())
        .collect();
    // (reached by feedback, reached by greedy, in the certified set)
    let mut outcomes: Vec<(bool, bool, bool)> = Vec::with_capacity(pts.len());
    let mut cut = false;
    let pb = crate::progress::bar(pts.len() as u64, "reference", false);
    for chunk in pts.chunks(CHUNK) {
        if s.time_limit.is_some_and(|t| t0.elapsed() > t) {
            cut = true;
            break;
        }
        let part: Vec<(bool, bool, bool)> = chunk
            .par_iter()
            .map(|x0| {
                let fb = reaches(ctrl, x0, s.steps, |x| ctrl.saturated_input(x));
                let gr = !fb && reaches(ctrl, x0, s.steps, |x| ctrl.greedy_input(x, s.greedy_grid));
                (fb, gr, (fb || gr) && ctrl.in_certified_set(x0))
            })
            .collect();
        outcomes.extend(part);
        pb.inc(chunk.len() as u64);
    }
    pb.finish_and_clear();
    let n = outcomes.len();
    let by_feedback = outcomes.iter().filter(|o| o.0).count();
    let by_greedy = outcomes.iter().filter(|o| o.1).count();
    let reached = by_feedback + by_greedy;
    let certified = outcomes.iter().filter(|o| o.2).count();
    SampledReference {
        samples: n,
        reached,
        volume_fraction: if n > 0 {
            reached as f64 / n as f64
        } else {
            0.0
        },
        ci95: wilson95(reached, n),
        certified,
        covered: if reached > 0 {
            certified as f64 / reached as f64
        } else {
            0.0
        },
        covered_ci95: wilson95(certified, reached),
        by_feedback,
        by_greedy,
        cut,
        seconds: t0.elapsed().as_secs_f64(),
    }
}
