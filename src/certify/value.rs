//! Conditions C3 (`ω ≤ ω1 ⇒ ν ≤ c2`) and C4 (decrease of `ω` by `δω` with a witness — a constant
//! input, or the model's policy — on the band `ω1 ≤ ω ≤ ω2` outside `E_c2`) as branch-and-bound
//! `Condition`s, plus the proof of
//! counterexamples by interval branch-and-bound over `U`. Guarantee: a box is `Excluded` /
//! `Proved` only when the claim of `certs/SCHEMA.md` for that leaf kind holds with a safety
//! margin (so that an independent checker with slightly different rounding also accepts it);
//! `Refuted` only when no input in `U` works at the reported point, proved with intervals.

use super::net::{step_bound_policy, step_bound_slopes, step_bound_with, BoxSide, StateNet};
use super::slack::{self, above, below};
use crate::bnb::{widest_dim, Condition, Method, Verdict};
use crate::interval::Interval;
use crate::quadratic::Quadratic;
use crate::system::System;

/// C3: every box either has `ω > ω1` (excluded) or `ν ≤ c2` (proved).
pub struct C3<'a> {
    pub net: &'a StateNet,
    pub nu: &'a Quadratic,
    pub c2: f64,
    pub omega1: f64,
}

impl Condition for C3<'_> {
    type Witness = ();

    fn assess(&self, b: &[Interval], depth: usize) -> Verdict<()> {
        let nu = self.nu.bound(b);
        if slack::at_most(nu.hi, self.c2) {
            return Verdict::Proved {
                witness: None,
                method: Method::Ibp,
                slopes: None,
            };
        }
        let w = self.net.bounds(b);
        if above(w.lo, self.omega1) {
            return Verdict::Excluded;
        }
        if let Some(v) = escalated(self.net, b, w, Some(self.omega1), None, depth) {
            return v;
        }
        Verdict::Split(widest_dim(b))
    }

    fn witness_to_json(&self, _w: &()) -> Vec<f64> {
        Vec::new()
    }
}

/// How far the cheap enclosure of `ω` may miss a level, as a share of its width, for the box to
/// get the refined bounds: they narrow it to about 0.65× on large boxes, the optimized slopes to
/// about 0.5× (`examples/bench_bounds`), so boxes further off are split at once.
const ESCALATE_REACH: f64 = 0.5;
/// As `ESCALATE_REACH`, for the slope optimization after the refined bound missed (its share
/// of the cheap width): its twenty steps cost 10–16 cheap bounds on large boxes.
const SLOPES_REACH: f64 = 0.2;
/// Exclusions are escalated only on boxes of depth ≤ `ESCALATE_DEPTH_PER_DIM · n` (sides of at
/// least 1/8 of X's): deeper, splitting the box costs less than the refined bounds (measured on
/// the 3-D golden: depth 12 saves more leaves than 9 but costs more time than it saves).
const ESCALATE_DEPTH_PER_DIM: usize = 3;
/// The witness candidates retried on refined bounds when the cheap step bound missed the
/// decrease by less than its spread over the box.
const REFINED_TRIES: usize = 2;

/// An `Excluded` verdict from the bounds beyond the cheap enclosure `w` of `ω` on `b` (at
/// `depth`): the lower end above `above_level` or the upper end below `below_level`, tried only
/// on shallow boxes where `w` misses the level by less than `ESCALATE_REACH` of its width.
/// `None`: not shown.
fn escalated<W>(
    net: &StateNet,
    b: &[Interval],
    w: Interval,
    above_level: Option<f64>,
    below_level: Option<f64>,
    depth: usize,
) -> Option<Verdict<W>> {
    if depth > ESCALATE_DEPTH_PER_DIM * b.len() {
        return None;
    }
    let (reach, slopes) = (ESCALATE_REACH * w.width(), SLOPES_REACH * w.width());
    let verdict = |lower: bool, s: Option<super::net::Alphas>| match s {
        None => Verdict::Excluded,
        Some(a) => Verdict::ExcludedBySlopes {
            lower,
            hex: a.to_hex(),
        },
    };
    if let Some(l) = above_level.filter(|&l| l - w.lo < reach) {
        if let Some(s) = net.escalate(b, true, |lo| above(lo, l), |lo| l - lo < slopes) {
            return Some(verdict(true, s));
        }
    }
    if let Some(l) = below_level.filter(|&l| w.hi - l < reach) {
        if let Some(s) = net.escalate(b, false, |hi| below(hi, l), |hi| hi - l < slopes) {
            return Some(verdict(false, s));
        }
    }
    None
}

/// `sup_B ω ≤ level` (with the slack of `slack::at_most`) from the cheap enclosure `w` of `ω`
/// on `b`, else, when `w` misses by less than `ESCALATE_REACH` of its width, from the refined
/// bounds (which the checker recomputes for `d` leaves; no slopes are carried for this claim).
pub fn upper_at_most_escalated(net: &StateNet, b: &[Interval], w: Interval, level: f64) -> bool {
    if slack::at_most(w.hi, level) {
        return true;
    }
    w.hi - level < ESCALATE_REACH * w.width()
        && net
            .escalate(b, false, |hi| slack::at_most(hi, level), |_| false)
            .is_some()
}

/// C4: every box has `ω < ω1`, `ω > ω2` or `ν ≤ c2` (excluded), or a witness `u` with
/// `f(B,u) ⊆ X` and `sup (ω(f(x,u)) − ω(x)) ≤ −δω` (proved). Boxes inside `E_c2` are exempt:
/// there the switching controller uses C1/C2, so a state needs C4 only while `ν > c2` (and then
/// `ω > ω1` by C3), see SCHEMA.md "What the theorem then says".
pub struct C4<'a> {
    pub net: &'a StateNet,
    pub sys: &'a System,
    pub nu: &'a Quadratic,
    /// The proved level of C2 (`−∞`: no exemption).
    pub c2: f64,
    pub omega1: f64,
    pub omega2: f64,
    pub delta_omega: f64,
    /// Candidate witnesses (a grid of `U`), tried in the order of their sampled decrease.
    pub candidates: Vec<Vec<f64>>,
    /// How many candidates get a full bound per box.
    pub tries: usize,
    /// Depth from which a failing box centre is tested for a proved counterexample.
    pub refute_depth: usize,
    /// Depth from which an LP (HiGHS) proposes a witness when the sampled candidates fail.
    pub lp_depth: usize,
    /// Boxes straddling the level `ω2` are bisected down to this depth before they are proved:
    /// not needed for the proof, but the certified lower bound on `vol(D)` only counts boxes
    /// wholly below `ω2`, so the boundary layer it loses thins with the depth.
    pub volume_depth: usize,
    /// The witness searches by box, shared by the passes of a level search.
    pub memo: Option<&'a WitnessMemo>,
    /// The model's policy, tried after the constant candidates: a universal statement over the
    /// box, so it proves boxes on which the input must vary (`certification.policy`).
    pub policy: Option<&'a crate::policy::Policy>,
}

/// How a C4 witness names the policy: the empty input. No constant input of a system with
/// inputs is empty, and a system without inputs has no policy, so the two cannot be confused;
/// the certificate writes it as `"w": "policy"` (`is_policy_witness`).
pub fn policy_witness() -> Vec<f64> {
    Vec::new()
}

/// Whether a C4 witness of a system with `m` inputs is the policy (`policy_witness`).
pub fn is_policy_witness(w: &[f64], m: usize) -> bool {
    m > 0 && w.is_empty()
}

/// What the witness search (sampled candidates, then the LP) found for one box. It depends on
/// the box, its depth and the settings, never on the levels `ω1`, `ω2`: so a later pass at a
/// lower level reuses it and gets exactly the verdicts a fresh search would give (the
/// certificate is the same; only the time changes).
#[derive(Clone, Debug)]
enum WitnessSearch {
    /// The witness, the bound that proved it and, for the composed bound with optimized
    /// slopes, those slopes (hex: lower end over the box, upper end over the image).
    Proved(Vec<f64>, Method, Option<Box<(String, String)>>),
    /// No witness; whether the best sampled candidate already fails at the centre, and `ω` there.
    Failed {
        centre_fails: bool,
        omega_centre: f64,
    },
}

/// What is known of a box from an earlier pass: the bound of `ω` on it, and the witness search
/// if one ran.
#[derive(Clone, Debug)]
struct Known {
    omega: Interval,
    search: Option<WitnessSearch>,
}

/// The level-independent results of C4 by box (exact bounds and depth), up to a number of
/// entries.
pub struct WitnessMemo {
    map: std::sync::Mutex<std::collections::HashMap<Vec<u64>, Known>>,
    capacity: usize,
}

impl WitnessMemo {
    /// A memo of at most `capacity` entries (later results are computed, not stored).
    pub fn new(capacity: usize) -> WitnessMemo {
        WitnessMemo {
            map: Default::default(),
            capacity,
        }
    }

    fn key(b: &[Interval], depth: usize) -> Vec<u64> {
        let mut k: Vec<u64> = b
            .iter()
            .flat_map(|x| [x.lo.to_bits(), x.hi.to_bits()])
            .collect();
        k.push(depth as u64);
        k
    }

    fn get(&self, key: &[u64]) -> Option<Known> {
        self.map.lock().ok()?.get(key).cloned()
    }

    fn put(&self, key: Vec<u64>, v: Known) {
        if let Ok(mut m) = self.map.lock() {
            if m.len() < self.capacity || m.contains_key(&key) {
                m.insert(key, v);
            }
        }
    }
}

impl C4<'_> {
    fn image_in_domain(&self, img: &[Interval]) -> bool {
        img.iter()
            .zip(&self.sys.domain)
            .all(|(y, d)| y.subset_of(d))
    }

    /// Sampled one-step change at `x` for input `u` (`None` if `f(x,u)` leaves `X`).
    fn sampled_change(&self, x: &[f64], wx: f64, u: &[f64]) -> Option<f64> {
        let mut y = vec![0.0; self.sys.n];
        self.sys.step(x, u, &mut y);
        if !self.sys.in_domain(&y) {
            return None;
        }
        Some(self.net.eval(&y) - wx)
    }

    /// The level-independent part of `assess`: the sampled candidates in the order of their
    /// decrease at the centre, each bounded in full, then the LP's proposal on deep boxes.
    fn witness_search(&self, b: &[Interval], depth: usize, xs: &BoxSide) -> WitnessSearch {
        // Rank candidate inputs by the sampled change at the centre and the corners.
        let c: Vec<f64> = b.iter().map(|i| 0.5 * (i.lo + i.hi)).collect();
        let wc = self.net.eval(&c);
        let mut scored: Vec<(f64, usize)> = self
            .candidates
            .iter()
            .enumerate()
            .filter_map(|(k, u)| self.sampled_change(&c, wc, u).map(|h| (h, k)))
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let target = -self.delta_omega;
        // Deep boxes are the hard ones, and few: there every candidate that decreases ω at the
        // centre gets a full bound, not only the best `tries`.
        let tries = if depth >= self.lp_depth {
            scored.len()
        } else {
            self.tries
        };
        // Candidates whose bound missed by less than its spread over the box (what tighter
        // bounds can win back) are escalated. Escalating the others as well was measured: the
        // same leaves on both goldens, 7 % more time.
        let mut near: Vec<(f64, usize)> = Vec::new();
        for &(h, k) in scored.iter().take(tries) {
            if h > target {
                break;
            }
            let u = &self.candidates[k];
            let sb = step_bound_with(self.net, self.sys, b, xs, u);
            if !self.image_in_domain(&sb.image) {
                continue;
            }
            let margin = slack::LEVEL_REL * target.abs() + 0.02 * sb.spread;
            if sb.sup + margin <= target {
                return WitnessSearch::Proved(u.clone(), sb.method, None);
            }
            let gap = sb.sup + margin - target;
            if gap < (sb.sup - sb.centre.hi).max(0.0) {
                near.push((gap, k));
            }
        }
        // Escalation on refined bounds: the three bounds again, the difference bound (whose
        // error is of the size of the step, not of the box), and slopes optimized for the
        // composed bound (carried by the leaf, recomputed by the checker).
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut xr: Option<BoxSide> = None;
        if !near.is_empty() && self.net.depth() >= 2 {
            let xr = xr.get_or_insert_with(|| BoxSide::refined(self.net, b));
            for &(_, k) in near.iter().take(REFINED_TRIES) {
                let u = &self.candidates[k];
                let sb = step_bound_slopes(self.net, self.sys, b, xr, u, target);
                let margin = slack::LEVEL_REL * target.abs() + 0.02 * sb.spread;
                if self.image_in_domain(&sb.image) && sb.sup + margin <= target {
                    let slopes = sb
                        .slopes
                        .map(|(al, au)| Box::new((al.to_hex(), au.to_hex())));
                    return WitnessSearch::Proved(u.clone(), sb.method, slopes);
                }
            }
        }
        // The policy, where it decreases ω at the centre: after the constants, which are the
        // cheaper bound and on the cart-pole's band the better witness (211 against 74 of 300
        // boxes of side 1/64 proved), so it costs only on boxes they leave.
        if let Some(pol) = self.policy {
            let uc = pol.eval(&c);
            if self
                .sampled_change(&c, wc, &uc)
                .is_some_and(|h| h <= target)
            {
                let sb = step_bound_policy(self.net, self.sys, pol, b, xs, None);
                let margin = slack::LEVEL_REL * target.abs() + 0.02 * sb.spread;
                if self.image_in_domain(&sb.image) && sb.sup + margin <= target {
                    return WitnessSearch::Proved(policy_witness(), sb.method, None);
                }
                if self.image_in_domain(&sb.image) && self.net.depth() >= 2 {
                    let xr = xr.get_or_insert_with(|| BoxSide::refined(self.net, b));
                    let sb = step_bound_policy(self.net, self.sys, pol, b, xr, Some(target));
                    let margin = slack::LEVEL_REL * target.abs() + 0.02 * sb.spread;
                    if self.image_in_domain(&sb.image) && sb.sup + margin <= target {
                        let slopes = sb
                            .slopes
                            .map(|(al, au)| Box::new((al.to_hex(), au.to_hex())));
                        return WitnessSearch::Proved(policy_witness(), sb.method, slopes);
                    }
                }
            }
        }
        // Hard box: ask the LP for a candidate around the best sampled input (not without
        // inputs: the one trajectory has nothing to choose).
        if depth >= self.lp_depth && self.sys.m > 0 && !self.candidates.is_empty() {
            let u0 = scored
                .first()
                .map(|&(_, k)| self.candidates[k].clone())
                .unwrap_or_else(|| self.sys.u_eq.clone());
            if let Some(u) = super::lp::lp_witness(self.net, self.sys, &c, &u0, 0.25) {
                let sb = step_bound_with(self.net, self.sys, b, xs, &u);
                let margin = slack::LEVEL_REL * target.abs() + 0.02 * sb.spread;
                if self.image_in_domain(&sb.image) && sb.sup + margin <= target {
                    return WitnessSearch::Proved(u, sb.method, None);
                }
            }
        }
        WitnessSearch::Failed {
            centre_fails: scored.first().is_none_or(|&(h, _)| h > target),
            omega_centre: wc,
        }
    }

    /// Proved: at point `x`, no `u ∈ U` has `f(x,u) ∈ X` and `ω(f(x,u)) ≤ ω(x) − δω`
    /// (interval branch-and-bound over `U`, depth-limited; `false` means "not proved").
    pub fn no_input_works(&self, x: &[f64]) -> bool {
        let xi: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
        let wx = self.net.bounds(&xi);
        let mut stack = vec![(self.sys.input_box.clone(), 0usize)];
        let mut evals = 0;
        while let Some((v, depth)) = stack.pop() {
            evals += 1;
            if evals > 4096 {
                return false;
            }
            let mut y = vec![Interval::ZERO; self.sys.n];
            self.sys.step_interval(&xi, &v, &mut y);
            // Pieces whose image misses X entirely fail the "stays in X" requirement.
            let mut clipped = Vec::with_capacity(y.len());
            let mut misses = false;
            for (yi, d) in y.iter().zip(&self.sys.domain) {
                match yi.intersect(d) {
                    Some(c) => clipped.push(c),
                    None => {
                        misses = true;
                        break;
                    }
                }
            }
            if misses {
                continue;
            }
            let wy = self.net.bounds(&clipped);
            // Every u in this piece (with image in X) has ω(f) − ω(x) > −δω.
            if (wy - wx).lo > -self.delta_omega {
                continue;
            }
            if depth >= 40 {
                return false;
            }
            let Some(d) = widest_dim(&v) else {
                return false;
            };
            let m = 0.5 * (v[d].lo + v[d].hi);
            let mut a = v.clone();
            let mut b = v;
            a[d].hi = m;
            b[d].lo = m;
            stack.push((a, depth + 1));
            stack.push((b, depth + 1));
        }
        true
    }
}

impl Condition for C4<'_> {
    type Witness = Vec<f64>;

    fn assess(&self, b: &[Interval], depth: usize) -> Verdict<Vec<f64>> {
        // Inside E_c2 the ν-controller drives: no decrease of ω is needed (cheap, so first).
        if slack::at_most(self.nu.bound(b).hi, self.c2) {
            return Verdict::Excluded;
        }
        let key = self.memo.map(|_| WitnessMemo::key(b, depth));
        let known = match (self.memo, &key) {
            (Some(m), Some(k)) => m.get(k),
            _ => None,
        };
        // The bound of ω on the box, and its full side (gradient, centre) only when needed.
        let mut xs = None;
        let w = match &known {
            Some(e) => e.omega,
            None => xs.insert(BoxSide::new(self.net, b)).omega,
        };
        let remember = |search: Option<WitnessSearch>| {
            if let (Some(m), Some(k)) = (self.memo, &key) {
                m.put(k.clone(), Known { omega: w, search });
            }
        };
        if below(w.hi, self.omega1) || above(w.lo, self.omega2) {
            if known.is_none() {
                remember(None);
            }
            return Verdict::Excluded;
        }
        if let Some(v) = escalated(self.net, b, w, Some(self.omega2), Some(self.omega1), depth) {
            return v;
        }
        if depth < self.volume_depth
            && w.hi > self.omega2
            && !upper_at_most_escalated(self.net, b, w, self.omega2)
        {
            if known.is_none() {
                remember(None);
            }
            return Verdict::Split(widest_dim(b));
        }
        let search = match known.and_then(|e| e.search) {
            Some(s) => s,
            None => {
                let xs = xs.get_or_insert_with(|| BoxSide::new(self.net, b));
                let r = self.witness_search(b, depth, xs);
                remember(Some(r.clone()));
                r
            }
        };
        let (centre_fails, wc) = match search {
            WitnessSearch::Proved(u, method, slopes) => {
                return Verdict::Proved {
                    witness: Some(u),
                    method,
                    slopes,
                }
            }
            WitnessSearch::Failed {
                centre_fails,
                omega_centre,
            } => (centre_fails, omega_centre),
        };
        let c: Vec<f64> = b.iter().map(|i| 0.5 * (i.lo + i.hi)).collect();
        let centre_in_band = wc >= self.omega1 && wc <= self.omega2;
        if centre_fails && centre_in_band && depth >= self.refute_depth && self.no_input_works(&c) {
            return Verdict::Refuted {
                point: c,
                why: format!(
                    "no input in U decreases ω by δω = {:.1e} at this point (proved by interval branch-and-bound over U)",
                    self.delta_omega
                ),
            };
        }
        Verdict::Split(widest_dim(b))
    }

    fn witness_to_json(&self, w: &Vec<f64>) -> Vec<f64> {
        w.clone()
    }
}
