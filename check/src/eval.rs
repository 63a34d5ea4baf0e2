//! Direct evaluation of `expr::Expr` trees (one forward loop over the arena, no recursion) in the
//! checker's interval arithmetic, and forward-mode interval derivatives. Guarantees: `eval::<I>`
//! encloses the expression's value for every point of the argument box; `eval::<Dual>`
//! additionally encloses, in `d`, every slope `(g(x) − g(c))/(x − c)` (per coordinate, in the
//! mean-value sense) for `x, c` in the box, which is what mean-value forms and the C1 Jacobian
//! need. Non-smooth `abs min max` get the hull of their one-sided derivatives, which is still a
//! valid slope enclosure. Strict: the whole line marks a possibly undefined value (a domain
//! violation somewhere in the box) and stays the whole line through every later operation, so no
//! finite claim rests on points where `f` is undefined.
use crate::expr::{BinOp, Expr, Func, Node};
use crate::interval::I;

/// Maximum number of derivative directions (states + inputs) a [`Dual`] carries.
pub const MAXD: usize = 10;

/// Arithmetic the evaluator needs.
pub trait Scalar: Copy {
    fn cst(v: f64) -> Self;
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    fn div(self, o: Self) -> Self;
    fn neg(self) -> Self;
    fn powi(self, k: i32) -> Self;
    fn pow(self, o: Self) -> Self;
    fn unary(self, f: Func) -> Self;
    fn min2(self, o: Self) -> Self;
    fn max2(self, o: Self) -> Self;
    fn sqr(self) -> Self {
        self.powi(2)
    }
    /// Possibly undefined (the value is the whole line: some point of the box violated a
    /// domain, or the box itself is unbounded).
    fn undefined(&self) -> bool;
    /// The undefined value of the same shape.
    fn poison(self) -> Self;
}

fn whole(x: &I) -> bool {
    x.lo == f64::NEG_INFINITY && x.hi == f64::INFINITY
}

impl Scalar for I {
    fn cst(v: f64) -> I {
        I::point(v)
    }
    fn add(self, o: I) -> I {
        self + o
    }
    fn sub(self, o: I) -> I {
        self - o
    }
    fn mul(self, o: I) -> I {
        self * o
    }
    fn div(self, o: I) -> I {
        self / o
    }
    fn neg(self) -> I {
        -self
    }
    fn powi(self, k: i32) -> I {
        I::powi(self, k)
    }
    fn pow(self, o: I) -> I {
        I::pow(self, o)
    }
    fn unary(self, f: Func) -> I {
        match f {
            Func::Sin => self.sin(),
            Func::Cos => self.cos(),
            Func::Tan => self.tan(),
            Func::Exp => self.exp(),
            Func::Log => self.ln(),
            Func::Sqrt => self.sqrt(),
            Func::Tanh => self.tanh(),
            Func::Abs => self.abs(),
            // Binary functions never reach `unary` (arity is checked by the parser).
            Func::Min | Func::Max => I::ENTIRE,
        }
    }
    fn min2(self, o: I) -> I {
        self.min(o)
    }
    fn max2(self, o: I) -> I {
        self.max(o)
    }
    fn sqr(self) -> I {
        I::sqr(self)
    }
    fn undefined(&self) -> bool {
        whole(self)
    }
    fn poison(self) -> I {
        I::ENTIRE
    }
}

/// An interval value with interval partial derivatives (`d[k]` for `k < nd`; beyond `nd`, zero).
#[derive(Clone, Copy, Debug)]
pub struct Dual {
    pub v: I,
    pub d: [I; MAXD],
    pub nd: usize,
}

impl Dual {
    pub fn constant(v: I) -> Dual {
        Dual {
            v,
            d: [I::ZERO; MAXD],
            nd: 0,
        }
    }
    /// The `k`-th of `nd` independent variables, ranging over `v`.
    pub fn var(v: I, k: usize, nd: usize) -> Dual {
        let mut d = [I::ZERO; MAXD];
        d[k] = I::ONE;
        Dual { v, d, nd }
    }
    #[inline]
    fn map(self, v: I, f: impl Fn(I) -> I) -> Dual {
        let mut d = [I::ZERO; MAXD];
        for k in 0..self.nd {
            d[k] = f(self.d[k]);
        }
        Dual { v, d, nd: self.nd }
    }
    #[inline]
    fn zip(self, o: Dual, v: I, f: impl Fn(I, I) -> I) -> Dual {
        let nd = self.nd.max(o.nd);
        let mut d = [I::ZERO; MAXD];
        for k in 0..nd {
            d[k] = f(self.d[k], o.d[k]);
        }
        Dual { v, d, nd }
    }
    /// Chain rule with an enclosure `g` of the outer derivative over the argument's range.
    #[inline]
    fn chain(self, v: I, g: I) -> Dual {
        self.map(v, |dk| g * dk)
    }
}

impl Scalar for Dual {
    fn cst(v: f64) -> Dual {
        Dual::constant(I::point(v))
    }
    fn add(self, o: Dual) -> Dual {
        self.zip(o, self.v + o.v, |a, b| a + b)
    }
    fn sub(self, o: Dual) -> Dual {
        self.zip(o, self.v - o.v, |a, b| a - b)
    }
    fn mul(self, o: Dual) -> Dual {
        let (av, bv) = (self.v, o.v);
        self.zip(o, av * bv, |a, b| a * bv + b * av)
    }
    fn div(self, o: Dual) -> Dual {
        let q = self.v / o.v;
        let bv = o.v;
        self.zip(o, q, |a, b| (a - q * b) / bv)
    }
    fn neg(self) -> Dual {
        self.map(-self.v, |a| -a)
    }
    fn powi(self, k: i32) -> Dual {
        let v = self.v.powi(k);
        if k == 0 {
            return Dual::constant(v);
        }
        let g = self.v.powi(k - 1) * I::point(k as f64);
        self.chain(v, g)
    }
    fn pow(self, o: Dual) -> Dual {
        // d(a^b) = a^b·(b'·ln a + b·a'/a)
        let p = self.v.pow(o.v);
        let la = self.v.ln();
        let (av, bv) = (self.v, o.v);
        self.zip(o, p, |da, db| p * (db * la + bv * da / av))
    }
    fn unary(self, f: Func) -> Dual {
        let x = self.v;
        match f {
            Func::Sin => self.chain(x.sin(), x.cos()),
            Func::Cos => self.chain(x.cos(), -x.sin()),
            Func::Tan => {
                let t = x.tan();
                self.chain(t, I::ONE + t.sqr())
            }
            Func::Exp => {
                let e = x.exp();
                self.chain(e, e)
            }
            Func::Log => self.chain(x.ln(), I::ONE / x),
            Func::Sqrt => {
                let s = x.sqrt();
                self.chain(s, I::ONE / (s * I::point(2.0)))
            }
            Func::Tanh => {
                let t = x.tanh();
                self.chain(t, I::ONE - t.sqr())
            }
            Func::Abs => {
                let g = if x.lo >= 0.0 {
                    I::ONE
                } else if x.hi <= 0.0 {
                    -I::ONE
                } else {
                    I::new(-1.0, 1.0)
                };
                self.chain(x.abs(), g)
            }
            Func::Min | Func::Max => Dual::constant(I::ENTIRE),
        }
    }
    fn min2(self, o: Dual) -> Dual {
        if self.v.hi <= o.v.lo {
            self
        } else if o.v.hi <= self.v.lo {
            o
        } else {
            self.zip(o, self.v.min(o.v), |a, b| a.hull(b))
        }
    }
    fn max2(self, o: Dual) -> Dual {
        if self.v.lo >= o.v.hi {
            self
        } else if o.v.lo >= self.v.hi {
            o
        } else {
            self.zip(o, self.v.max(o.v), |a, b| a.hull(b))
        }
    }
    fn sqr(self) -> Dual {
        let g = self.v * I::point(2.0);
        self.chain(self.v.sqr(), g)
    }
    fn undefined(&self) -> bool {
        whole(&self.v)
    }
    fn poison(self) -> Dual {
        Dual {
            v: I::ENTIRE,
            d: [I::ENTIRE; MAXD],
            nd: MAXD,
        }
    }
}

/// `f(x)`, or the undefined value if `x` is (possibly) undefined.
#[inline(always)]
fn strict1<T: Scalar>(x: T, f: impl FnOnce(T) -> T) -> T {
    if x.undefined() {
        x.poison()
    } else {
        f(x)
    }
}

/// `f(x, y)`, or the undefined value if `x` or `y` is (possibly) undefined.
#[inline(always)]
fn strict2<T: Scalar>(x: T, y: T, f: impl FnOnce(T, T) -> T) -> T {
    if x.undefined() || y.undefined() {
        x.poison()
    } else {
        f(x, y)
    }
}

/// Evaluate `e` with `vars[i]` for `Var(i)` (states first, then inputs): one forward loop over
/// the arena (operands come first), so the cost in stack is the same for every expression.
/// Strict: once a sub-expression is possibly undefined, so is everything computed from it, even
/// where an operation would map the whole line to a bounded set (`sin`, `max`, `0·x`, `x^0`).
pub fn eval<T: Scalar>(e: &Expr, vars: &[T]) -> T {
    let nodes = e.nodes();
    let mut v: Vec<T> = Vec::with_capacity(nodes.len());
    for node in nodes {
        let r = match *node {
            Node::Num(c) => T::cst(c),
            Node::Var(i) => vars[i],
            Node::Neg(a) => strict1(v[a], |x| x.neg()),
            Node::Bin(op, a, b) => strict2(v[a], v[b], |x, y| match op {
                BinOp::Add => x.add(y),
                BinOp::Sub => x.sub(y),
                BinOp::Mul => x.mul(y),
                BinOp::Div => x.div(y),
            }),
            Node::PowI(a, k) => strict1(v[a], |x| if k == 2 { x.sqr() } else { x.powi(k) }),
            Node::Pow(a, b) => strict2(v[a], v[b], |x, y| x.pow(y)),
            Node::Call1(f, a) => strict1(v[a], |x| x.unary(f)),
            Node::Call2(f, a, b) => strict2(v[a], v[b], |x, y| match f {
                Func::Min => x.min2(y),
                Func::Max => x.max2(y),
                // Not built by the parser or `Expr::call` (arity is checked); undefined is
                // the sound answer.
                _ => x.poison(),
            }),
        };
        v.push(r);
    }
    v[nodes.len() - 1]
}

/// The dynamics `f = (f_1, ..., f_n)` as parsed expressions over `n` states and `m` inputs.
#[derive(Clone, Debug)]
pub struct Dynamics {
    pub n: usize,
    pub m: usize,
    pub exprs: Vec<Expr>,
}

impl Dynamics {
    /// `f(X, U)` by the natural interval extension.
    pub fn eval_box(&self, x: &[I], u: &[I], out: &mut [I]) {
        let mut vars = [I::ZERO; 2 * MAXD];
        vars[..self.n].copy_from_slice(x);
        vars[self.n..self.n + self.m].copy_from_slice(u);
        for (o, e) in out.iter_mut().zip(&self.exprs) {
            *o = eval(e, &vars[..self.n + self.m]);
        }
    }

    /// Value and slope enclosures over the box with respect to `nd` directions, the duals of the
    /// variables supplied by the caller.
    pub fn eval_dual(&self, vars: &[Dual], out: &mut [Dual]) {
        for (o, e) in out.iter_mut().zip(&self.exprs) {
            *o = eval(e, vars);
        }
    }

    /// For a fixed input `u`: `F(B)` (natural extension intersected with the mean-value form about
    /// the box midpoint `c`), `f(c)` and the slope matrix `J` (n×n, row-major) over `B`.
    pub fn image_fixed_u(&self, b: &[I], u: &[f64], img: &mut FixedUImage) {
        let n = self.n;
        let mut vars = [Dual::constant(I::ZERO); 2 * MAXD];
        for k in 0..n {
            vars[k] = Dual::var(b[k], k, n);
        }
        for j in 0..self.m {
            vars[n + j] = Dual::constant(I::point(u[j]));
        }
        let mut out = [Dual::constant(I::ZERO); MAXD];
        self.eval_dual(&vars[..n + self.m], &mut out[..n]);
        for k in 0..n {
            img.c[k] = b[k].mid();
        }
        let mut pv = [I::ZERO; 2 * MAXD];
        for k in 0..n {
            pv[k] = I::point(img.c[k]);
        }
        for j in 0..self.m {
            pv[n + j] = I::point(u[j]);
        }
        let mut fc = [I::ZERO; MAXD];
        for (o, e) in fc.iter_mut().zip(&self.exprs) {
            *o = eval(e, &pv[..n + self.m]);
        }
        for i in 0..n {
            img.fc[i] = fc[i];
            let mut mv = fc[i];
            for k in 0..n {
                let dk = out[i].d[k];
                img.jac[i * n + k] = dk;
                mv = mv + dk * (b[k] - I::point(img.c[k]));
            }
            img.z[i] = out[i].v.meet(mv);
        }
    }
}

/// Output of [`Dynamics::image_fixed_u`].
#[derive(Clone, Debug)]
pub struct FixedUImage {
    /// Enclosure of `f(B, u)`.
    pub z: Vec<I>,
    /// The centre `c` (a float point of `B`).
    pub c: Vec<f64>,
    /// Enclosure of `f(c, u)`.
    pub fc: Vec<I>,
    /// Slope enclosure `∂f/∂x` over `B`, row-major n×n.
    pub jac: Vec<I>,
}

impl FixedUImage {
    pub fn new(n: usize) -> FixedUImage {
        FixedUImage {
            z: vec![I::ZERO; n],
            c: vec![0.0; n],
            fc: vec![I::ZERO; n],
            jac: vec![I::ZERO; n * n],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::parse;
    use std::collections::BTreeMap;

    fn dyn2(src: &[&str]) -> Dynamics {
        let vars: Vec<String> = vec!["x1".into(), "x2".into(), "u".into()];
        let exprs = src
            .iter()
            .map(|s| parse(s, &vars, &BTreeMap::new()).unwrap())
            .collect();
        Dynamics { n: 2, m: 1, exprs }
    }

    #[test]
    fn undefined_subexpressions_stay_undefined() {
        // Each is undefined somewhere in the box, so no finite claim may come out, even where
        // the outer operation maps the whole line to a bounded set.
        let b = [I::new(-1.0, 1.0), I::new(0.0, 0.0)];
        for src in [
            "max(1, -max(log(-0.66), x1))",
            "sin(log(x1))",
            "0*sqrt(x1)",
            "sqrt(x1)^0",
            "tanh(1/x1)",
            "min(abs(log(x1)), 2)",
        ] {
            let d = dyn2(&[src, "x2"]);
            let mut out = [I::ZERO; 2];
            d.eval_box(&b, &[I::ZERO], &mut out);
            assert!(whole(&out[0]), "{src}: {:?}", out[0]);
            let mut img = FixedUImage::new(2);
            d.image_fixed_u(&b, &[0.0], &mut img);
            assert!(whole(&img.z[0]) && whole(&img.jac[0]), "{src}");
        }
        // Defined everywhere on the box: still a finite enclosure.
        let d = dyn2(&["max(1, -x1) + sin(x1)", "x2"]);
        let mut out = [I::ZERO; 2];
        d.eval_box(&b, &[I::ZERO], &mut out);
        assert!(out[0].lo.is_finite() && out[0].hi.is_finite());
    }

    #[test]
    fn paper_dynamics_at_equilibrium_is_exact() {
        let d = dyn2(&["x1 + 0.1*x2", "x2 + 0.1*(x1 + x1^3 + x2 + u)"]);
        let mut out = [I::ZERO; 2];
        d.eval_box(&[I::ZERO, I::ZERO], &[I::ZERO], &mut out);
        assert_eq!(out, [I::ZERO, I::ZERO]);
    }

    #[test]
    fn jacobian_encloses_true_derivative() {
        let d = dyn2(&["x1 + 0.1*x2", "x2 + 0.1*(x1 + x1^3 + x2 + u)"]);
        let b = [I::new(0.5, 0.6), I::new(-0.1, 0.1)];
        let mut img = FixedUImage::new(2);
        d.image_fixed_u(&b, &[0.2], &mut img);
        // ∂f2/∂x1 = 0.1(1 + 3 x1^2) ∈ [0.175, 0.208]
        assert!(img.jac[2].lo <= 0.175 && img.jac[2].hi >= 0.208);
        assert!(img.jac[2].hi < 0.21);
        assert!(img.jac[0].contains(1.0) && img.jac[0].is_point());
        // f over B contains f at the corners
        let corner = 0.1 + 0.1 * (0.6 + 0.6f64.powi(3) + 0.1 + 0.2);
        assert!(img.z[1].contains(corner) && img.z[1].hi - corner < 0.05);
    }

    #[test]
    fn nonsmooth_slopes() {
        let d = dyn2(&["abs(x1)", "max(x1, x2)"]);
        let b = [I::new(-1.0, 2.0), I::new(0.0, 1.0)];
        let mut img = FixedUImage::new(2);
        d.image_fixed_u(&b, &[0.0], &mut img);
        assert_eq!(img.jac[0], I::new(-1.0, 1.0));
        assert_eq!(img.jac[2], I::new(0.0, 1.0));
        assert_eq!(img.jac[3], I::new(0.0, 1.0));
    }
}
