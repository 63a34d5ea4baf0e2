//! The scalar computation graph that imported ONNX networks are lowered to (`crate::onnx`
//! resolves every shape at import, so each tensor element is one node here), with one bound rule
//! per primitive: evaluation in f64 (hints), interval evaluation (IBP) and sound linear
//! relaxations; `crown` composes them into backward linear bounds. Guarantees: `eval_interval`
//! encloses the exact real value of every node for every input in the box; every relaxation line
//! `s·z + t` returned by `relax` bounds its primitive on the given operand interval in exact
//! real arithmetic (the slopes and intercepts are f64 numbers, taken exactly).

pub mod crown;

use crate::interval::{round, Interval};

/// A node index; operands always have smaller indices than the node using them.
pub type Id = u32;

/// One scalar primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum Prim {
    /// Element `i` of the (flattened, concatenated) graph inputs.
    Input(u32),
    /// A constant (an interval when it came from an inexact constant computation).
    Const(Interval),
    /// `Σ w·z + bias` (coefficients are intervals: e.g. `1/c` of a division by a constant).
    Linear {
        terms: Vec<(Id, Interval)>,
        bias: Interval,
    },
    Relu(Id),
    /// `max(z, α·z)` for `0 ≤ α ≤ 1`.
    LeakyRelu(Id, f64),
    /// `max(z, c)`.
    MaxC(Id, f64),
    /// `min(z, c)`.
    MinC(Id, f64),
    Mul(Id, Id),
    /// `z²` (a product of a value with itself).
    Sqr(Id),
    Sin(Id),
    Cos(Id),
}

impl Prim {
    /// The operands (in order).
    pub fn operands(&self) -> Vec<Id> {
        match self {
            Prim::Input(_) | Prim::Const(_) => vec![],
            Prim::Linear { terms, .. } => terms.iter().map(|t| t.0).collect(),
            Prim::Relu(a)
            | Prim::LeakyRelu(a, _)
            | Prim::MaxC(a, _)
            | Prim::MinC(a, _)
            | Prim::Sqr(a)
            | Prim::Sin(a)
            | Prim::Cos(a) => vec![*a],
            Prim::Mul(a, b) => vec![*a, *b],
        }
    }
    /// The operand of a unary primitive (`None` for the others).
    #[inline]
    pub fn unary_operand(&self) -> Option<Id> {
        match self {
            Prim::Relu(a)
            | Prim::LeakyRelu(a, _)
            | Prim::MaxC(a, _)
            | Prim::MinC(a, _)
            | Prim::Sqr(a)
            | Prim::Sin(a)
            | Prim::Cos(a) => Some(*a),
            _ => None,
        }
    }
    /// Whether the primitive is relaxed (its operands' bounds matter for the linear bounds).
    pub fn is_nonlinear(&self) -> bool {
        !matches!(self, Prim::Input(_) | Prim::Const(_) | Prim::Linear { .. })
    }
}

/// A scalar graph: the first `n_inputs` nodes are `Input(0..n_inputs)`, nodes are in
/// topological order, `outputs` lists the output nodes (flattened, concatenated).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Graph {
    pub n_inputs: usize,
    pub nodes: Vec<Prim>,
    pub outputs: Vec<Id>,
}

impl Graph {
    /// A graph with `n` input nodes and nothing else.
    pub fn with_inputs(n: usize) -> Graph {
        Graph {
            n_inputs: n,
            nodes: (0..n as u32).map(Prim::Input).collect(),
            outputs: Vec::new(),
        }
    }

    /// Append a node; its operands must exist (a programming error otherwise).
    pub fn push(&mut self, p: Prim) -> Id {
        let id = self.nodes.len() as Id;
        debug_assert!(p.operands().iter().all(|&o| o < id));
        self.nodes.push(p);
        id
    }

    /// The graph is well formed: inputs first, operands before use, outputs exist, and every
    /// `LeakyRelu` slope in `[0, 1]` (an error message otherwise).
    pub fn validate(&self) -> Result<(), String> {
        for (i, p) in self.nodes.iter().enumerate() {
            let is_input = matches!(p, Prim::Input(k) if *k as usize == i);
            if (i < self.n_inputs) != is_input {
                return Err(format!("node {i}: inputs must come first, in order"));
            }
            if p.operands().iter().any(|&o| o as usize >= i) {
                return Err(format!("node {i}: an operand is not defined before it"));
            }
            if let Prim::LeakyRelu(_, a) = p {
                if !(0.0..=1.0).contains(a) {
                    return Err(format!("node {i}: LeakyRelu slope {a} outside [0, 1]"));
                }
            }
        }
        if let Some(o) = self
            .outputs
            .iter()
            .find(|&&o| o as usize >= self.nodes.len())
        {
            return Err(format!("output {o} is not a node"));
        }
        Ok(())
    }

    /// Every node's value in f64 at the input `x` (a hint: sampling, falsification).
    pub fn eval_f64(&self, x: &[f64]) -> Vec<f64> {
        let mut v: Vec<f64> = Vec::with_capacity(self.nodes.len());
        for p in &self.nodes {
            let y = match p {
                Prim::Input(i) => x[*i as usize],
                Prim::Const(c) => c.mid(),
                Prim::Linear { terms, bias } => terms
                    .iter()
                    .fold(bias.mid(), |s, (j, w)| s + w.mid() * v[*j as usize]),
                Prim::Relu(a) => v[*a as usize].max(0.0),
                Prim::LeakyRelu(a, al) => {
                    let z: f64 = v[*a as usize];
                    z.max(al * z)
                }
                Prim::MaxC(a, c) => v[*a as usize].max(*c),
                Prim::MinC(a, c) => v[*a as usize].min(*c),
                Prim::Mul(a, b) => v[*a as usize] * v[*b as usize],
                Prim::Sqr(a) => v[*a as usize] * v[*a as usize],
                Prim::Sin(a) => v[*a as usize].sin(),
                Prim::Cos(a) => v[*a as usize].cos(),
            };
            v.push(y);
        }
        v
    }

    /// The outputs in f64 at `x`.
    pub fn outputs_f64(&self, x: &[f64]) -> Vec<f64> {
        let v = self.eval_f64(x);
        self.outputs.iter().map(|&o| v[o as usize]).collect()
    }

    /// Interval bound propagation: an enclosure of every node over the box `x`.
    pub fn eval_interval(&self, x: &[Interval]) -> Vec<Interval> {
        let mut v: Vec<Interval> = Vec::with_capacity(self.nodes.len());
        for p in &self.nodes {
            let y = self.ibp_node(p, x, &v);
            v.push(y);
        }
        v
    }

    /// The interval rule of one primitive, from the enclosures `v` of the earlier nodes.
    pub fn ibp_node(&self, p: &Prim, x: &[Interval], v: &[Interval]) -> Interval {
        match p {
            Prim::Input(i) => x[*i as usize],
            Prim::Const(c) => *c,
            Prim::Linear { terms, bias } => terms
                .iter()
                .fold(*bias, |s, (j, w)| s + *w * v[*j as usize]),
            Prim::Relu(a) => v[*a as usize].relu(),
            Prim::LeakyRelu(a, al) => {
                let z = v[*a as usize];
                // Monotone: the ends map to the ends.
                let f = |t: f64, up: bool| {
                    if t >= 0.0 {
                        t
                    } else if up {
                        round::mul_up(*al, t)
                    } else {
                        round::mul_down(*al, t)
                    }
                };
                Interval::new(f(z.lo, false), f(z.hi, true))
            }
            Prim::MaxC(a, c) => v[*a as usize].max(Interval::point(*c)),
            Prim::MinC(a, c) => v[*a as usize].min(Interval::point(*c)),
            Prim::Mul(a, b) => v[*a as usize] * v[*b as usize],
            Prim::Sqr(a) => v[*a as usize].sqr(),
            Prim::Sin(a) => v[*a as usize].sin(),
            Prim::Cos(a) => v[*a as usize].cos(),
        }
    }

    /// The outputs' enclosures over the box `x` (IBP).
    pub fn outputs_interval(&self, x: &[Interval]) -> Vec<Interval> {
        let v = self.eval_interval(x);
        self.outputs.iter().map(|&o| v[o as usize]).collect()
    }
}

/// A line `s·z + t` (exact reals from the f64 numbers).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    pub s: f64,
    pub t: f64,
}

impl Line {
    pub const ZERO: Line = Line { s: 0.0, t: 0.0 };
    fn constant(t: f64) -> Line {
        Line { s: 0.0, t }
    }
}

/// Lower and upper relaxation of a unary primitive over its operand interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relax {
    pub lower: Line,
    pub upper: Line,
}

/// A plane `p·a + q·b + t` bounding a product `a·b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub p: f64,
    pub q: f64,
    pub t: f64,
}

/// The exact upper intercept making `s·z + t ≥ g(z)` at both ends of `[l, u]` given `g`'s
/// enclosures there: `t = max(g(l) − s·l, g(u) − s·u)`, rounded up. With `g` convex on
/// `[l, u]` this line lies above `g` on the whole interval.
fn chord_t(s: f64, l: f64, gl: Interval, u: f64, gu: Interval) -> f64 {
    let a = (gl - Interval::point(s) * Interval::point(l)).hi;
    let b = (gu - Interval::point(s) * Interval::point(u)).hi;
    a.max(b)
}

/// The ReLU-type relaxation of `max(z, α·z)` (`α = 0`: ReLU) on `[l, u]`: exact when the sign
/// is fixed; otherwise the chord above and, below, the line of slope 1 or `α` whichever is
/// closer (any slope in `[α, 1]` is valid).
fn relax_leaky(l: f64, u: f64, al: f64) -> Relax {
    if l >= 0.0 {
        return Relax {
            lower: Line { s: 1.0, t: 0.0 },
            upper: Line { s: 1.0, t: 0.0 },
        };
    }
    if u <= 0.0 {
        return Relax {
            lower: Line { s: al, t: 0.0 },
            upper: Line { s: al, t: 0.0 },
        };
    }
    if !l.is_finite() || !u.is_finite() {
        return Relax {
            lower: Line { s: al, t: 0.0 },
            upper: Line::constant(f64::INFINITY),
        };
    }
    // The function is convex: any slope s with a chord intercept above both ends.
    let gl = Interval::point(al) * Interval::point(l);
    let gu = Interval::point(u);
    let s = ((u - al * l) / (u - l)).clamp(al, 1.0);
    let t = chord_t(s, l, gl, u, gu);
    let lower_s = if u >= -l { 1.0 } else { al };
    Relax {
        lower: Line { s: lower_s, t: 0.0 },
        upper: Line { s, t },
    }
}

/// Relaxation of `z²` on `[l, u]`: the tangent at the midpoint below (`(z−c)² ≥ 0`), the chord
/// (convexity, intercept from the end values) above.
fn relax_sqr(l: f64, u: f64) -> Relax {
    if !l.is_finite() || !u.is_finite() {
        return Relax {
            lower: Line::ZERO,
            upper: Line::constant(f64::INFINITY),
        };
    }
    let c = Interval::new(l, u).mid();
    // z² ≥ 2c·z − c² exactly; 2c is exact, −c² rounded down.
    let lower = Line {
        s: 2.0 * c,
        t: -(Interval::point(c).sqr().hi),
    };
    let s = l + u;
    let t = chord_t(s, l, Interval::point(l).sqr(), u, Interval::point(u).sqr());
    Relax {
        lower,
        upper: Line { s, t },
    }
}

/// Relaxation of `sin` (`cos` when `cos` is true) on `[l, u]` by its Taylor form around the
/// midpoint `c`: with the f64 slope `s ≈ g'(c)`,
/// `g(z) − s·z ∈ g(c) − s·c + (g'(c) − s)(z − c) + g''([l,u])/2·(z − c)²`, enclosed in interval
/// arithmetic; replaced by the constant interval bounds when those are narrower.
fn relax_trig(l: f64, u: f64, cos: bool) -> Relax {
    let z = Interval::new(l, u);
    let range = if cos { z.cos() } else { z.sin() };
    let flat = Relax {
        lower: Line::constant(range.lo),
        upper: Line::constant(range.hi),
    };
    if !z.is_finite() || z.width() > 2.0 {
        return flat;
    }
    let c = z.mid();
    let ci = Interval::point(c);
    let (g_c, d1, d2) = if cos {
        (ci.cos(), -ci.sin(), -z.cos())
    } else {
        (ci.sin(), ci.cos(), -z.sin())
    };
    let s = d1.mid();
    let si = Interval::point(s);
    let dz = z - ci;
    let rest = g_c - si * ci + (d1 - si) * dz + d2 * Interval::new(0.5, 0.5) * dz.sqr();
    // The linear bounds' gap (upper minus lower) is rest.hi − rest.lo; the flat one's is the
    // range's width.
    if rest.width() >= range.width() {
        return flat;
    }
    Relax {
        lower: Line { s, t: rest.lo },
        upper: Line { s, t: rest.hi },
    }
}

/// The relaxation lines of the unary primitive `p` whose operand lies in `z`.
pub fn relax(p: &Prim, z: Interval) -> Relax {
    let (l, u) = (z.lo, z.hi);
    match p {
        Prim::Relu(_) => relax_leaky(l, u, 0.0),
        Prim::LeakyRelu(_, al) => relax_leaky(l, u, *al),
        Prim::MaxC(_, c) => {
            // max(z, c) = c + relu(z − c): the ReLU lines of the shifted interval, moved back.
            let sh = z - Interval::point(*c);
            let r = relax_leaky(sh.lo, sh.hi, 0.0);
            shift_relax(r, *c)
        }
        Prim::MinC(_, c) => {
            // min(z, c) = c − relu(c − z).
            let sh = Interval::point(*c) - z;
            let r = relax_leaky(sh.lo, sh.hi, 0.0);
            // −relu(w) with w = c − z: lower ← −upper(w), upper ← −lower(w); in z: slope s,
            // intercept c − s·c − t... computed exactly below.
            let neg = |ln: Line, up: bool| -> Line {
                // −(s·(c − z) + t) = s·z − s·c − t; plus c.
                let sc = Interval::point(ln.s) * Interval::point(*c);
                let k = Interval::point(*c) - sc - Interval::point(ln.t);
                Line {
                    s: ln.s,
                    t: if up { k.hi } else { k.lo },
                }
            };
            Relax {
                lower: neg(r.upper, false),
                upper: neg(r.lower, true),
            }
        }
        Prim::Sqr(_) => relax_sqr(l, u),
        Prim::Sin(_) => relax_trig(l, u, false),
        Prim::Cos(_) => relax_trig(l, u, true),
        Prim::Input(_) | Prim::Const(_) | Prim::Linear { .. } | Prim::Mul(..) => {
            unreachable!("relax is for unary nonlinear primitives")
        }
    }
}

/// The lines of `c + r(z − c)` from those of `r(w)`, `w = z − c`: `s·(z − c) + t + c`.
fn shift_relax(r: Relax, c: f64) -> Relax {
    let mv = |ln: Line, up: bool| -> Line {
        let k =
            Interval::point(ln.t) + Interval::point(c) - Interval::point(ln.s) * Interval::point(c);
        Line {
            s: ln.s,
            t: if up { k.hi } else { k.lo },
        }
    };
    Relax {
        lower: mv(r.lower, false),
        upper: mv(r.upper, true),
    }
}

/// McCormick planes of `a·b` for `a ∈ [la, ua]`, `b ∈ [lb, ub]` (both finite):
/// below `lb·a + la·b − la·lb` or `ub·a + ua·b − ua·ub`, above `ub·a + la·b − la·ub` or
/// `lb·a + ua·b − ua·lb`; of each pair the one that is tighter at the centre of the box.
pub fn mccormick(a: Interval, b: Interval) -> Option<(Plane, Plane)> {
    if !a.is_finite() || !b.is_finite() {
        return None;
    }
    let (la, ua, lb, ub) = (a.lo, a.hi, b.lo, b.hi);
    let pr = |x: f64, y: f64| Interval::point(x) * Interval::point(y);
    let lo1 = Plane {
        p: lb,
        q: la,
        t: (-pr(la, lb)).lo,
    };
    let lo2 = Plane {
        p: ub,
        q: ua,
        t: (-pr(ua, ub)).lo,
    };
    let up1 = Plane {
        p: ub,
        q: la,
        t: (-pr(la, ub)).hi,
    };
    let up2 = Plane {
        p: lb,
        q: ua,
        t: (-pr(ua, lb)).hi,
    };
    // Both planes of a pair meet the product at two opposite corners; at the centre the one
    // with the larger (lower) or smaller (upper) value is tighter.
    let (ca, cb) = (a.mid(), b.mid());
    let at = |pl: &Plane| pl.p * ca + pl.q * cb + pl.t;
    let lower = if at(&lo1) >= at(&lo2) { lo1 } else { lo2 };
    let upper = if at(&up1) <= at(&up2) { up1 } else { up2 };
    Some((lower, upper))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Every relaxation line bounds its primitive at sampled points (counts the samples).
    #[test]
    fn relaxations_bound_sampled_values() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut checked = 0usize;
        for case in 0..4000 {
            let c: f64 = rng.gen_range(-4.0..4.0);
            let w: f64 = 10f64.powf(rng.gen_range(-6.0..0.7));
            let z = Interval::new(c - w, c + w);
            let k = rng.gen_range(-2.0..2.0);
            let prims = [
                Prim::Relu(0),
                Prim::LeakyRelu(0, 0.01),
                Prim::LeakyRelu(0, 0.3),
                Prim::MaxC(0, k),
                Prim::MinC(0, k),
                Prim::Sqr(0),
                Prim::Sin(0),
                Prim::Cos(0),
            ];
            for p in &prims {
                let r = relax(p, z);
                for _ in 0..8 {
                    let t: f64 = if case % 7 == 0 {
                        [z.lo, z.hi][rng.gen_range(0..2)]
                    } else {
                        rng.gen_range(z.lo..=z.hi)
                    };
                    let g = Graph {
                        n_inputs: 1,
                        nodes: vec![Prim::Input(0), p.clone()],
                        outputs: vec![1],
                    };
                    let gi = g.eval_interval(&[Interval::point(t)])[1];
                    let lo = Interval::point(r.lower.s) * Interval::point(t)
                        + Interval::point(r.lower.t);
                    let hi = Interval::point(r.upper.s) * Interval::point(t)
                        + Interval::point(r.upper.t);
                    assert!(
                        lo.lo <= gi.hi,
                        "{p:?} on {z:?}: lower line {lo:?} above {gi:?} at {t}"
                    );
                    assert!(
                        hi.hi >= gi.lo,
                        "{p:?} on {z:?}: upper line {hi:?} below {gi:?} at {t}"
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 4000 * 8 * 8);
    }

    #[test]
    fn mccormick_planes_bound_products() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut checked = 0;
        for _ in 0..3000 {
            let a = {
                let c: f64 = rng.gen_range(-3.0..3.0);
                let w: f64 = rng.gen_range(0.0..2.0);
                Interval::new(c - w, c + w)
            };
            let b = {
                let c: f64 = rng.gen_range(-3.0..3.0);
                let w: f64 = rng.gen_range(0.0..2.0);
                Interval::new(c - w, c + w)
            };
            let (lo, up) = mccormick(a, b).unwrap();
            for _ in 0..10 {
                let x = rng.gen_range(a.lo..=a.hi);
                let y = rng.gen_range(b.lo..=b.hi);
                let v = Interval::point(x) * Interval::point(y);
                let pl = |pl: &Plane| {
                    Interval::point(pl.p) * Interval::point(x)
                        + Interval::point(pl.q) * Interval::point(y)
                        + Interval::point(pl.t)
                };
                assert!(pl(&lo).lo <= v.hi && pl(&up).hi >= v.lo);
                checked += 1;
            }
        }
        assert_eq!(checked, 30_000);
    }
}
