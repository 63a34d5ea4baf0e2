//! CROWN-style backward linear bounds on the scalar graph: an upper bound of `Σ λ_k·v_k` over an
//! input box, by substituting each node backwards through its relaxation (`super::relax`,
//! `super::mccormick`), and node enclosures refined by it (each operand of a relaxed primitive
//! gets its own backward pass, in topological order, intersected with IBP). Guarantees: every
//! returned bound holds for every input in the box in exact real arithmetic. Coefficients are
//! f64; each coefficient's distance to the exact one (from interval weights and f64 rounding) is
//! tracked as an error bound and charged to the constant with the node's enclosure.

use super::{mccormick, relax, Graph, Id, Prim};
use crate::interval::{round, Interval};

/// Reusable buffers of the backward pass.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    lam: Vec<f64>,
    err: Vec<f64>,
}

/// Which nodes get a CROWN refinement of their enclosure: operands of a smooth relaxed
/// primitive (`Mul`, `Sqr`, `Sin`, `Cos`) always, operands of a kinked one (`Relu`, `LeakyRelu`,
/// `MaxC`, `MinC`) when their IBP enclosure straddles the kink.
#[derive(Clone, Debug)]
pub struct Plan {
    smooth: Vec<bool>,
    kinks: Vec<Vec<f64>>,
}

impl Plan {
    pub fn new(g: &Graph) -> Plan {
        let n = g.nodes.len();
        let mut smooth = vec![false; n];
        let mut kinks = vec![Vec::new(); n];
        for p in &g.nodes {
            match p {
                Prim::Relu(a) | Prim::LeakyRelu(a, _) => kinks[*a as usize].push(0.0),
                Prim::MaxC(a, c) | Prim::MinC(a, c) => kinks[*a as usize].push(*c),
                Prim::Mul(a, b) => {
                    smooth[*a as usize] = true;
                    smooth[*b as usize] = true;
                }
                Prim::Sqr(a) | Prim::Sin(a) | Prim::Cos(a) => smooth[*a as usize] = true,
                _ => {}
            }
        }
        for (k, p) in g.nodes.iter().enumerate() {
            // Inputs and constants are exact; so is IBP of an affine map of the inputs alone
            // (each input occurs once), which CROWN cannot improve.
            let exact = match p {
                Prim::Input(_) | Prim::Const(_) => true,
                Prim::Linear { terms, .. } => {
                    let mut ids: Vec<Id> = terms.iter().map(|t| t.0).collect();
                    ids.sort_unstable();
                    ids.dedup();
                    ids.len() == terms.len()
                        && ids
                            .iter()
                            .all(|&j| matches!(g.nodes[j as usize], Prim::Input(_)))
                }
                _ => false,
            };
            if exact {
                smooth[k] = false;
                kinks[k].clear();
            }
        }
        Plan { smooth, kinks }
    }

    fn wants(&self, k: usize, v: Interval) -> bool {
        self.smooth[k] || self.kinks[k].iter().any(|&c| v.lo < c && c < v.hi)
    }
}

/// Upper bound of `c·mag(v)` (`c ≥ 0`).
#[inline]
fn charge(c: f64, v: Interval) -> f64 {
    if c == 0.0 {
        0.0
    } else {
        round::mul_up(c, v.mag())
    }
}

impl Scratch {
    fn reset(&mut self, n: usize) {
        self.lam.clear();
        self.lam.resize(n, 0.0);
        self.err.clear();
        self.err.resize(n, 0.0);
    }

    /// `λ_j += w` for an interval `w`: the midpoint goes into the coefficient, the radius and
    /// the rounding of the sum into the error bound.
    #[inline]
    fn add(&mut self, j: usize, w: Interval) {
        let m = w.mid();
        let old = self.lam[j];
        let new = old + m;
        // TwoSum: the exact rounding error of `old + m` (finite operands).
        let bb = new - old;
        let rounding = ((old - (new - bb)) + (m - bb)).abs();
        let rounding = if new.is_finite() {
            rounding
        } else {
            f64::INFINITY
        };
        let e = round::add_up(w.rad(), rounding);
        // `rad` of a point is 0; an infinite coefficient poisons the bound (sound).
        self.err[j] = round::add_up(self.err[j], e);
        self.lam[j] = new;
    }
}

/// Upper bound of `Σ seed λ·v` over the input box `x`, given enclosures `v` of every node
/// (from `refined_bounds` or IBP). Returns the bound and the f64 coefficients over the inputs
/// (a hint: the branching heuristic).
pub fn backward_sup(
    g: &Graph,
    v: &[Interval],
    x: &[Interval],
    seed: &[(Id, f64)],
    s: &mut Scratch,
) -> (f64, Vec<f64>) {
    let top = match seed.iter().map(|t| t.0 as usize).max() {
        Some(t) => t,
        None => return (0.0, vec![0.0; g.n_inputs]),
    };
    s.reset(top + 1);
    for &(k, l) in seed {
        s.add(k as usize, Interval::point(l));
    }
    let mut cst = Interval::ZERO;
    for k in (g.n_inputs..=top).rev() {
        let (l, e) = (s.lam[k], s.err[k]);
        if l == 0.0 && e == 0.0 {
            continue;
        }
        if e > 0.0 {
            cst = cst + Interval::point(charge(e, v[k]));
        }
        if l == 0.0 {
            continue;
        }
        let li = Interval::point(l);
        match &g.nodes[k] {
            Prim::Input(_) => unreachable!("inputs come first"),
            Prim::Const(c) => cst = cst + li * *c,
            Prim::Linear { terms, bias } => {
                cst = cst + li * *bias;
                for (j, w) in terms {
                    s.add(*j as usize, li * *w);
                }
            }
            Prim::Mul(a, b) => match mccormick(v[*a as usize], v[*b as usize]) {
                Some((lo, up)) => {
                    let pl = if l >= 0.0 { up } else { lo };
                    s.add(*a as usize, li * Interval::point(pl.p));
                    s.add(*b as usize, li * Interval::point(pl.q));
                    cst = cst + li * Interval::point(pl.t);
                }
                None => cst = cst + li * v[k],
            },
            p => {
                let a = p.unary_operand().expect("a unary primitive") as usize;
                let r = relax(p, v[a]);
                let ln = if l >= 0.0 { r.upper } else { r.lower };
                if ln.t.is_finite() {
                    s.add(a, li * Interval::point(ln.s));
                    cst = cst + li * Interval::point(ln.t);
                } else {
                    // No finite line: the node's own enclosure.
                    cst = cst + li * v[k];
                }
            }
        }
        if cst.hi == f64::INFINITY {
            return (f64::INFINITY, vec![0.0; g.n_inputs]);
        }
    }
    let mut sup = cst.hi;
    let mut coef = vec![0.0; g.n_inputs];
    for (i, c) in coef.iter_mut().enumerate().take(g.n_inputs.min(top + 1)) {
        let (l, e) = (s.lam[i], s.err[i]);
        sup = round::add_up(sup, (Interval::point(l) * x[i]).hi);
        sup = round::add_up(sup, charge(e, x[i]));
        *c = l;
    }
    if sup.is_nan() {
        sup = f64::INFINITY;
    }
    (sup, coef)
}

/// Enclosures of every node over `x`: IBP, with each node the `plan` wants refined
/// intersected with its CROWN bounds (computed from the enclosures of the nodes before it).
pub fn refined_bounds(g: &Graph, plan: &Plan, x: &[Interval], s: &mut Scratch) -> Vec<Interval> {
    let mut v: Vec<Interval> = Vec::with_capacity(g.nodes.len());
    for (k, p) in g.nodes.iter().enumerate() {
        let ibp = g.ibp_node(p, x, &v);
        v.push(ibp);
        if k < g.n_inputs || !plan.wants(k, ibp) {
            continue;
        }
        let (up, _) = backward_sup(g, &v, x, &[(k as Id, 1.0)], s);
        let (nlo, _) = backward_sup(g, &v, x, &[(k as Id, -1.0)], s);
        let lo = -nlo;
        let (a, b) = (ibp.lo.max(lo), ibp.hi.min(up));
        // Both enclose the same non-empty set; an empty intersection can only come from a
        // non-finite bound, where IBP is kept.
        if a <= b {
            v[k] = Interval::new(a, b);
        }
    }
    v
}

/// Upper bound of `Σ_j a_j·Y_j` (the outputs) over `x`: the smaller of IBP and CROWN, with the
/// CROWN coefficients over the inputs (a hint).
pub fn output_sup(
    g: &Graph,
    v: &[Interval],
    x: &[Interval],
    a: &[(usize, f64)],
    s: &mut Scratch,
) -> (f64, Vec<f64>) {
    let ibp = a.iter().fold(Interval::ZERO, |acc, &(j, c)| {
        acc + Interval::point(c) * v[g.outputs[j] as usize]
    });
    let seed: Vec<(Id, f64)> = a.iter().map(|&(j, c)| (g.outputs[j], c)).collect();
    let (up, coef) = backward_sup(g, v, x, &seed, s);
    (ibp.hi.min(up), coef)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A random graph mixing every primitive (inputs in `[-1, 1]²`-ish boxes).
    fn random_graph(rng: &mut impl Rng) -> Graph {
        let mut g = Graph::with_inputs(3);
        for _ in 0..14 {
            let n = g.nodes.len() as Id;
            let pick = |rng: &mut dyn rand::RngCore| rng.gen_range(0..n);
            let a = pick(rng);
            let p = match rng.gen_range(0..10) {
                0 | 1 => {
                    let k = rng.gen_range(1..4);
                    Prim::Linear {
                        terms: (0..k)
                            .map(|_| (pick(rng), Interval::point(rng.gen_range(-1.5..1.5))))
                            .collect(),
                        bias: Interval::point(rng.gen_range(-0.5..0.5)),
                    }
                }
                2 => Prim::Relu(a),
                3 => Prim::LeakyRelu(a, 0.1),
                4 => Prim::MaxC(a, rng.gen_range(-0.5..0.5)),
                5 => Prim::MinC(a, rng.gen_range(-0.5..0.5)),
                6 => Prim::Mul(a, pick(rng)),
                7 => Prim::Sqr(a),
                8 => Prim::Sin(a),
                _ => Prim::Cos(a),
            };
            g.push(p);
        }
        let n = g.nodes.len() as Id;
        g.outputs = vec![n - 1, n - 2, n - 3];
        g
    }

    /// CROWN bounds (output and refined intermediate) contain sampled values, and are at least
    /// sometimes tighter than IBP. Counts what it checked.
    #[test]
    fn crown_bounds_contain_samples() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let (mut checked, mut tighter) = (0usize, 0usize);
        let mut s = Scratch::default();
        for _ in 0..400 {
            let g = random_graph(&mut rng);
            let plan = Plan::new(&g);
            let w = 10f64.powf(rng.gen_range(-3.0..0.0));
            let x: Vec<Interval> = (0..3)
                .map(|_| {
                    let c = rng.gen_range(-1.0..1.0);
                    Interval::new(c - w, c + w)
                })
                .collect();
            let ibp = g.eval_interval(&x);
            let v = refined_bounds(&g, &plan, &x, &mut s);
            let a: Vec<(usize, f64)> = (0..3).map(|j| (j, rng.gen_range(-1.0..1.0))).collect();
            let (up, _) = output_sup(&g, &v, &x, &a, &mut s);
            let ibp_up = a.iter().fold(Interval::ZERO, |acc, &(j, c)| {
                acc + Interval::point(c) * ibp[g.outputs[j] as usize]
            });
            tighter += usize::from(up < ibp_up.hi - 1e-9);
            for _ in 0..30 {
                let p: Vec<f64> = x.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
                let vals = g.eval_f64(&p);
                for (k, &val) in vals.iter().enumerate() {
                    assert!(
                        v[k].lo - 1e-9 * (1.0 + val.abs()) <= val
                            && val <= v[k].hi + 1e-9 * (1.0 + val.abs()),
                        "node {k} = {val} outside {:?} ({:?})",
                        v[k],
                        g.nodes[k]
                    );
                }
                let y: f64 = a
                    .iter()
                    .map(|&(j, c)| c * vals[g.outputs[j] as usize])
                    .sum();
                assert!(y <= up + 1e-9 * (1.0 + y.abs()), "{y} above {up}");
                checked += 1;
            }
        }
        assert_eq!(checked, 400 * 30);
        assert!(tighter >= 40, "CROWN tighter than IBP only {tighter} times");
    }
}
