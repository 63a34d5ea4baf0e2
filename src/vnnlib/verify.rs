//! The VNN-COMP-style verifier: branch and bound over input boxes (midpoint bisection, as
//! everywhere in the tool) with node enclosures from IBP refined by CROWN (`crate::graph::crown`)
//! and falsification at box centres and seeded samples. Guarantees: `Unsat` only when every
//! disjunct of the violation was refuted on every box of a cover of its input box (each
//! refutation a sound lower bound strictly above the atom's bound); `Sat` only with a point of
//! the real input box at which interval evaluation proves every atom of one disjunct; the
//! search is deterministic for any thread count (boxes are processed in fixed-size batches in a
//! fixed order, samples are seeded per box) except for where a time limit cuts it.

use super::{Property, Term};
use crate::graph::crown::{output_sup, refined_bounds, Plan, Scratch};
use crate::graph::Graph;
use crate::interval::{volume_down, Interval};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// Settings of one verification.
#[derive(Clone, Debug)]
pub struct Settings {
    pub timeout: Option<Duration>,
    /// Memory budget of the box queue (MiB).
    pub memory_mb: u64,
    pub seed: u64,
    /// Boxes assessed per batch (fixed: the search does not depend on the thread count).
    pub batch: usize,
    /// Random samples for falsification over each disjunct's whole box before the search.
    pub samples: usize,
    /// Print progress lines on stderr.
    pub progress: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            timeout: None,
            memory_mb: crate::settings::default_memory_mb(),
            seed: 0,
            batch: 256,
            samples: 2000,
            progress: false,
        }
    }
}

/// The answer.
#[derive(Clone, Debug, PartialEq)]
pub enum Answer {
    /// The violation is impossible: the property holds.
    Unsat,
    /// A proved counterexample: inputs and the outputs at it (f64 evaluation).
    Sat {
        x: Vec<f64>,
        y: Vec<f64>,
    },
    /// Neither (why).
    Unknown(String),
    Timeout,
}

impl Answer {
    pub fn word(&self) -> &'static str {
        match self {
            Answer::Unsat => "unsat",
            Answer::Sat { .. } => "sat",
            Answer::Unknown(_) => "unknown",
            Answer::Timeout => "timeout",
        }
    }

    /// The result file of VNN-COMP: the word, and for `sat` the assignment.
    pub fn result_file(&self) -> String {
        match self {
            Answer::Sat { x, y } => {
                let mut s = String::from("sat\n(");
                let all: Vec<String> = x
                    .iter()
                    .enumerate()
                    .map(|(i, v)| format!("(X_{i} {})", super::exact_decimal(*v)))
                    .chain(
                        y.iter()
                            .enumerate()
                            .map(|(j, v)| format!("(Y_{j} {})", super::exact_decimal(*v))),
                    )
                    .collect();
                s.push_str(&all.join("\n "));
                s.push_str(")\n");
                s
            }
            a => format!("{}\n", a.word()),
        }
    }
}

/// Counts of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    pub boxes: u64,
    pub refuted_boxes: u64,
    pub max_queue: usize,
    pub seconds: f64,
    /// Fraction of the input volume (summed over disjunct groups) proved so far.
    pub proved_fraction: f64,
}

/// One box of the search and the disjuncts not yet refuted on it.
#[derive(Clone, Debug)]
struct Item {
    b: Vec<Interval>,
    active: Vec<u32>,
    depth: u32,
}

enum Assessed {
    Refuted,
    Sat(Vec<f64>),
    Split(Item, Item),
    Stuck,
}

/// Whether interval evaluation at the point `x` proves every atom of `term` (and `x` lies in
/// its real input box).
pub fn proves_violation(g: &Graph, prop: &Property, term: &Term, x: &[f64]) -> bool {
    let inner = match &term.inner {
        Some(b) => b,
        None => return false,
    };
    if !x.iter().zip(inner).all(|(v, i)| i.contains(*v)) {
        return false;
    }
    let xi: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
    let y = g.outputs_interval(&xi);
    term.atoms.iter().all(|&a| {
        let at = &prop.atoms[a];
        let s = at.coef.iter().fold(Interval::ZERO, |acc, &(j, c)| {
            acc + Interval::point(c) * y[j]
        });
        s.hi <= at.rhs.lo
    })
}

/// Whether the f64 evaluation at `x` satisfies the term's atoms (a hint).
fn looks_violated(prop: &Property, term: &Term, y: &[f64]) -> bool {
    term.atoms.iter().all(|&a| {
        let at = &prop.atoms[a];
        let s: f64 = at.coef.iter().map(|&(j, c)| c * y[j]).sum();
        s <= at.rhs.lo
    })
}

struct Search<'a> {
    g: &'a Graph,
    plan: Plan,
    prop: &'a Property,
}

impl Search<'_> {
    fn try_point(&self, terms: &[u32], x: &[f64]) -> Option<Vec<f64>> {
        let y = self.g.outputs_f64(x);
        for &t in terms {
            let term = &self.prop.terms[t as usize];
            if looks_violated(self.prop, term, &y) && proves_violation(self.g, self.prop, term, x) {
                return Some(x.to_vec());
            }
        }
        None
    }

    /// A point of the term boxes' inner parts near `c` (clamped), for falsification.
    fn clamp_inner(&self, t: u32, c: &[f64]) -> Option<Vec<f64>> {
        let inner = self.prop.terms[t as usize].inner.as_ref()?;
        Some(
            c.iter()
                .zip(inner)
                .map(|(v, i)| v.clamp(i.lo, i.hi))
                .collect(),
        )
    }

    fn assess(&self, it: Item, seed: u64, s: &mut Scratch) -> Assessed {
        let v = refined_bounds(self.g, &self.plan, &it.b, s);
        let mut active = Vec::with_capacity(it.active.len());
        // Per atom: (lower bound − rhs.hi, CROWN coefficients); computed once per box.
        let mut memo: Vec<Option<(f64, Vec<f64>)>> = vec![None; self.prop.atoms.len()];
        let mut score = vec![0.0f64; it.b.len()];
        for &t in &it.active {
            let term = &self.prop.terms[t as usize];
            let mut refuted = false;
            let mut best: Option<(f64, usize)> = None;
            for &a in &term.atoms {
                let (gap, _) = memo[a].get_or_insert_with(|| {
                    let at = &self.prop.atoms[a];
                    let neg: Vec<(usize, f64)> = at.coef.iter().map(|&(j, c)| (j, -c)).collect();
                    let (sup_neg, coef) = output_sup(self.g, &v, &it.b, &neg, s);
                    // inf Σ c·Y = −sup(−Σ c·Y); refuted when it exceeds rhs.hi strictly.
                    (-sup_neg - at.rhs.hi, coef)
                });
                if *gap > 0.0 {
                    refuted = true;
                    break;
                }
                if best.is_none_or(|(g, _)| *gap > g) {
                    best = Some((*gap, a));
                }
            }
            if refuted {
                continue;
            }
            if let Some((_, a)) = best {
                let coef = &memo[a].as_ref().expect("computed").1;
                for (d, sc) in score.iter_mut().enumerate() {
                    *sc += coef[d].abs() * it.b[d].width();
                }
            }
            active.push(t);
        }
        if active.is_empty() {
            return Assessed::Refuted;
        }
        // Falsification: the centre and one seeded sample of the box.
        let centre: Vec<f64> = it.b.iter().map(|i| i.mid()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let sample: Vec<f64> = it.b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
        for p in [&centre, &sample] {
            for &t in &active {
                if let Some(q) = self.clamp_inner(t, p) {
                    if let Some(x) = self.try_point(&[t], &q) {
                        return Assessed::Sat(x);
                    }
                }
            }
        }
        // Split the dimension that most reduces the closest atom's bound (|coef|·width).
        let dim = score
            .iter()
            .enumerate()
            .filter(|(d, _)| crate::bnb::split_point(it.b[*d].lo, it.b[*d].hi).is_some())
            .max_by(|a, b| a.1.total_cmp(b.1))
            .filter(|(_, s)| **s > 0.0)
            .map(|(d, _)| d)
            .or_else(|| crate::bnb::widest_dim(&it.b));
        let d = match dim {
            Some(d) => d,
            None => return Assessed::Stuck,
        };
        let m = crate::bnb::split_point(it.b[d].lo, it.b[d].hi).expect("splittable");
        let (mut lo, mut hi) = (it.b.clone(), it.b);
        lo[d].hi = m;
        hi[d].lo = m;
        let mk = |b| Item {
            b,
            active: active.clone(),
            depth: it.depth + 1,
        };
        Assessed::Split(mk(lo), mk(hi))
    }
}

/// Verify `prop` on `g` (outputs and inputs as the property numbers them).
pub fn verify(g: &Graph, prop: &Property, st: &Settings) -> (Answer, Stats) {
    let start = Instant::now();
    let mut stats = Stats::default();
    let search = Search {
        g,
        plan: Plan::new(g),
        prop,
    };
    // Disjuncts with the same input box are searched together.
    let mut groups: Vec<(Vec<Interval>, Vec<u32>)> = Vec::new();
    for (t, term) in prop.terms.iter().enumerate() {
        match groups.iter_mut().find(|(b, _)| *b == term.outer) {
            Some(gr) => gr.1.push(t as u32),
            None => groups.push((term.outer.clone(), vec![t as u32])),
        }
    }
    // Falsification by sampling first (seeded).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(st.seed);
    for (b, terms) in &groups {
        for _ in 0..st.samples {
            let p: Vec<f64> = b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
            for &t in terms {
                if let Some(q) = search.clamp_inner(t, &p) {
                    if let Some(x) = search.try_point(&[t], &q) {
                        stats.seconds = start.elapsed().as_secs_f64();
                        let y = g.outputs_f64(&x);
                        return (Answer::Sat { x, y }, stats);
                    }
                }
            }
        }
    }
    let item_bytes = (g.n_inputs * 16 + 64 + 4 * prop.terms.len().min(64)) as u64;
    let max_queue = ((st.memory_mb << 20) / item_bytes.max(1)).max(16) as usize;
    let total_volume: f64 = groups.iter().map(|(b, _)| volume_down(b)).sum();
    let mut proved_volume = 0.0;
    let mut last_report = Instant::now();
    for (b, terms) in &groups {
        let mut queue = vec![Item {
            b: b.clone(),
            active: terms.clone(),
            depth: 0,
        }];
        while !queue.is_empty() {
            if st.timeout.is_some_and(|t| start.elapsed() > t) {
                stats.seconds = start.elapsed().as_secs_f64();
                stats.proved_fraction = proved_volume / total_volume.max(f64::MIN_POSITIVE);
                return (Answer::Timeout, stats);
            }
            let take = queue.len().min(st.batch);
            let batch: Vec<Item> = queue.split_off(queue.len() - take);
            let base = stats.boxes;
            let results: Vec<Assessed> = batch
                .into_par_iter()
                .enumerate()
                .map_init(Scratch::default, |s, (k, it)| {
                    let seed = st.seed ^ (base + k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
                    search.assess(it, seed, s)
                })
                .collect();
            stats.boxes += take as u64;
            for r in results {
                match r {
                    Assessed::Refuted => stats.refuted_boxes += 1,
                    Assessed::Sat(x) => {
                        stats.seconds = start.elapsed().as_secs_f64();
                        let y = g.outputs_f64(&x);
                        return (Answer::Sat { x, y }, stats);
                    }
                    Assessed::Split(a, b) => {
                        queue.push(b);
                        queue.push(a);
                    }
                    Assessed::Stuck => {
                        stats.seconds = start.elapsed().as_secs_f64();
                        return (
                            Answer::Unknown("a box too small to bisect is still open".into()),
                            stats,
                        );
                    }
                }
            }
            // Volume of refuted boxes is tracked through what is still queued.
            stats.max_queue = stats.max_queue.max(queue.len());
            if queue.len() > max_queue {
                stats.seconds = start.elapsed().as_secs_f64();
                return (
                    Answer::Unknown(format!(
                        "memory budget: the box queue exceeded {} boxes ({} MiB)",
                        max_queue, st.memory_mb
                    )),
                    stats,
                );
            }
            if st.progress && last_report.elapsed() > Duration::from_secs(2) {
                last_report = Instant::now();
                let open: f64 = queue.iter().map(|i| volume_down(&i.b)).sum();
                let frac = (proved_volume + volume_down(b) - open) / total_volume;
                crate::progress::line(&format!(
                    "  vnnlib: {} boxes, {} open, {:.4}% of the volume proved, {:.1} s",
                    stats.boxes,
                    queue.len(),
                    100.0 * frac,
                    start.elapsed().as_secs_f64()
                ));
            }
        }
        proved_volume += volume_down(b);
    }
    stats.seconds = start.elapsed().as_secs_f64();
    stats.proved_fraction = 1.0;
    (Answer::Unsat, stats)
}
