//! MILP counterexamples for C3 (`ω ≤ ω1 ⇒ ν ≤ c2`) by good_lp with HiGHS: minimize `ω` over a
//! box intersected with a tangent halfspace of the ellipsoid (inside `{ν ≥ c2}`), the ReLU
//! network exact with one binary per unstable neuron (big-M from IBP bounds). Guarantee: the
//! solver's answer is only a hint; `verify` re-evaluates the point in outward-rounded interval
//! arithmetic, and only a point with `ν(x) > c2` proved there is ever returned as a
//! counterexample (it refutes every level `ω1 ≥ ω(x).hi`). The searches are deterministic: one
//! HiGHS thread, a node limit, and a time limit that only a far slower machine would hit.

use super::net::StateNet;
use crate::interval::Interval;
use crate::quadratic::Quadratic;
use crate::schema::MlpSpec;
use good_lp::{
    constraint, variable, variables, Expression, ProblemVariables, Solution, SolverModel, Variable,
    WithInitialSolution,
};
use std::time::Instant;

/// The f64 network the MILP encodes: `ω` with the first layer folded (`W[:, :n] + W[:, n:]`).
/// Its rounding differs from `StateNet`'s enclosures by ulps; that is harmless, the point is
/// re-verified.
pub struct MilpNet {
    /// Per layer: weights (`nout` rows of `nin`) and biases; ReLU after all but the last.
    layers: Vec<(Vec<Vec<f64>>, Vec<f64>)>,
}

impl MilpNet {
    /// The folded network of `spec` over `n` states (the spec is validated by `StateNet::new`).
    pub fn new(spec: &MlpSpec, n: usize) -> MilpNet {
        let layers = spec
            .layers
            .iter()
            .enumerate()
            .map(|(l, layer)| {
                let w = if l == 0 {
                    layer
                        .weights
                        .iter()
                        .map(|row| (0..n).map(|j| row[j] + row[n + j]).collect())
                        .collect()
                } else {
                    layer.weights.clone()
                };
                (w, layer.biases.clone())
            })
            .collect();
        MilpNet { layers }
    }

    /// The values the MILP's activation variables take at `x` (a warm start's hidden part; the
    /// value `ω(x)` itself always comes from `StateNet`).
    fn activations(&self, x: &[f64]) -> Vec<Vec<f64>> {
        let mut a = x.to_vec();
        let mut out = Vec::new();
        for (w, b) in &self.layers[..self.layers.len() - 1] {
            a = w
                .iter()
                .zip(b)
                .map(|(row, bi)| {
                    (bi + row.iter().zip(&a).map(|(p, q)| p * q).sum::<f64>()).max(0.0)
                })
                .collect();
            out.push(a.clone());
        }
        out
    }
}

/// Limits of one MILP.
#[derive(Clone, Copy, Debug)]
pub struct MilpLimits {
    /// Branch-and-bound nodes of HiGHS (the deterministic limit).
    pub max_nodes: i32,
    /// Seconds (a safety net: hit only on a slow machine, where the result may then differ).
    pub time_limit_s: f64,
    /// Tangent points tried per start (each the projection of the previous solution).
    pub rounds: usize,
    /// Half-width of the trust box around each tangent point, as a fraction of the region's
    /// width per coordinate: on all of `X` IBP's big-M bounds are loose and nearly every ReLU
    /// is unstable (91 binaries on the 3-D golden, 5 s without reaching optimality); a box
    /// around the tangent point keeps the MILP exact there and small. The rounds move the box
    /// along (a local search; any point found is still a proved counterexample).
    pub trust: f64,
}

impl Default for MilpLimits {
    fn default() -> Self {
        MilpLimits {
            max_nodes: 1000,
            time_limit_s: 5.0,
            rounds: 4,
            trust: 0.03,
        }
    }
}

/// The halfspace `g·x ≥ rhs` tangent to `{ν = t}` at the radial projection `x0` of `p` (from
/// the f64 centre): `ν` is convex, so `ν(x) ≥ ν(x0) + g·(x − x0) ≥ t` on it. `p` itself lies
/// in it when `ν(p) ≥ t`. Returns `(g, rhs, x0)`; `None` when `p` is the centre.
pub fn tangent(nu: &Quadratic, p: &[f64], t: f64) -> Option<(Vec<f64>, f64, Vec<f64>)> {
    let c = nu.centre_point();
    let v = nu.eval(p);
    if !(v > 0.0 && v.is_finite()) {
        return None;
    }
    let s = (t / v).sqrt();
    let x0: Vec<f64> = p.iter().zip(c).map(|(pi, ci)| ci + s * (pi - ci)).collect();
    let g: Vec<f64> =
        nu.p.iter()
            .map(|row| {
                2.0 * row
                    .iter()
                    .zip(&x0)
                    .zip(c)
                    .map(|((a, x), ci)| a * (x - ci))
                    .sum::<f64>()
            })
            .collect();
    let rhs = g.iter().zip(&x0).map(|(a, b)| a * b).sum();
    Some((g, rhs, x0))
}

/// What one MILP returned (a hint).
#[derive(Clone, Debug)]
pub struct MilpPoint {
    pub x: Vec<f64>,
    /// `ω(x)` in f64 (a hint).
    pub omega: f64,
    /// Binaries in the model (unstable ReLUs over the box).
    pub binaries: usize,
    /// Whether HiGHS proved optimality within its gap (else a node or time limit cut it).
    pub optimal: bool,
}

/// Minimize `ω` over `region ∩ {g·x ≥ rhs}`; `warm` (a feasible point, e.g. the start) seeds
/// the incumbent. `None` when infeasible or the solver fails.
pub fn minimize(
    milp: &MilpNet,
    net: &StateNet,
    region: &[Interval],
    (g, rhs): (&[f64], f64),
    warm: Option<&[f64]>,
    limits: &MilpLimits,
) -> Option<MilpPoint> {
    // The halfspace's box hull inside `region`: tighter IBP bounds there mean fewer unstable
    // ReLUs (binaries) and smaller big-M constants.
    let region = &clip_to_halfspace(region, g, rhs)?;
    let ibp = net.ibp(region);
    let mut vars: ProblemVariables = variables!();
    let xs: Vec<Variable> = region
        .iter()
        .map(|d| vars.add(variable().min(d.lo).max(d.hi)))
        .collect();
    let mut cons = Vec::new();
    let mut init: Vec<(Variable, f64)> = Vec::new();
    let warm_acts = warm.map(|x| milp.activations(x));
    if let Some(x) = warm {
        init.extend(xs.iter().zip(x).map(|(v, &xi)| (*v, xi)));
    }
    let mut prev: Vec<Expression> = xs.iter().map(|&v| v.into()).collect();
    let mut binaries = 0;
    let last = milp.layers.len() - 1;
    let mut objective = Expression::from(0.0);
    for (l, (w, b)) in milp.layers.iter().enumerate() {
        let pre: Vec<Expression> = w
            .iter()
            .zip(b)
            .map(|(row, &bi)| {
                let mut e = Expression::from(bi);
                for (&wij, a) in row.iter().zip(&prev) {
                    if wij != 0.0 {
                        e += wij * a.clone();
                    }
                }
                e
            })
            .collect();
        if l == last {
            objective = pre.into_iter().next().expect("scalar output");
            break;
        }
        let mut next = Vec::with_capacity(pre.len());
        for (i, z) in pre.into_iter().enumerate() {
            let bound = ibp.pre[l][i];
            // Pad the big-M bounds: they enclose the exact network, the MILP's f64 one differs
            // by rounding.
            let pad = |v: f64| 1e-9 * (1.0 + v.abs());
            let (lo, hi) = (bound.lo - pad(bound.lo), bound.hi + pad(bound.hi));
            let wa = warm_acts.as_ref().map(|a| a[l][i]);
            if hi <= 0.0 {
                next.push(Expression::from(0.0));
                continue;
            }
            let a = vars.add(variable().min(0.0).max(hi));
            if let Some(v) = wa {
                init.push((a, v.clamp(0.0, hi)));
            }
            if lo >= 0.0 {
                cons.push(constraint!(a == z));
            } else {
                let d = vars.add(variable().binary());
                binaries += 1;
                if let Some(v) = wa {
                    init.push((d, if v > 0.0 { 1.0 } else { 0.0 }));
                }
                cons.push(constraint!(a >= z.clone()));
                cons.push(constraint!(a <= z - lo + lo * d));
                cons.push(constraint!(a <= hi * d));
            }
            next.push(a.into());
        }
        prev = next;
    }
    let mut halfspace = Expression::from(0.0);
    for (&gi, &x) in g.iter().zip(&xs) {
        halfspace += gi * x;
    }
    cons.push(constraint!(halfspace >= rhs));
    let mut model = vars
        .minimise(objective)
        .using(good_lp::highs)
        .set_threads(1)
        .set_option("mip_max_nodes", limits.max_nodes)
        .set_time_limit(limits.time_limit_s);
    if warm.is_some() {
        model = model.with_initial_solution(init);
    }
    for c in cons {
        model = model.with(c);
    }
    let sol = model.solve().ok()?;
    // Optimal up to HiGHS's default relative gap (1e-4), or cut by the node or time limit.
    let optimal = !matches!(sol.status(), good_lp::solvers::SolutionStatus::TimeLimit);
    let x: Vec<f64> = xs
        .iter()
        .zip(region)
        .map(|(v, d)| sol.value(*v).clamp(d.lo, d.hi))
        .collect();
    if x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(MilpPoint {
        omega: net.eval(&x),
        x,
        binaries,
        optimal,
    })
}

/// The box hull of `region ∩ {g·x ≥ rhs}` (one sweep of interval propagation, padded so that
/// the halfspace's own points stay inside); `None` when the halfspace misses the box.
fn clip_to_halfspace(region: &[Interval], g: &[f64], rhs: f64) -> Option<Vec<Interval>> {
    let sup = |j: usize| {
        if g[j] >= 0.0 {
            g[j] * region[j].hi
        } else {
            g[j] * region[j].lo
        }
    };
    let total: f64 = (0..g.len()).map(sup).sum();
    if total < rhs {
        return None;
    }
    let mut out = region.to_vec();
    for j in 0..g.len() {
        if g[j] == 0.0 {
            continue;
        }
        // g_j x_j ≥ rhs − Σ_{k≠j} sup g_k x_k.
        let rest = rhs - (total - sup(j));
        let v = rest / g[j];
        let pad = 1e-9 * (1.0 + v.abs());
        let d = &mut out[j];
        if g[j] > 0.0 {
            d.lo = d.lo.max(v - pad).min(d.hi);
        } else {
            d.hi = d.hi.min(v + pad).max(d.lo);
        }
    }
    Some(out)
}

/// A proved counterexample to C3: `ν(x) > c2` and `ω(x) ∈ omega`, both in outward-rounded
/// interval arithmetic at the point. It refutes every level `ω1 ≥ omega.hi`, and a level that
/// survives it lies strictly below `omega.lo`.
#[derive(Clone, Debug, PartialEq)]
pub struct Counterexample {
    pub x: Vec<f64>,
    pub omega: Interval,
    pub nu: Interval,
}

/// Re-verify a hinted point: `Some` only when `ν(x).lo > c2` in interval arithmetic.
pub fn verify(net: &StateNet, nu: &Quadratic, c2: f64, x: &[f64]) -> Option<Counterexample> {
    let b: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
    let nub = nu.bound(&b);
    if !(nub.lo > c2) {
        return None;
    }
    let omega = net.bounds(&b);
    omega.is_finite().then(|| Counterexample {
        x: x.to_vec(),
        omega,
        nu: nub,
    })
}

/// One MILP of a search, for the progress lines.
#[derive(Clone, Debug)]
pub struct MilpRun {
    pub start: usize,
    pub round: usize,
    pub point: Option<MilpPoint>,
    /// The point re-verified (`None`: no MILP point, or `ν(x) > c2` not proved there).
    pub proved: Option<Counterexample>,
    pub seconds: f64,
}

/// Cosine above which two starts count as one direction (their tangents nearly coincide).
pub const SAME_DIRECTION: f64 = 0.999;

/// What C3's searches need: the networks, `ν`, `c2`, the box, the limits.
pub struct C3Milp<'a> {
    pub milp: &'a MilpNet,
    pub net: &'a StateNet,
    pub nu: &'a Quadratic,
    pub c2: f64,
    pub region: &'a [Interval],
    pub limits: MilpLimits,
    /// No MILP starts after this instant, and none runs past it (the certification's clock).
    pub deadline: Option<Instant>,
}

impl C3Milp<'_> {
    /// The level `t` the tangents touch: a little above `c2`, so that the MILP's points (feasible
    /// to HiGHS's tolerance) still have `ν > c2` proved.
    fn touch(&self) -> f64 {
        self.c2 * (1.0 + 1e-6) + 1e-9
    }

    /// The trust box around `x0`: `x0 ± trust·width` inside the region (`None` if `x0` lies
    /// outside it).
    fn trust_box(&self, x0: &[f64]) -> Option<Vec<Interval>> {
        self.region
            .iter()
            .zip(x0)
            .map(|(d, &c)| {
                let r = self.limits.trust * (d.hi - d.lo);
                let b = Interval::new((c - r).max(d.lo), (c + r).min(d.hi));
                (b.lo <= b.hi && b.is_finite()).then_some(b)
            })
            .collect()
    }

    /// Whether `a` and `b` point the same way from the centre (cosine in the `P` metric).
    fn same_direction(&self, a: &[f64], b: &[f64]) -> bool {
        let c = self.nu.centre_point();
        let da: Vec<f64> = a.iter().zip(c).map(|(x, y)| x - y).collect();
        let db: Vec<f64> = b.iter().zip(c).map(|(x, y)| x - y).collect();
        let ip = |u: &[f64], v: &[f64]| -> f64 {
            self.nu
                .p
                .iter()
                .zip(u)
                .map(|(row, ui)| ui * row.iter().zip(v).map(|(p, vj)| p * vj).sum::<f64>())
                .sum()
        };
        let (aa, bb, ab) = (ip(&da, &da), ip(&db, &db), ip(&da, &db));
        aa > 0.0 && bb > 0.0 && ab / (aa * bb).sqrt() > SAME_DIRECTION
    }

    /// From each start (points with `ν > c2`, best first), a few MILPs, each at the tangent at
    /// the projection of the previous point; every MILP is reported to `report`. Returns the
    /// proved counterexample of least `ω` (ties: the first found), if any.
    ///
    /// `visited` holds the points searched before (by earlier searches too): a start whose
    /// direction from the centre is within `SAME_DIRECTION` of one of them is skipped (its
    /// tangent, hence its MILP, would be about the same), and every MILP point joins it.
    pub fn search(
        &self,
        starts: &[Vec<f64>],
        visited: &mut Vec<Vec<f64>>,
        mut report: impl FnMut(&MilpRun),
    ) -> Option<Counterexample> {
        let t = self.touch();
        let mut best: Option<Counterexample> = None;
        for (s, start) in starts.iter().enumerate() {
            if visited.iter().any(|v| self.same_direction(v, start)) {
                continue;
            }
            visited.push(start.clone());
            let mut p = start.clone();
            let mut last = f64::INFINITY;
            for round in 0..self.limits.rounds {
                let Some((g, rhs, _)) = tangent(self.nu, &p, t) else {
                    break;
                };
                let t0 = Instant::now();
                let left = self.deadline.map_or(f64::INFINITY, |d| {
                    d.saturating_duration_since(t0).as_secs_f64()
                });
                if left <= 0.0 {
                    return best;
                }
                let limits = MilpLimits {
                    time_limit_s: self.limits.time_limit_s.min(left),
                    ..self.limits
                };
                // Around the current point (in the halfspace), not its projection: a minimum of
                // ω inside {ν > c2} (away from the ellipsoid) stays within reach.
                let Some(trust) = self.trust_box(&p) else {
                    break;
                };
                let inside = p.iter().zip(&trust).all(|(v, d)| d.contains(*v));
                let warm = (inside && self.nu.eval(&p) >= t).then_some(p.as_slice());
                let point = minimize(self.milp, self.net, &trust, (&g, rhs), warm, &limits);
                let proved = point
                    .as_ref()
                    .and_then(|q| verify(self.net, self.nu, self.c2, &q.x));
                report(&MilpRun {
                    start: s,
                    round,
                    point: point.clone(),
                    proved: proved.clone(),
                    seconds: t0.elapsed().as_secs_f64(),
                });
                if let Some(cx) = proved {
                    if best.as_ref().is_none_or(|b| cx.omega.lo < b.omega.lo) {
                        best = Some(cx);
                    }
                }
                let Some(q) = point else { break };
                visited.push(q.x.clone());
                // A round that no longer lowers ω ends this start.
                if last.is_finite() && !(q.omega < last - 1e-6 * (1.0 + last.abs())) {
                    break;
                }
                last = q.omega;
                p = q.x;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Sampled: every point of the tangent halfspace has `ν ≥ t` (up to f64 rounding), and the
    /// clipped box keeps every point of `region ∩ halfspace`.
    #[test]
    fn tangent_halfspace_lies_outside_the_ellipsoid_and_clipping_keeps_it() {
        let nu = Quadratic::at_point(&[vec![2.0, 0.5], vec![0.5, 1.0]], &[0.1, -0.2]);
        let region = vec![Interval::new(-1.0, 1.0), Interval::new(-1.5, 0.5)];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut checked = 0;
        for _ in 0..200 {
            let p = [rng.gen_range(-1.0..=1.0), rng.gen_range(-1.5..=0.5)];
            let t = 0.3;
            let Some((g, rhs, x0)) = tangent(&nu, &p, t) else {
                continue;
            };
            assert!((nu.eval(&x0) - t).abs() <= 1e-12, "x0 on the level set");
            let Some(clipped) = clip_to_halfspace(&region, &g, rhs) else {
                continue;
            };
            for _ in 0..50 {
                let x = [rng.gen_range(-1.0..=1.0), rng.gen_range(-1.5..=0.5)];
                if g[0] * x[0] + g[1] * x[1] >= rhs {
                    assert!(
                        nu.eval(&x) >= t * (1.0 - 1e-12),
                        "{x:?}: ν = {}",
                        nu.eval(&x)
                    );
                    assert!(clipped.iter().zip(&x).all(|(d, v)| d.contains(*v)), "{x:?}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000, "only {checked} points checked");
    }
}
