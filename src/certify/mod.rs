//! Certifier: proves the conditions of the theorem in `DESIGN.md` for a trained model — C1 and
//! C2 (`quadratic.rs`), C3 and C4 (`value.rs`) — and assembles the certificate of
//! `certs/SCHEMA.md` (`certificate.rs`); `shard.rs` runs the same C4 passes as rounds of shard
//! jobs (plan, shards, merge) with the same level search. Guarantees: levels are chosen by
//! sampling (hints) and then proved by branch-and-bound; whatever is not proved shrinks the level
//! it would have violated (`levels.rs`, so the certificate stays true) and is listed as unproved;
//! the certificate is a pure function of the model and the settings (no timings inside,
//! byte-identical for any thread count and any number of shards).

pub mod certificate;
pub mod extension;
pub mod fixed_point;
pub mod held;
pub mod levels;
pub mod lp;
pub mod matrix;
pub mod milp;
pub mod net;
pub mod quadratic;
pub mod shard;
pub mod slack;
pub mod value;
pub mod window;

pub use crate::settings::CertifySettings;
pub use certificate::{leaf_counts, model_hash, write_certificate, Unproved, MAX_LISTED};

use crate::bnb::{self, Budget, Outcome};
use crate::error::{CliError, InputError};
use crate::interval::{round, volume_down, Interval};
use crate::quadratic::Quadratic;
use crate::schema::{
    Certificate, Conditions, LeafKind, ModelFile, Partition, Summary, Theorem, CERT_SCHEMA_VERSION,
};
use crate::settings::BaselineSettings;
use crate::system::System;
use certificate::{condition_summary, record_failures, trim_unproved};
use levels::{shrink_search, Pass, ShrinkState};
use net::StateNet;
use quadratic::EllipsoidProof;
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;
use std::time::Instant;
use value::{WitnessMemo, C3, C4};

/// Everything `certify` produces: the certificate plus run facts that stay out of it.
pub struct CertifyOutcome {
    pub cert: Certificate,
    pub unproved: Vec<Unproved>,
    /// Seconds per stage.
    pub timings: Vec<(String, f64)>,
    /// Leaves per second per condition.
    pub rates: Vec<(String, f64)>,
    /// C3's level search: passes, and levels refuted by MILP points (empty after a merge: C3
    /// ran in the plan).
    pub c3_search: levels::SearchFacts,
}

/// Sample `count` points uniformly in `X` (deterministic for the seed).
fn sample_points(sys: &System, count: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            sys.domain
                .iter()
                .map(|d| rng.gen_range(d.lo..=d.hi))
                .collect()
        })
        .collect()
}

/// Starts of each MILP counterexample search of C3 (each runs up to `MilpLimits::rounds` MILPs).
const MILP_STARTS: usize = 3;

/// What every condition needs, prepared once: the system, `ν`, the network, the samples.
struct Problem<'a> {
    model: &'a ModelFile,
    settings: CertifySettings,
    sys: System,
    net: StateNet,
    nu: Quadratic,
    /// The proved `c2` (−∞ until C1/C2 are proved): C4 exempts boxes inside `E_c2`, where the
    /// ν-controller (C1/C2) drives.
    c2: f64,
    /// `X`, the region of C3 and C4.
    region: Vec<Interval>,
    pts: Vec<Vec<f64>>,
    omegas: Vec<f64>,
    quiet: bool,
    unproved: Vec<Unproved>,
    timings: Vec<(String, f64)>,
    rates: Vec<(String, f64)>,
    /// C4's witness searches do not depend on the levels: a pass after a failing one reuses
    /// them (same verdicts, so the same tree as a fresh pass, in a fraction of the time).
    c4_memo: WitnessMemo,
    /// The model's policy, when the settings use it.
    policy: Option<crate::policy::Policy>,
    /// The f64 network the MILP counterexamples of C3 encode.
    milp_net: milp::MilpNet,
    c3_search: levels::SearchFacts,
}

/// C3's result: the level `ω1` and its partition.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct C3Result {
    target: f64,
    omega1: f64,
    partition: Partition,
}

/// Where C4's level search stands between passes (a plan file records it between rounds of
/// shard jobs).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct C4Search {
    /// The target of `ω2` (the sampled hint or the setting).
    target: f64,
    /// `ω1` as the search left it (a collapsing band lowers it with `ω2`).
    omega1: f64,
    /// The search over `ω2`.
    shrink: ShrinkState,
    /// The failing boxes of the passes run so far.
    unproved: Vec<Unproved>,
}

/// One pass of C4: its number (from 0) and band.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct C4Pass {
    pass: usize,
    omega1: f64,
    omega2: f64,
}

impl C4Search {
    /// The next pass: at the search's `ω2`; a band that collapsed (`ω2 < ω1`) lowers `ω1`
    /// with it (C3 stays valid for a smaller `ω1`: its leaves are excluded above the old `ω1`
    /// or inside `E_c2`), and the pass proves C4 on the level set `{ω = ω2}`.
    fn next_pass(&self) -> C4Pass {
        let omega2 = self.shrink.level;
        C4Pass {
            pass: self.shrink.k,
            omega1: if omega2 < self.omega1 {
                omega2
            } else {
                self.omega1
            },
            omega2,
        }
    }
}

impl C4Pass {
    fn message(&self) -> String {
        format!(
            "C4 pass {} at ω1 = {:.6}, ω2 = {:.6} (ω decreases on the band)",
            self.pass + 1,
            self.omega1,
            self.omega2
        )
    }
}

/// C4's result: the band `[ω1, ω2]` (ω1 may have been lowered with a collapsing band), its
/// partition, and C3's partition when the fallback replaced it.
struct C4Result {
    target: f64,
    omega1: f64,
    omega2: f64,
    out: Outcome<Vec<f64>>,
    c3_replacement: Option<Partition>,
}

impl<'a> Problem<'a> {
    fn new(
        model: &'a ModelFile,
        settings: &CertifySettings,
        quiet: bool,
    ) -> Result<Problem<'a>, CliError> {
        let sys = System::from_spec(model.system.clone(), "model.system")?;
        let n = sys.n;
        let mut settings = settings.clone();
        // With the extension, C5's in_d leaves measure D, so C4 needs no volume refinement.
        let default_depth = if settings.extension { 0 } else { 3 * (n + 4) };
        settings.volume_depth = Some(
            settings
                .volume_depth
                .unwrap_or(default_depth.min(settings.max_depth_c4)),
        );
        let net =
            StateNet::new(&model.network, n).map_err(|e| InputError::new("model", "network", e))?;
        use crate::settings::PolicyMode;
        let policy = match (&model.policy, settings.policy) {
            (_, PolicyMode::Off) | (None, PolicyMode::Auto) => None,
            (None, PolicyMode::Only) => {
                return Err(InputError::new(
                    "model",
                    "policy",
                    "certification.policy is \"only\" but the model has no policy",
                )
                .into())
            }
            (Some(p), _) => Some(
                crate::policy::Policy::from_spec(p, &sys)
                    .map_err(|(f, m)| InputError::new("model", f, m))?,
            ),
        };
        let nu = Quadratic::at_point(&model.baseline.p, &sys.x_eq);
        let pts = sample_points(&sys, settings.samples, settings.seed);
        let omegas: Vec<f64> = pts.iter().map(|x| net.eval(x)).collect();
        // An entry takes about a quarter of a leaf's bytes: a sixteenth of the memory budget.
        let memo_entries = crate::settings::leaf_budget(settings.memory_budget_mb, n) / 4;
        Ok(Problem {
            model,
            region: sys.domain.clone(),
            settings,
            sys,
            net,
            nu,
            c2: f64::NEG_INFINITY,
            pts,
            omegas,
            quiet,
            unproved: Vec::new(),
            timings: Vec::new(),
            rates: Vec::new(),
            c4_memo: WitnessMemo::new(memo_entries as usize),
            policy,
            milp_net: milp::MilpNet::new(&model.network, n),
            c3_search: Default::default(),
        })
    }

    fn budget(&self, depth: usize) -> Budget {
        Budget {
            max_depth: depth,
            time_limit: self.settings.clock.limit(self.settings.time_limit_s),
            stop_on_failure: false,
            max_leaves: Some(crate::settings::leaf_budget(
                self.settings.memory_budget_mb,
                self.region.len(),
            )),
        }
    }

    /// C1 and C2 from the model's `P` and `K`: the given proof when it is for them, else proved
    /// here starting at the model's levels.
    fn c1_c2(
        &mut self,
        baseline: &BaselineSettings,
        given: Option<&EllipsoidProof>,
    ) -> Result<EllipsoidProof, CliError> {
        let t = Instant::now();
        let spec = &self.model.baseline;
        let ell = match given {
            Some(e) if e.p == spec.p && e.k == spec.k && e.kappa == baseline.kappa() => e.clone(),
            _ => quadratic::prove_ellipsoids(
                &self.sys,
                &spec.p,
                &spec.k,
                baseline,
                Some((spec.c1, spec.c2)),
            )
            .map_err(|e| CliError::Failed(format!("{}: {e}", self.sys.file)))?,
        };
        self.timings
            .push(("c1+c2".to_string(), t.elapsed().as_secs_f64()));
        // ν is centred on the proved centre box B̂ from here on (C3, C4, C5, the volumes).
        self.nu = Quadratic::new(&spec.p, ell.centre.centre.clone());
        self.c2 = ell.c2;
        if !self.quiet {
            eprintln!("fixed point  {}", ell.centre.describe());
        }
        if !(ell.c1 > 0.0 && ell.c2 >= ell.c1) {
            return Err(CliError::Failed(format!(
                "the baseline proved no ellipsoid (c1 = {}, c2 = {}): nothing to build on",
                ell.c1, ell.c2
            )));
        }
        Ok(ell)
    }

    fn c3_at(&self, c2: f64, omega1: f64) -> C3<'_> {
        C3 {
            net: &self.net,
            nu: &self.nu,
            c2,
            omega1,
        }
    }

    /// The MILP counterexample search of C3 before pass `k` at `omega1` (`milp.rs`): a line per
    /// MILP (point, ω, time), and the proved point of least ω if it refutes `omega1`.
    fn c3_milp(
        &self,
        c2: f64,
        starts: &[Vec<f64>],
        visited: &mut Vec<Vec<f64>>,
        k: usize,
        omega1: f64,
    ) -> Option<milp::Counterexample> {
        let search = milp::C3Milp {
            milp: &self.milp_net,
            net: &self.net,
            nu: &self.nu,
            c2,
            region: &self.region,
            limits: milp::MilpLimits::default(),
            // At most half of C3's time left, so that the passes keep theirs.
            deadline: self
                .settings
                .clock
                .remaining()
                .map(|r| Instant::now() + r / 2),
        };
        let _beat = (!self.quiet).then(|| crate::progress::heartbeat("C3 MILP"));
        let say = |m: &str| {
            if !self.quiet {
                crate::progress::line(m);
            }
        };
        let fmt_x = |x: &[f64]| {
            x.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let cx = search.search(starts, visited, |r| {
            let what = match (&r.point, &r.proved) {
                (None, _) => "no point (infeasible or no solution within the limits)".to_string(),
                (Some(q), None) => format!(
                    "ω ≈ {:.6} at ({}), ν > c2 not proved there",
                    q.omega,
                    fmt_x(&q.x)
                ),
                (Some(q), Some(cx)) => format!(
                    "ω ∈ [{:.6}, {:.6}] at ({}), ν ≥ {:.6} > c2 proved{}",
                    cx.omega.lo,
                    cx.omega.hi,
                    fmt_x(&q.x),
                    cx.nu.lo,
                    if q.optimal {
                        ""
                    } else {
                        " (cut by the node or time limit)"
                    }
                ),
            };
            say(&format!(
                "  C3 MILP before pass {} (start {}, round {}, {} binaries): {what}, {:.2} s",
                k + 1,
                r.start + 1,
                r.round + 1,
                r.point.as_ref().map_or(0, |q| q.binaries),
                r.seconds
            ));
        })?;
        if !(cx.omega.hi <= omega1) {
            return None;
        }
        say(&format!(
            "  C3 level ω1 = {omega1:.6} refuted by the MILP point ({}): ω ≤ {:.6} there with ν > c2; ω1 → {:.6}",
            fmt_x(&cx.x),
            cx.omega.hi,
            slack::strictly_below(cx.omega.lo)
        ));
        Some(cx)
    }

    /// C3 (`ω ≤ ω1 ⇒ ν ≤ c2`): `ω1` from the sampled hint, shrunk below every failing box.
    fn c3(&mut self, c2: f64) -> C3Result {
        let t = Instant::now();
        let s = &self.settings;
        let sampled = self
            .pts
            .iter()
            .zip(&self.omegas)
            .filter(|(x, _)| self.nu.eval(x) > c2)
            .map(|(_, w)| *w)
            .fold(f64::INFINITY, f64::min);
        let target = s.omega1.unwrap_or(sampled * s.level_backoff);
        let target = if target.is_finite() {
            target
        } else {
            self.omegas.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
        };
        let budget = self.budget(s.max_depth_c3);
        let unproved = std::cell::RefCell::new(Vec::new());
        // The MILP's starts: the sampled points outside E_c2 of least ω, then before a later pass
        // the centres of the previous pass's most level-limiting failing leaves.
        let mut outside: Vec<(f64, usize)> = (0..self.pts.len())
            .filter(|&i| self.nu.eval(&self.pts[i]) > c2)
            .map(|i| (self.omegas[i], i))
            .collect();
        outside.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let starts = std::cell::RefCell::new(
            outside
                .iter()
                .take(MILP_STARTS)
                .map(|&(_, i)| self.pts[i].clone())
                .collect::<Vec<_>>(),
        );
        let mut visited = Vec::new();
        let facts = std::cell::RefCell::new(levels::SearchFacts::default());
        let found = shrink_search(
            target,
            s.passes,
            slack::strictly_below,
            |k, omega1| {
                if !s.milp {
                    return None;
                }
                let cx = self.c3_milp(c2, &starts.borrow(), &mut visited, k, omega1)?;
                let lo: Vec<f64> = cx.x.clone();
                unproved.borrow_mut().push(Unproved {
                    condition: "C3".into(),
                    lo: lo.clone(),
                    hi: lo,
                    kind: LeafKind::Refuted,
                    why: format!(
                        "a MILP point re-verified in interval arithmetic: ν(x) ≥ {:e} > c2 and ω(x) ≤ {:e}, so C3 fails at every ω1 ≥ ω(x)",
                        cx.nu.lo, cx.omega.hi
                    ),
                    forced_level: cx.omega.lo,
                });
                facts.borrow_mut().refuted.push(cx.omega.hi);
                Some(cx.omega.lo)
            },
            |k, omega1| {
                let t = Instant::now();
                let out = crate::progress::solve(
                    &self.c3_at(c2, omega1),
                    &self.region,
                    &budget,
                    self.quiet,
                    &format!("C3 pass {} at ω1 = {omega1:.6} (ω ≤ ω1 ⇒ ν ≤ c2)", k + 1),
                );
                let mut list = unproved.borrow_mut();
                let first = list.len();
                let forced = record_failures(&self.net, &out, "C3", &mut list, false, false);
                facts.borrow_mut().passes.push(levels::Attempt {
                    level: omega1,
                    proved: forced.is_infinite(),
                    leaves: out.stats.leaves(),
                    seconds: t.elapsed().as_secs_f64(),
                });
                let mut failing: Vec<&Unproved> = list[first..].iter().collect();
                failing.sort_by(|a, b| a.forced_level.total_cmp(&b.forced_level));
                *starts.borrow_mut() = failing
                    .iter()
                    .take(MILP_STARTS)
                    .map(|u| u.lo.iter().zip(&u.hi).map(|(a, b)| 0.5 * (a + b)).collect())
                    .collect();
                Pass { out, forced }
            },
            |_| false,
        );
        let unproved = unproved.into_inner();
        let facts = facts.into_inner();
        if !self.quiet {
            crate::progress::line(&format!(
                "  C3: {} passes, {} leaves ({} on levels proved false), {} levels refuted by MILP points",
                facts.passes.len(),
                facts.leaves(),
                facts.false_level_leaves(),
                facts.refuted.len()
            ));
        }
        self.c3_search = facts;
        self.unproved.extend(unproved);
        let partition =
            bnb::to_partition_with(&self.region, &found.out, |_: &()| Vec::new(), |_, _, _| {});
        let dt = t.elapsed().as_secs_f64();
        self.timings.push(("c3".to_string(), dt));
        self.rates
            .push(("c3".to_string(), found.leaves as f64 / dt.max(1e-9)));
        C3Result {
            target,
            omega1: found.level,
            partition,
        }
    }

    fn c4_at(&self, omega1: f64, omega2: f64) -> C4<'_> {
        let s = &self.settings;
        C4 {
            net: &self.net,
            sys: &self.sys,
            nu: &self.nu,
            c2: self.c2,
            omega1,
            omega2,
            delta_omega: s.delta_omega,
            candidates: if s.policy == crate::settings::PolicyMode::Only {
                Vec::new()
            } else {
                crate::grid::input_grid(&self.sys.input_box, s.u_grid)
            },
            tries: s.tries,
            refute_depth: s.refute_depth,
            lp_depth: s.lp_depth,
            volume_depth: s.volume_depth.unwrap_or(0),
            memo: Some(&self.c4_memo),
            policy: self.policy.as_ref(),
        }
    }

    /// C4's level search at its start: the target `ω2` (the sampled hint: the smallest sampled
    /// `ω` in the band where no grid input decreases `ω` by `2δω`, backed off; or the setting).
    /// Points inside `E_c2` count although C4 exempts them: skipping them raised the
    /// cart-pole's target from −0.037 to 0.385 (its first pass had not finished after 14
    /// minutes) and gave a retrained chain the band `[−0.008, 0.132]`, whose first pass took
    /// 23 minutes and failed to the empty band.
    fn c4_start(&self, c3: &C3Result) -> C4Search {
        let s = &self.settings;
        let n = self.sys.n;
        let grid = crate::grid::input_grid(&self.sys.input_box, s.u_grid);
        let mut sampled = f64::INFINITY;
        let mut y = vec![0.0; n];
        for (x, &w) in self.pts.iter().zip(&self.omegas) {
            if w <= c3.omega1 || w >= sampled {
                continue;
            }
            let ok = grid.iter().any(|u| {
                self.sys.step(x, u, &mut y);
                self.sys.in_domain(&y) && self.net.eval(&y) - w <= -2.0 * s.delta_omega
            });
            if !ok {
                sampled = w;
            }
        }
        let omega_max = self.omegas.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
        let target = s.omega2.unwrap_or_else(|| {
            if sampled.is_finite() {
                c3.omega1 + (sampled - c3.omega1) * s.level_backoff
            } else {
                omega_max
            }
        });
        let target = target.max(c3.omega1);
        C4Search {
            target,
            omega1: c3.omega1,
            shrink: ShrinkState::new(target, s.passes),
            unproved: Vec::new(),
        }
    }

    /// Account for C4 pass `pass` (its outcome `out`): failures are listed, the level search
    /// moves on. Returns whether the search is over.
    fn c4_record(&self, search: &mut C4Search, pass: &C4Pass, out: &Outcome<Vec<f64>>) -> bool {
        search.omega1 = pass.omega1;
        if !self.quiet && self.policy.is_some() {
            let (mut proved, mut by_policy) = (0usize, 0usize);
            for node in &out.partition_nodes {
                if let bnb::BnbNode::Leaf {
                    verdict:
                        bnb::Verdict::Proved {
                            witness: Some(w), ..
                        },
                    ..
                } = node
                {
                    proved += 1;
                    by_policy += usize::from(value::is_policy_witness(w, self.sys.m));
                }
            }
            crate::progress::line(&format!(
                "  C4 pass {}: {by_policy} of {proved} proved leaves with the policy as witness",
                pass.pass + 1
            ));
        }
        // A pass that is not the last (and failed) is never written: its refuted leaves may
        // count at their points.
        let last = search.shrink.k + 1 >= search.shrink.limit;
        // A pass that is not the last and was cut by the clock: the boxes it cut off say
        // nothing about the level (their bounds are those of large unsplit boxes and would
        // collapse the band), so they are not listed, and the next pass tries at most a quarter
        // of the band (reusing the memo). Its proved failures still force the level below
        // them, so every listed box stays excluded at the final level. The last pass's tree is
        // written, so there every cut-off box forces the level as any failure does.
        let time_cut = out.stop == bnb::StopReason::TimeLimit && !last;
        let mut forced =
            record_failures(&self.net, out, "C4", &mut search.unproved, !last, time_cut);
        if time_cut {
            let quarter = pass.omega1 + 0.25 * (pass.omega2 - pass.omega1);
            forced = forced.min(quarter);
            if !self.quiet {
                crate::progress::line(&format!(
                    "  C4 pass {} cut by its time limit: the next pass tries ω2 below {quarter:.6}",
                    pass.pass + 1
                ));
            }
        }
        let omega1 = search.omega1;
        // A collapse of the band earns the passes of a fresh level search.
        search.shrink.record(
            forced,
            out.stats.leaves(),
            slack::strictly_below,
            |omega2| omega2 < omega1,
        )
    }

    /// C4's result from its finished search and the outcome of its last pass; if no band could
    /// be proved, the fallback to the empty band below `ω` on all of `X` (run here: two trees
    /// decided at their roots).
    fn c4_finish(
        &mut self,
        c2: f64,
        search: C4Search,
        out: Outcome<Vec<f64>>,
        started: Instant,
    ) -> C4Result {
        let s = &self.settings;
        let collapsed = !search.shrink.clean && search.shrink.level < search.omega1;
        self.unproved.extend(search.unproved);
        let mut result = C4Result {
            target: search.target,
            omega1: search.omega1,
            omega2: search.shrink.level,
            out,
            c3_replacement: None,
        };
        let mut leaves = search.shrink.leaves;
        if collapsed {
            // No band could be proved (the last pass lowered ω1 after it ran, so its "below ω1"
            // leaves are void). Fall back to the empty band below the least value of ω on X: C3
            // and C4 hold vacuously, D = E_c2 (C1 and C2 are proved), and the certificate stays
            // valid. The failures stay listed as unproved and the summary shows the collapse.
            let floor = slack::strictly_below(self.net.bounds(&self.region).lo);
            // Decided at the roots: no time limit, so a budget that ran out still gets them.
            let b3 = Budget {
                time_limit: None,
                ..self.budget(s.max_depth_c3)
            };
            let out3 = bnb::solve(&self.c3_at(c2, floor), &self.region, &b3, None);
            result.c3_replacement = Some(bnb::to_partition_with(
                &self.region,
                &out3,
                |_: &()| Vec::new(),
                |_, _, _| {},
            ));
            let budget = Budget {
                time_limit: None,
                ..self.budget(s.max_depth_c4)
            };
            result.out = bnb::solve(&self.c4_at(floor, floor), &self.region, &budget, None);
            leaves += result.out.stats.leaves();
            result.omega1 = floor;
            result.omega2 = floor;
            if !self.quiet {
                eprintln!(
                    "warning: C4 could not be proved on any band ({} unproved boxes); the \
                     certificate falls back to D = E_c2 (ω1 = ω2 = {floor:.6}, below ω on all of X)",
                    self.unproved.iter().filter(|u| u.condition == "C4").count()
                );
            }
        }
        let dt = started.elapsed().as_secs_f64();
        self.timings.push(("c4".to_string(), dt));
        self.rates
            .push(("c4".to_string(), leaves as f64 / dt.max(1e-9)));
        result
    }

    /// C4 (decrease of `ω` on the band `ω1 ≤ ω ≤ ω2`): `ω2` from the sampled hint, shrunk below
    /// every failing box; a collapsing band lowers `ω1` with it, and if no band survives the
    /// certificate falls back to the empty band below `ω` on all of `X`. One pass after the
    /// other in this process (a sharded certification runs the same passes as rounds of shard
    /// jobs, `shard.rs`).
    fn c4(&mut self, c2: f64, c3: &C3Result) -> C4Result {
        let t = Instant::now();
        let mut search = self.c4_start(c3);
        loop {
            let pass = search.next_pass();
            // Each pass reads the clock and takes at most half of what is left of C4's share,
            // so that a pass cut by its limit leaves time for the narrower band `c4_record`
            // gives the next one (the 4–6-state runs' first pass never finished, and its
            // band collapsed to the fallback D = E_c2).
            let mut budget = self.budget(self.settings.max_depth_c4);
            budget.time_limit = budget.time_limit.map(|d| d / 2);
            let out = crate::progress::solve(
                &self.c4_at(pass.omega1, pass.omega2),
                &self.region,
                &budget,
                self.quiet,
                &pass.message(),
            );
            if self.c4_record(&mut search, &pass, &out) {
                return self.c4_finish(c2, search, out, t);
            }
        }
    }

    /// A box around `D` (a hint for C5's window): the bounding box of `E_c2` and of the sampled
    /// points with `ω ≤ ω2`.
    fn d_hull(&self, c2: f64, omega2: f64) -> Vec<[f64; 2]> {
        let mut hull: Vec<[f64; 2]> = match self.nu.half_widths(c2) {
            Some(r) => self
                .sys
                .x_eq
                .iter()
                .zip(&r)
                .map(|(&c, &ri)| [c - ri, c + ri])
                .collect(),
            None => self.sys.domain.iter().map(|d| [d.lo, d.hi]).collect(),
        };
        for (x, &w) in self.pts.iter().zip(&self.omegas) {
            if w <= omega2 {
                for (h, &v) in hull.iter_mut().zip(x) {
                    h[0] = h[0].min(v);
                    h[1] = h[1].max(v);
                }
            }
        }
        hull
    }

    /// C5: the backward-reachable extension of `D = {ω ≤ ω2} ∪ E_c2` (none when switched off).
    fn c5(&mut self, c2: f64, omega2: f64) -> Option<extension::ExtensionResult> {
        let s = &self.settings;
        if !s.extension {
            return None;
        }
        let t = Instant::now();
        let n = self.sys.n;
        let default_base = match n {
            1 => 10,
            2 => 6,
            3 => 4,
            _ => 3,
        };
        let max_nodes = crate::settings::leaf_budget(s.memory_budget_mb, self.region.len());
        // The window's cells take at most an eighth of the budget (each is a tree of its own).
        let window = window::choose(
            &self.sys.domain,
            &self.sys.x_eq,
            &self.d_hull(c2, omega2),
            s.extension_window.as_ref(),
            s.extension_base,
            default_base,
            max_nodes / 8,
        );
        if window.cell_count() > max_nodes {
            // An explicit base or window finer than the budget: C5 is skipped, not started.
            crate::progress::line(&format!(
                "C5 skipped: its grid has {} cells at base {}, more than the memory budget's {max_nodes} tree nodes",
                window.cell_count(),
                window.base
            ));
            return None;
        }
        if !window.is_full() && !self.quiet {
            let r = window.region(&self.sys.domain);
            crate::progress::line(&format!(
                "C5 window: {} cells at base {} ({})",
                window.cell_count(),
                window.base,
                r.iter()
                    .map(|v| format!("[{:.4}, {:.4}]", v.lo, v.hi))
                    .collect::<Vec<_>>()
                    .join(" × ")
            ));
        }
        // 4-D at refine 3, not 2: the cart-pole's reach grows from 1.06 to 1.91 × vol(E_c2)
        // (C5 9 s → 282 s, 1.3 GB; README "Four states"); 5-D stays at 2 (16× the leaves).
        let refine = s.extension_refine.unwrap_or(match n {
            1 | 2 => 4,
            3 | 4 => 3,
            _ => 2,
        });
        let prob = extension::ExtensionProblem {
            sys: &self.sys,
            nu: &self.nu,
            net: &self.net,
            c2,
            omega2,
            omega_empty: omega2 < self.net.bounds(&self.region).lo,
            candidates: if s.policy == crate::settings::PolicyMode::Only {
                Vec::new()
            } else {
                crate::grid::input_grid(&self.sys.input_box, s.u_grid)
            },
            window,
            refine,
            stages: s.extension_stages.clone(),
            max_layers: s.extension_layers,
            tries: s.extension_tries,
            hold: s
                .extension_hold
                .unwrap_or_else(|| crate::settings::default_extension_hold(n)),
            policy: self.policy.as_ref(),
            policy_hold: s.policy_hold,
            time_limit: s.clock.limit(s.extension_time_limit_s),
            max_nodes,
        };
        let pb = crate::progress::status(self.quiet, "C5 layer 0 (the parts of X in D)");
        let r = prob.run(pb.as_ref());
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        let dt = t.elapsed().as_secs_f64();
        if !self.quiet {
            // C5's own total (the layer lines give only running times).
            let reach: u64 = r.summary.reach_per_layer.iter().sum();
            crate::progress::line(&format!(
                "  C5: {} layers, {reach} reach leaves, {} leaves in all, {dt:.1} s (stop: {})",
                r.layers, r.leaves, r.summary.stop
            ));
        }
        self.timings.push(("c5".to_string(), dt));
        self.rates
            .push(("c5".to_string(), r.leaves as f64 / dt.max(1e-9)));
        Some(r)
    }

    /// The certificate: C4's leaves marked `d` where they lie in `D`, the volume bound, the
    /// summaries, the theorem.
    fn assemble(
        self,
        baseline: &BaselineSettings,
        ell: EllipsoidProof,
        c3: C3Result,
        c4: C4Result,
        c5: Option<extension::ExtensionResult>,
    ) -> CertifyOutcome {
        let (c1, c2) = (ell.c1, ell.c2);
        let (omega1, omega2) = (c4.omega1, c4.omega2);
        let nu = &self.nu;
        let net = &self.net;
        let m = self.sys.m;
        // Mark leaves inside D = {ω ≤ ω2} ∪ E_c2: inside the ellipsoid by ν, or below ω2 by ω.
        let mut vol_d = 0.0;
        let mut vol_d_out = 0.0;
        let part4 = bnb::to_partition_with(
            &self.region,
            &c4.out,
            |u: &Vec<f64>| u.clone(),
            |b, verdict, leaf| {
                if let bnb::Verdict::Proved {
                    witness: Some(w), ..
                } = verdict
                {
                    if value::is_policy_witness(w, m) {
                        leaf.w = Some(crate::schema::WitnessKind::Policy);
                    }
                }
                let nb = nu.bound(b);
                if slack::at_most(nb.hi, c2)
                    || value::upper_at_most_escalated(net, b, net.bounds(b), omega2)
                {
                    leaf.d = Some(true);
                    vol_d = round::add_down(vol_d, volume_down(b));
                    if slack::above(nb.lo, c2) {
                        vol_d_out = round::add_down(vol_d_out, volume_down(b));
                    }
                }
            },
        );
        let part3 = c4.c3_replacement.unwrap_or(c3.partition);
        let unproved = trim_unproved(self.unproved);
        // Two sound lower bounds on vol(D): the d-leaves, or E_c2 itself plus the d-leaves wholly
        // outside it (disjoint from E_c2). The larger is claimed (and re-checked).
        let vol_x_up = crate::interval::volume_up(&self.region);
        let e_vol = nu.volume_lower(c2);
        let frac_leaves = round::div_down(vol_d, vol_x_up);
        let frac_ellipsoid = round::div_down(round::add_down(e_vol, vol_d_out), vol_x_up);
        // C5's in_d leaves bound vol(D) as well.
        let c5_in_d = c5.as_ref().map_or(0.0, |r| {
            round::div_down(r.in_d_volume, vol_x_up).max(round::div_down(
                round::add_down(e_vol, r.in_d_volume_outside_ellipsoid),
                vol_x_up,
            ))
        });
        let omega_fraction = slack::volume_claim(frac_leaves.max(frac_ellipsoid).max(c5_in_d));
        // With C5: the in_d and reach leaves, or E_c2 plus those of them outside it.
        let c5_fraction = c5.as_ref().map_or(0.0, |r| {
            round::div_down(r.volume, vol_x_up).max(round::div_down(
                round::add_down(e_vol, r.volume_outside_ellipsoid),
                vol_x_up,
            ))
        });
        let certified_fraction = omega_fraction.max(slack::volume_claim(c5_fraction));

        // Estimates (not claims): sampled points in D, or in a C5 leaf of D⁺.
        let c5_index = c5
            .as_ref()
            .and_then(|r| crate::partition::PartitionIndex::of(&r.partition).ok());
        let in_d = self
            .pts
            .iter()
            .zip(&self.omegas)
            .filter(|(x, w)| {
                **w <= omega2
                    || nu.eval(x) <= c2
                    || c5_index.as_ref().is_some_and(|idx| {
                        idx.find(x, |l| matches!(l.t, LeafKind::InD | LeafKind::Reach))
                            .is_some()
                    })
            })
            .count();
        let estimated = in_d as f64 / self.pts.len() as f64;
        let ellipsoid = nu.volume_fraction(c2, &self.sys.domain);

        let spec = &self.model.baseline;
        let mut conds = BTreeMap::new();
        conds.insert(
            "c1".to_string(),
            condition_summary(&ell.c1_proof.partition, spec.c1, c1),
        );
        conds.insert(
            "c2".to_string(),
            condition_summary(&ell.c2_proof, spec.c2, c2),
        );
        conds.insert(
            "c3".to_string(),
            condition_summary(&part3, c3.target, omega1),
        );
        conds.insert(
            "c4".to_string(),
            condition_summary(&part4, c4.target, omega2),
        );
        if let Some(r) = &c5 {
            conds.insert(
                "c5".to_string(),
                condition_summary(&r.partition, r.layers as f64, r.layers as f64),
            );
        }
        let cert = Certificate {
            format: "dosverify-certificate".into(),
            schema_version: CERT_SCHEMA_VERSION,
            tool_version: crate::TOOL_VERSION.into(),
            model_sha256: model_hash(self.model),
            model: self.model.clone(),
            settings: serde_json::json!({
                "certification": self.settings,
                "baseline": baseline,
            }),
            theorem: Theorem {
                x_eq: self.sys.x_eq.clone(),
                u_eq: self.sys.u_eq.clone(),
                p: spec.p.clone(),
                k: spec.k.clone(),
                c1,
                kappa: ell.kappa,
                c2,
                delta_nu: ell.delta_nu,
                omega1,
                omega2,
                delta_omega: self.settings.delta_omega,
                centre: self.nu.centre.iter().map(|c| [c.lo, c.hi]).collect(),
                fixed_point: ell.centre.fixed_point.clone(),
                extension_layers: c5.as_ref().map_or(0, |r| r.layers),
            },
            conditions: Conditions {
                c1: ell.c1_proof,
                c2: ell.c2_proof,
                c2_matrix: ell.c2_matrix,
                c3: part3,
                c4: part4,
                c5: c5.as_ref().map(|r| r.partition.clone()),
            },
            unproved: unproved.clone(),
            summary: Summary {
                omega1,
                omega2,
                c1,
                c2,
                omega_volume_fraction: omega_fraction,
                certified_volume_fraction: certified_fraction,
                estimated_volume_fraction: estimated,
                ellipsoid_volume_fraction: ellipsoid,
                conditions: conds,
                extension: c5.map(|r| r.summary),
            },
        };
        CertifyOutcome {
            cert,
            unproved,
            timings: self.timings,
            rates: self.rates,
            c3_search: self.c3_search,
        }
    }
}

/// Prove the theorem's conditions for `model` and build the certificate (C1 and C2 are proved
/// here from the model's `P`, `K`, starting at the model's levels).
pub fn certify(
    model: &ModelFile,
    settings: &CertifySettings,
    baseline: &BaselineSettings,
    quiet: bool,
) -> Result<CertifyOutcome, CliError> {
    certify_with(model, settings, baseline, None, quiet)
}

/// As `certify`, reusing an already proved C1/C2 (e.g. the baseline stage's) when it is for
/// the model's `P`, `K` and `κ`.
pub fn certify_with(
    model: &ModelFile,
    settings: &CertifySettings,
    baseline: &BaselineSettings,
    ellipsoids: Option<&EllipsoidProof>,
    quiet: bool,
) -> Result<CertifyOutcome, CliError> {
    let t_all = Instant::now();
    let mut pr = Problem::new(model, settings, quiet)?;
    // The certification's time, shared by weight: C1/C2 10, C3 10, C4 40, C5 the rest (each
    // share a fraction of what is left, so unused time passes on).
    let clock = settings.clock.clone();
    let mut baseline = baseline.resolved(&pr.sys);
    baseline.clock = clock.share(10.0, 100.0);
    let ell = pr.c1_c2(&baseline, ellipsoids)?; // C1, C2: the ellipsoids E_c1 ⊆ E_c2
    pr.settings.clock = clock.share(10.0, 90.0);
    let c3 = pr.c3(ell.c2); // C3: ω ≤ ω1 ⇒ ν ≤ c2
    pr.settings.clock = clock.share(40.0, 80.0);
    let c4 = pr.c4(ell.c2, &c3); // C4: ω decreases on the band ω1 ≤ ω ≤ ω2
    pr.settings.clock = clock.clone();
    let mut out = certify_finish(pr, &baseline, ell, c3, c4);
    out.timings
        .push(("total".to_string(), t_all.elapsed().as_secs_f64()));
    Ok(out)
}

/// After C4 (in `certify`, or in the merge of a sharded certification): C5 and the certificate.
fn certify_finish(
    mut pr: Problem<'_>,
    baseline: &BaselineSettings,
    ell: EllipsoidProof,
    c3: C3Result,
    c4: C4Result,
) -> CertifyOutcome {
    let c5 = pr.c5(ell.c2, c4.omega2); // C5: D⁺ = D ∪ layers reaching D
    pr.assemble(baseline, ell, c3, c4, c5)
}
