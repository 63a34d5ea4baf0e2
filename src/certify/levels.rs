//! Level searches, the one home of how a certified level is found: the shrink-and-search loop
//! (run the proof at a target level; every failing leaf forces the level strictly below the bound
//! that failed; repeat at the shrunk level, so the final tree is clean and the failures are
//! listed apart), and the descending search of the ellipsoid levels. Guarantee: a returned level
//! comes with the outcome of a complete proof at exactly that level, unless `clean` says
//! otherwise; the searches are deterministic.

use crate::bnb::Outcome;

/// One attempt of a level search.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Attempt {
    pub level: f64,
    pub proved: bool,
    pub leaves: u64,
    pub seconds: f64,
}

/// Run facts of a shrink search (not in the certificate): its passes, and the bounds `ω(x).hi`
/// of the proved counterexamples that refuted levels before a pass.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SearchFacts {
    pub passes: Vec<Attempt>,
    pub refuted: Vec<f64>,
}

impl SearchFacts {
    /// Leaves of the passes run at a level proved false (at or above a counterexample's bound).
    pub fn false_level_leaves(&self) -> u64 {
        let least = self.refuted.iter().fold(f64::INFINITY, |a, &b| a.min(b));
        self.passes
            .iter()
            .filter(|p| p.level >= least)
            .map(|p| p.leaves)
            .sum()
    }

    pub fn leaves(&self) -> u64 {
        self.passes.iter().map(|p| p.leaves).sum()
    }
}

/// Search a large level in `[lo, hi]` for which `run(level)` is complete: first `hi`, then
/// descending `hi·(1 − step·2^k)` for `k = 0, 1, ...` while above `lo`, then `lo`. Failing
/// attempts are cheap (`stop_on_failure`), so the first success is taken: the result is within
/// a factor `1 − step·2^k` of the largest provable level below `hi` for the `k` reached. An
/// attempt cut by its time or memory budget (not by a failure) ends the descent: the levels just
/// below cost about as much, so the search goes straight to `lo`.
pub fn level_search<W>(
    lo: f64,
    hi: f64,
    step: f64,
    mut run: impl FnMut(f64) -> Option<Outcome<W>>,
    attempts: &mut Vec<Attempt>,
) -> Option<(f64, Outcome<W>)> {
    let mut cut = false;
    let mut try_level = |c: f64, attempts: &mut Vec<Attempt>, cut: &mut bool| {
        let t = std::time::Instant::now();
        let out = run(c);
        let ok = out.as_ref().is_some_and(|o| o.complete());
        *cut |= out.as_ref().is_some_and(|o| {
            matches!(
                o.stop,
                crate::bnb::StopReason::MemoryBudget | crate::bnb::StopReason::TimeLimit
            )
        });
        attempts.push(Attempt {
            level: c,
            proved: ok,
            leaves: out.as_ref().map_or(0, |o| o.stats.leaves()),
            seconds: t.elapsed().as_secs_f64(),
        });
        if ok {
            out
        } else {
            None
        }
    };
    if hi > lo {
        if let Some(o) = try_level(hi, attempts, &mut cut) {
            return Some((hi, o));
        }
        let mut f = step;
        while f < 1.0 && !cut {
            let c = hi * (1.0 - f);
            if c <= lo {
                break;
            }
            if let Some(o) = try_level(c, attempts, &mut cut) {
                return Some((c, o));
            }
            f *= 2.0;
        }
    }
    try_level(lo, attempts, &mut cut).map(|o| (lo, o))
}

/// The result of one pass of a shrink search.
pub struct Pass<W> {
    pub out: Outcome<W>,
    /// The least bound of the failing leaves (the level must go strictly below it); `+∞` when
    /// the pass is clean.
    pub forced: f64,
}

/// The result of a shrink search.
pub struct Shrunk<W> {
    /// The level of the last pass.
    pub level: f64,
    /// The outcome of the last pass (clean iff `clean`).
    pub out: Outcome<W>,
    pub clean: bool,
    /// Leaves over all passes, and the number of passes run.
    pub leaves: u64,
    pub passes: usize,
    /// Levels refuted by a proved counterexample before a pass (`refute`).
    pub refuted: usize,
}

/// Where a shrink search stands between passes: the one bookkeeping of the loop, kept as data
/// so that a sharded certification (`certify/shard.rs`) can run one pass per round of shard
/// jobs and resume the search from its plan file.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShrinkState {
    /// The level of the next pass; once the search is over, its result.
    pub level: f64,
    /// Passes run so far (the next one is pass `k`, counted from 0).
    pub k: usize,
    /// Passes granted: `passes`, plus `passes` once more if `extend` granted them.
    pub limit: usize,
    pub passes: usize,
    pub extended: bool,
    /// Whether the last pass run was clean (no failing leaf).
    pub clean: bool,
    /// Leaves over all passes run.
    pub leaves: u64,
}

impl ShrinkState {
    pub fn new(target: f64, passes: usize) -> Self {
        ShrinkState {
            level: target,
            k: 0,
            limit: passes,
            passes,
            extended: false,
            clean: false,
            leaves: 0,
        }
    }

    /// Account for the pass just run at `self.level` (`forced`: its least failing bound, `+∞`
    /// when clean): a failing pass moves the level to `min(level, shrink(forced))`, and if
    /// passes are left `extend(new_level)` may grant `passes` more, once. Returns whether the
    /// search is over (the pass was clean, or no pass is left).
    pub fn record(
        &mut self,
        forced: f64,
        leaves: u64,
        shrink: impl Fn(f64) -> f64,
        mut extend: impl FnMut(f64) -> bool,
    ) -> bool {
        self.k += 1;
        self.leaves += leaves;
        self.clean = forced.is_infinite();
        if !self.clean {
            self.level = self.level.min(shrink(forced));
            if self.k < self.limit && !self.extended && extend(self.level) {
                self.extended = true;
                self.limit += self.passes;
            }
        }
        self.clean || self.k >= self.limit
    }
}

/// Shrink-and-search: pass `k` runs `run(k, level)`; a failing pass moves the level to
/// `min(level, shrink(forced))` and runs again, up to `passes` passes. After a failing pass that
/// is not the last, `extend(new_level)` may grant `passes` more, once (e.g. when a band collapses
/// and a fresh search begins). Before each pass `refute(k, level)` may return the bound `m` of a
/// proved counterexample at that level (C3's MILP points): the level moves to
/// `min(level, shrink(m))` without spending a pass. The loop over `ShrinkState`.
pub fn shrink_search<W>(
    target: f64,
    passes: usize,
    shrink: impl Fn(f64) -> f64,
    mut refute: impl FnMut(usize, f64) -> Option<f64>,
    mut run: impl FnMut(usize, f64) -> Pass<W>,
    mut extend: impl FnMut(f64) -> bool,
) -> Shrunk<W> {
    let mut s = ShrinkState::new(target, passes);
    let mut refuted = 0;
    loop {
        if let Some(m) = refute(s.k, s.level) {
            s.level = s.level.min(shrink(m));
            refuted += 1;
        }
        let p = run(s.k, s.level);
        if s.record(p.forced, p.out.stats.leaves(), &shrink, &mut extend) {
            return Shrunk {
                level: s.level,
                out: p.out,
                clean: s.clean,
                leaves: s.leaves,
                passes: s.k,
                refuted,
            };
        }
    }
}
