//! Compiled expressions: a multi-output tape (straight-line code with shared subexpressions)
//! evaluated in `f64` (single points and allocation-free batches), in outward-rounded intervals,
//! and with forward-mode derivatives in both. Each operator's value and derivative live together
//! in one rule ([`Op::rule`]) that all three evaluators share; compiling is a loop over the
//! expression arena, so neither step recurses. Guarantee: interval evaluation encloses the real
//! value at every point of the argument box, and interval derivatives enclose every (generalized)
//! derivative there, so they are usable in mean-value forms. A sub-expression that may be
//! undefined somewhere in the box (e.g. `log` of a box reaching 0) makes every value depending on
//! it the entire line, even through `sin`, `max` or `0·x`: no claim rests on undefined points.

use crate::expr::{BinOp, Expr, Func, Node};
use crate::interval::Interval;
use std::collections::HashMap;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// One instruction; operands index earlier slots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Op {
    Const(f64),
    Var(u32),
    Add(u32, u32),
    Sub(u32, u32),
    Mul(u32, u32),
    Div(u32, u32),
    Neg(u32),
    Sqr(u32),
    PowI(u32, i32),
    Pow(u32, u32),
    Sin(u32),
    Cos(u32),
    Tan(u32),
    Exp(u32),
    Log(u32),
    Sqrt(u32),
    Tanh(u32),
    Abs(u32),
    Min(u32, u32),
    Max(u32, u32),
}

/// Where an operator's rule reports its local partial derivatives (with respect to its first
/// and second operand). The closures are only called when derivatives are wanted, so plain
/// evaluation pays for values only.
trait Slopes<T> {
    fn unary(&mut self, da: impl FnOnce() -> T);
    fn binary(&mut self, dab: impl FnOnce() -> (T, T));
}

/// Values only: the derivative closures are never called (and compile away).
struct ValueOnly;

impl<T> Slopes<T> for ValueOnly {
    #[inline(always)]
    fn unary(&mut self, _: impl FnOnce() -> T) {}
    #[inline(always)]
    fn binary(&mut self, _: impl FnOnce() -> (T, T)) {}
}

/// Forward mode: the local partials `∂op/∂a`, `∂op/∂b`, for the chain rule over the operands'
/// gradients (zero for operands an operator does not have).
struct Partials<T> {
    da: T,
    db: T,
}

impl<T> Slopes<T> for Partials<T> {
    #[inline(always)]
    fn unary(&mut self, da: impl FnOnce() -> T) {
        self.da = da();
    }
    #[inline(always)]
    fn binary(&mut self, dab: impl FnOnce() -> (T, T)) {
        (self.da, self.db) = dab();
    }
}

/// Match an instruction once and evaluate `$body` with `$k` bound to a constant operator of the
/// same variant (operand slots zeroed: rules never read them) and `$a`, `$b` to the slots the
/// rule reads (a unary operator reads its operand twice and ignores the second); leaves get
/// their own expressions. With the variant a compile-time constant in each arm, the shared
/// [`Op::rule`] inlines to that operator's arithmetic alone, so every evaluator pays one match
/// per instruction and batch loops vectorize (matching inside the loop costs up to 4×). The
/// match is exhaustive: a new operator must be listed here, by its shape.
macro_rules! dispatch {
    ($op:expr, const |$c:ident| $konst:expr, var |$i:ident| $var:expr, |$k:ident, $a:ident, $b:ident| $body:expr) => {
        dispatch!(@arms $op, $c, $konst, $i, $var, $k, $a, $b, $body;
            binary: Add, Sub, Mul, Div, Pow, Min, Max;
            unary: Neg, Sqr, Sin, Cos, Tan, Exp, Log, Sqrt, Tanh, Abs)
    };
    (@arms $op:expr, $c:ident, $konst:expr, $i:ident, $var:expr, $k:ident, $a:ident, $b:ident, $body:expr;
        binary: $($bin:ident),*; unary: $($un:ident),*) => {
        match $op {
            Op::Const($c) => $konst,
            Op::Var($i) => $var,
            $(Op::$bin(x, y) => {
                let ($k, $a, $b) = (Op::$bin(0, 0), x as usize, y as usize);
                $body
            })*
            $(Op::$un(x) => {
                let ($k, $a, $b) = (Op::$un(0), x as usize, x as usize);
                $body
            })*
            // Cubes are common in dynamics: a constant exponent unrolls to products.
            Op::PowI(x, 3) => {
                let ($k, $a, $b) = (Op::PowI(0, 3), x as usize, x as usize);
                $body
            }
            Op::PowI(x, p) => {
                let ($k, $a, $b) = (Op::PowI(0, p), x as usize, x as usize);
                $body
            }
        }
    };
}

impl Op {
    /// The slots this instruction reads.
    #[inline]
    fn operands(&self) -> [Option<u32>; 2] {
        match *self {
            Op::Const(_) | Op::Var(_) => [None, None],
            Op::Add(a, b)
            | Op::Sub(a, b)
            | Op::Mul(a, b)
            | Op::Div(a, b)
            | Op::Pow(a, b)
            | Op::Min(a, b)
            | Op::Max(a, b) => [Some(a), Some(b)],
            Op::Neg(a)
            | Op::Sqr(a)
            | Op::PowI(a, _)
            | Op::Sin(a)
            | Op::Cos(a)
            | Op::Tan(a)
            | Op::Exp(a)
            | Op::Log(a)
            | Op::Sqrt(a)
            | Op::Tanh(a)
            | Op::Abs(a) => [Some(a), None],
        }
    }

    /// Whether an operand is (possibly) undefined, in which case so is the result.
    #[inline]
    fn reads_undefined<T: Scalar>(&self, slots: &[T]) -> bool {
        self.operands()
            .iter()
            .flatten()
            .any(|&a| slots[a as usize].undefined())
    }

    /// The operator's rule, value and derivative together: the value from the operand values
    /// `x` (first) and `y` (second; unary operators ignore it), with the local partial
    /// derivatives reported to `d`. Shared by [`Tape::eval`], [`Tape::eval_batch`] and
    /// [`Tape::eval_grad`]. Leaves (`Const`, `Var`) have no operands; the evaluators supply
    /// their values (and a variable's unit derivative) themselves.
    #[inline(always)]
    fn rule<T: Scalar>(self, x: T, y: T, d: &mut impl Slopes<T>) -> T {
        let one = || T::cst(1.0);
        match self {
            Op::Const(c) => T::cst(c),
            Op::Var(_) => x,
            Op::Add(..) => {
                d.binary(|| (one(), one()));
                x + y
            }
            Op::Sub(..) => {
                d.binary(|| (one(), T::cst(-1.0)));
                x - y
            }
            Op::Mul(..) => {
                d.binary(|| (y, x));
                x * y
            }
            Op::Div(..) => {
                let q = x / y;
                d.binary(|| {
                    let inv = one() / y;
                    (inv, -(q * inv))
                });
                q
            }
            Op::Neg(_) => {
                d.unary(|| T::cst(-1.0));
                -x
            }
            Op::Sqr(_) => {
                d.unary(|| T::cst(2.0) * x);
                x.sqr()
            }
            Op::PowI(_, k) => {
                d.unary(|| T::cst(k as f64) * x.powi(k - 1));
                x.powi(k)
            }
            Op::Pow(..) => {
                // d(a^b) = b a^(b-1) da + a^b ln(a) db
                let r = x.powf(y);
                d.binary(|| (y * x.powf(y - one()), r * x.ln()));
                r
            }
            Op::Sin(_) => {
                d.unary(|| x.cos());
                x.sin()
            }
            Op::Cos(_) => {
                d.unary(|| -x.sin());
                x.cos()
            }
            Op::Tan(_) => {
                let t = x.tan();
                d.unary(|| one() + t.sqr());
                t
            }
            Op::Exp(_) => {
                let e = x.exp();
                d.unary(|| e);
                e
            }
            Op::Log(_) => {
                d.unary(|| one() / x);
                x.ln()
            }
            Op::Sqrt(_) => {
                let s = x.sqrt();
                d.unary(|| T::cst(0.5) / s);
                s
            }
            Op::Tanh(_) => {
                let t = x.tanh();
                d.unary(|| one() - t.sqr());
                t
            }
            Op::Abs(_) => {
                d.unary(|| x.abs_deriv());
                x.abs()
            }
            Op::Min(..) => {
                d.binary(|| T::min_weights(x, y));
                x.min(y)
            }
            Op::Max(..) => {
                // max(a, b) = -min(-a, -b): the weights are those of min on the negations.
                d.binary(|| T::min_weights(-x, -y));
                x.max(y)
            }
        }
    }
}

/// Arithmetic the tape can run on: `f64` and `Interval`. Only primitives live here; what an
/// operator computes from them is its rule ([`Op::rule`]).
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    fn cst(v: f64) -> Self;
    fn sqr(self) -> Self;
    fn powi(self, k: i32) -> Self;
    fn powf(self, y: Self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    fn tan(self) -> Self;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sqrt(self) -> Self;
    fn tanh(self) -> Self;
    fn abs(self) -> Self;
    fn min(self, o: Self) -> Self;
    fn max(self, o: Self) -> Self;
    /// Enclosure of the (generalized) derivative of `|x|`.
    fn abs_deriv(self) -> Self;
    /// Weights `(wa, wb)` of the derivatives of `min(a, b)` (generalized where they tie).
    fn min_weights(a: Self, b: Self) -> (Self, Self);
    /// Whether the tape must propagate "undefined" explicitly. Intervals mark a possibly
    /// undefined value (a domain violation somewhere in the box) as the entire line, and some
    /// operations would otherwise turn that into a finite claim (`sin`, `max`, `0·x`, `x^0`).
    /// `f64` needs no check: NaN already propagates through every tape operation.
    const STRICT: bool;
    /// `self` is (possibly) undefined.
    fn undefined(&self) -> bool;
    /// The "undefined" value.
    fn poison() -> Self;
}

/// Primitives that both scalar types have as inherent methods of the same name (inherent
/// methods take precedence over the trait's, so these forward rather than recurse).
macro_rules! inherent {
    ($($f:ident),*) => {
        $(
            #[inline]
            fn $f(self) -> Self {
                Self::$f(self)
            }
        )*
    };
}

impl Scalar for f64 {
    #[inline]
    fn cst(v: f64) -> f64 {
        v
    }
    #[inline]
    fn sqr(self) -> f64 {
        self * self
    }
    #[inline]
    fn powi(self, k: i32) -> f64 {
        // Cubes are common in dynamics; the product vectorizes in batches where the libm
        // call does not, and equals `powi(3)` bit for bit (x·(x·x) = (x·x)·x).
        if k == 3 {
            self * self * self
        } else {
            f64::powi(self, k)
        }
    }
    #[inline]
    fn powf(self, y: f64) -> f64 {
        f64::powf(self, y)
    }
    inherent!(sin, cos, tan, exp, ln, sqrt, tanh, abs);
    /// NaN-propagating (unlike `f64::min`): an undefined argument makes the result undefined.
    #[inline]
    fn min(self, o: f64) -> f64 {
        if self.is_nan() || o.is_nan() {
            f64::NAN
        } else {
            f64::min(self, o)
        }
    }
    #[inline]
    fn max(self, o: f64) -> f64 {
        if self.is_nan() || o.is_nan() {
            f64::NAN
        } else {
            f64::max(self, o)
        }
    }
    #[inline]
    fn abs_deriv(self) -> f64 {
        if self >= 0.0 {
            1.0
        } else {
            -1.0
        }
    }
    #[inline]
    fn min_weights(a: f64, b: f64) -> (f64, f64) {
        if a <= b {
            (1.0, 0.0)
        } else {
            (0.0, 1.0)
        }
    }
    const STRICT: bool = false;
    #[inline]
    fn undefined(&self) -> bool {
        self.is_nan()
    }
    #[inline]
    fn poison() -> f64 {
        f64::NAN
    }
}

impl Scalar for Interval {
    #[inline]
    fn cst(v: f64) -> Interval {
        Interval::point(v)
    }
    #[inline]
    fn powi(self, k: i32) -> Interval {
        Interval::powi(self, k)
    }
    #[inline]
    fn powf(self, y: Interval) -> Interval {
        Interval::powf(self, y)
    }
    inherent!(sqr, sin, cos, tan, exp, ln, sqrt, tanh, abs);
    #[inline]
    fn min(self, o: Interval) -> Interval {
        Interval::min(self, o)
    }
    #[inline]
    fn max(self, o: Interval) -> Interval {
        Interval::max(self, o)
    }
    #[inline]
    fn abs_deriv(self) -> Interval {
        if self.lo > 0.0 {
            Interval::ONE
        } else if self.hi < 0.0 {
            -Interval::ONE
        } else {
            Interval::new(-1.0, 1.0)
        }
    }
    #[inline]
    fn min_weights(a: Interval, b: Interval) -> (Interval, Interval) {
        if a.hi < b.lo {
            (Interval::ONE, Interval::ZERO)
        } else if b.hi < a.lo {
            (Interval::ZERO, Interval::ONE)
        } else {
            // Clarke generalized gradient: convex combinations.
            let w = Interval::new(0.0, 1.0);
            (w, w)
        }
    }
    const STRICT: bool = true;
    #[inline]
    fn undefined(&self) -> bool {
        self.is_entire()
    }
    #[inline]
    fn poison() -> Interval {
        Interval::ENTIRE
    }
}

/// Compiled multi-output expression list over `nvars` variables.
#[derive(Clone, Debug)]
pub struct Tape {
    ops: Vec<Op>,
    outputs: Vec<u32>,
    nvars: usize,
}

#[derive(Hash, PartialEq, Eq)]
enum Key {
    Const(u64),
    Op(u8, u32, u32, i64),
}

struct Builder {
    ops: Vec<Op>,
    memo: HashMap<Key, u32>,
}

impl Builder {
    fn push(&mut self, key: Key, op: Op) -> u32 {
        if let Some(&i) = self.memo.get(&key) {
            return i;
        }
        let i = u32::try_from(self.ops.len()).expect("a tape has fewer than 2^32 slots");
        self.ops.push(op);
        self.memo.insert(key, i);
        i
    }
    fn un(&mut self, tag: u8, a: u32, op: Op) -> u32 {
        self.push(Key::Op(tag, a, 0, 0), op)
    }
    /// Emit `e` and return its slot: one forward loop over the arena, whose post-order is
    /// exactly the order a recursive emitter would visit (so the tape is the same).
    fn emit(&mut self, e: &Expr) -> u32 {
        let mut slot: Vec<u32> = Vec::with_capacity(e.nodes().len());
        for node in e.nodes() {
            let s = match *node {
                Node::Num(v) => self.push(Key::Const(v.to_bits()), Op::Const(v)),
                Node::Var(i) => {
                    let i = u32::try_from(i).expect("fewer than 2^32 variables");
                    self.push(Key::Op(0, i, 0, 0), Op::Var(i))
                }
                Node::Neg(a) => {
                    let a = slot[a];
                    self.un(1, a, Op::Neg(a))
                }
                Node::Bin(op, a, b) => {
                    let (a, b) = (slot[a], slot[b]);
                    let (tag, o) = match op {
                        BinOp::Add => (2, Op::Add(a, b)),
                        BinOp::Sub => (3, Op::Sub(a, b)),
                        BinOp::Mul => (4, Op::Mul(a, b)),
                        BinOp::Div => (5, Op::Div(a, b)),
                    };
                    self.push(Key::Op(tag, a, b, 0), o)
                }
                Node::PowI(a, k) => {
                    let a = slot[a];
                    match k {
                        1 => a,
                        2 => self.un(6, a, Op::Sqr(a)),
                        k => self.push(Key::Op(7, a, 0, k as i64), Op::PowI(a, k)),
                    }
                }
                Node::Pow(a, b) => {
                    let (a, b) = (slot[a], slot[b]);
                    self.push(Key::Op(8, a, b, 0), Op::Pow(a, b))
                }
                Node::Call2(f, a, b) => {
                    let (a, b) = (slot[a], slot[b]);
                    match f {
                        Func::Min => self.push(Key::Op(9, a, b, 0), Op::Min(a, b)),
                        Func::Max => self.push(Key::Op(10, a, b, 0), Op::Max(a, b)),
                        // Arity is checked by the parser and `Expr::call`.
                        _ => unreachable!("{} is not a two-argument function", f.name()),
                    }
                }
                Node::Call1(f, a) => {
                    let a = slot[a];
                    match f {
                        Func::Sin => self.un(11, a, Op::Sin(a)),
                        Func::Cos => self.un(12, a, Op::Cos(a)),
                        Func::Tan => self.un(13, a, Op::Tan(a)),
                        Func::Exp => self.un(14, a, Op::Exp(a)),
                        Func::Log => self.un(15, a, Op::Log(a)),
                        Func::Sqrt => self.un(16, a, Op::Sqrt(a)),
                        Func::Tanh => self.un(17, a, Op::Tanh(a)),
                        Func::Abs => self.un(18, a, Op::Abs(a)),
                        Func::Min | Func::Max => {
                            unreachable!("{} is a two-argument function", f.name())
                        }
                    }
                }
            };
            slot.push(s);
        }
        slot[slot.len() - 1]
    }
}

impl Tape {
    /// Compile expressions over `nvars` variables into one tape (common subexpressions shared).
    pub fn compile(exprs: &[Expr], nvars: usize) -> Tape {
        let mut b = Builder {
            ops: Vec::new(),
            memo: HashMap::new(),
        };
        let outputs = exprs.iter().map(|e| b.emit(e)).collect();
        Tape {
            ops: b.ops,
            outputs,
            nvars,
        }
    }

    pub fn nvars(&self) -> usize {
        self.nvars
    }
    pub fn nout(&self) -> usize {
        self.outputs.len()
    }
    pub fn len(&self) -> usize {
        self.ops.len()
    }
    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }
    pub fn ops(&self) -> &[Op] {
        &self.ops
    }

    /// Evaluate at `vars` in any scalar type; `scratch` is reused (no allocation once grown).
    pub fn eval<T: Scalar>(&self, vars: &[T], scratch: &mut Vec<T>, out: &mut [T]) {
        debug_assert_eq!(vars.len(), self.nvars);
        scratch.clear();
        for op in &self.ops {
            let s = &*scratch;
            let v = dispatch!(
                *op,
                const |c| T::cst(c),
                var | i | vars[i as usize],
                |k, a, b| k.rule(s[a], s[b], &mut ValueOnly)
            );
            let v = if T::STRICT && op.reads_undefined(s) {
                T::poison()
            } else {
                v
            };
            scratch.push(v);
        }
        for (o, &i) in out.iter_mut().zip(&self.outputs) {
            *o = scratch[i as usize];
        }
    }

    /// Value and Jacobian (`nout × nvars`, row-major) by forward-mode differentiation.
    /// `vals` has room for the tape's slots; `grads` for `slots × nvars` (both reused).
    pub fn eval_grad<T: Scalar>(
        &self,
        vars: &[T],
        scratch: &mut GradScratch<T>,
        out: &mut [T],
        jac: &mut [T],
    ) {
        let nv = self.nvars;
        let n = self.ops.len();
        let zero = T::cst(0.0);
        scratch.vals.clear();
        scratch.grads.clear();
        scratch.grads.resize(n * nv, zero);
        for (k, op) in self.ops.iter().enumerate() {
            let (v, g) = (&mut scratch.vals, &mut scratch.grads);
            let (done, rest) = g.split_at_mut(k * nv);
            let gk = &mut rest[..nv];
            let ga = |a: usize| &done[a * nv..(a + 1) * nv];
            let mut p = Partials { da: zero, db: zero };
            let val = dispatch!(
                *op,
                const |c| T::cst(c),
                var | i | {
                    gk[i as usize] = T::cst(1.0);
                    vars[i as usize]
                },
                |k, a, b| k.rule(v[a], v[b], &mut p)
            );
            if T::STRICT && (val.undefined() || op.reads_undefined(v)) {
                // An undefined value has no derivative to enclose.
                gk.fill(T::poison());
                v.push(T::poison());
                continue;
            }
            // Chain rule: d(op) = ∂a·d(a) + ∂b·d(b).
            let [a, b] = op.operands();
            if let Some(a) = a {
                let gaa = ga(a as usize);
                for j in 0..nv {
                    gk[j] = p.da * gaa[j];
                }
            }
            if let Some(b) = b {
                let gbb = ga(b as usize);
                for j in 0..nv {
                    gk[j] = gk[j] + p.db * gbb[j];
                }
            }
            v.push(val);
        }
        for (r, &i) in self.outputs.iter().enumerate() {
            out[r] = scratch.vals[i as usize];
            jac[r * nv..(r + 1) * nv]
                .copy_from_slice(&scratch.grads[i as usize * nv..(i as usize + 1) * nv]);
        }
    }

    /// Batched `f64` evaluation in structure-of-arrays layout: `vars[i*len + b]` is variable `i`
    /// of point `b`, results go to `out[r*len + b]`. One pass of the tape serves `len` points, so
    /// the interpretation overhead is amortized and the inner loops vectorize.
    pub fn eval_batch(&self, vars: &[f64], len: usize, scratch: &mut Vec<f64>, out: &mut [f64]) {
        debug_assert_eq!(vars.len(), self.nvars * len);
        scratch.resize(self.ops.len() * len, 0.0);
        for (k, op) in self.ops.iter().enumerate() {
            let (done, rest) = scratch.split_at_mut(k * len);
            let dst = &mut rest[..len];
            let s = |a: usize| &done[a * len..(a + 1) * len];
            dispatch!(
                *op,
                const |c| dst.fill(c),
                var | i | dst.copy_from_slice(&vars[i as usize * len..(i as usize + 1) * len]),
                |k, a, b| {
                    for ((d, &x), &y) in dst.iter_mut().zip(s(a)).zip(s(b)) {
                        *d = k.rule(x, y, &mut ValueOnly);
                    }
                }
            );
        }
        for (r, &i) in self.outputs.iter().enumerate() {
            out[r * len..(r + 1) * len]
                .copy_from_slice(&scratch[i as usize * len..(i as usize + 1) * len]);
        }
    }
}

/// Reusable buffers for `Tape::eval_grad`.
#[derive(Clone, Debug, Default)]
pub struct GradScratch<T> {
    vals: Vec<T>,
    grads: Vec<T>,
}

impl<T> GradScratch<T> {
    pub fn new() -> Self {
        GradScratch {
            vals: Vec::new(),
            grads: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::parse;
    use std::collections::BTreeMap;

    fn tape(srcs: &[&str]) -> Tape {
        let vars = vec!["x".to_string(), "y".to_string()];
        let p = BTreeMap::new();
        let exprs: Vec<Expr> = srcs.iter().map(|s| parse(s, &vars, &p).unwrap()).collect();
        Tape::compile(&exprs, 2)
    }

    #[test]
    fn undefined_subexpressions_stay_undefined() {
        // Each is undefined somewhere in the box; a finite enclosure would be a claim about
        // points where the function does not exist (found by the sampling test in CI).
        let b = [Interval::new(-1.0, 1.0), Interval::ZERO];
        for src in [
            "max(1, -max(log(-0.66), x))",
            "sin(log(x))",
            "0*sqrt(x)",
            "sqrt(x)^0",
            "tanh(1/x)",
            "min(abs(log(x)), 2)",
        ] {
            let t = tape(&[src]);
            let mut s = Vec::new();
            let mut out = [Interval::ZERO];
            t.eval(&b, &mut s, &mut out);
            assert!(out[0].is_entire(), "{src}: {:?}", out[0]);
            let mut gs = GradScratch::new();
            let mut jac = [Interval::ZERO; 2];
            t.eval_grad(&b, &mut gs, &mut out, &mut jac);
            assert!(
                out[0].is_entire() && jac.iter().all(|j| j.is_entire()),
                "{src}"
            );
        }
        let t = tape(&["max(1, -x) + sin(x)"]);
        let mut s = Vec::new();
        let mut out = [Interval::ZERO];
        t.eval(&b, &mut s, &mut out);
        assert!(out[0].is_finite());
    }

    #[test]
    fn shares_subexpressions() {
        let t = tape(&["x*y + sin(x*y)", "x*y"]);
        // x, y, x*y, sin, + : five slots.
        assert_eq!(t.len(), 5);
    }

    #[test]
    fn grad_matches_finite_difference() {
        let t = tape(&["x^3*y + exp(x)/y + sqrt(x) + abs(y) + max(x,y)*tanh(x)"]);
        let p = [0.7, 1.3];
        let mut gs = GradScratch::new();
        let mut out = [0.0];
        let mut jac = [0.0; 2];
        t.eval_grad(&p, &mut gs, &mut out, &mut jac);
        let mut s = Vec::new();
        for j in 0..2 {
            let h = 1e-6;
            let mut a = p;
            let mut b = p;
            a[j] += h;
            b[j] -= h;
            let (mut fa, mut fb) = ([0.0], [0.0]);
            t.eval(&a, &mut s, &mut fa);
            t.eval(&b, &mut s, &mut fb);
            let fd = (fa[0] - fb[0]) / (2.0 * h);
            assert!((fd - jac[j]).abs() < 1e-5, "d/dx{j}: {fd} vs {}", jac[j]);
        }
    }

    #[test]
    fn batch_matches_pointwise() {
        let t = tape(&["x + 0.1*y", "y + 0.1*(x + x^3 + y)"]);
        let pts = [(0.1, 0.2), (-0.5, 0.9), (1.0, -1.0)];
        let len = pts.len();
        let mut vars = vec![0.0; 2 * len];
        for (b, (x, y)) in pts.iter().enumerate() {
            vars[b] = *x;
            vars[len + b] = *y;
        }
        let mut out = vec![0.0; 2 * len];
        let mut s = Vec::new();
        t.eval_batch(&vars, len, &mut s, &mut out);
        for (b, (x, y)) in pts.iter().enumerate() {
            let mut o = [0.0; 2];
            t.eval(&[*x, *y], &mut s, &mut o);
            assert_eq!(o[0], out[b]);
            assert_eq!(o[1], out[len + b]);
        }
    }
    /// Points spread over a box, with the awkward values thrown in (zero, negatives for `log`,
    /// ties for `min`/`max`, huge and tiny magnitudes).
    fn many_points() -> Vec<(f64, f64)> {
        let mut pts = Vec::new();
        let mut z = 0x9E3779B97F4A7C15u64;
        for _ in 0..2000 {
            z = z
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let a = (z >> 11) as f64 / (1u64 << 53) as f64;
            z = z
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let b = (z >> 11) as f64 / (1u64 << 53) as f64;
            pts.push((8.0 * a - 4.0, 8.0 * b - 4.0));
        }
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-310,
            1e300,
            -1e300,
            f64::MIN_POSITIVE,
        ] {
            pts.push((v, v));
            pts.push((v, -v));
            pts.push((v, 0.5));
        }
        pts
    }

    /// The batch path and the single-point path run the same rule: bit-identical results
    /// (NaN where undefined) on every point, for each primitive on its own and combined.
    #[test]
    fn batch_matches_pointwise_bit_for_bit() {
        for srcs in [
            &["sin(x)", "sin(x*y) + sin(y)^3"][..],
            &["log(x)", "log(y*y + 1e-3) - log(x)*y"],
            &["min(x, y)", "min(sin(x), log(y))"],
            &["max(x, y)", "max(-x, 2)*max(log(x), y)"],
            &["cos(x) + tan(y) + exp(x) + sqrt(y) + tanh(x) + abs(y) + x^-3 + y^0.5 + x/y"],
        ] {
            let t = tape(srcs);
            let pts = many_points();
            let len = pts.len();
            let mut vars = vec![0.0; 2 * len];
            for (b, (x, y)) in pts.iter().enumerate() {
                vars[b] = *x;
                vars[len + b] = *y;
            }
            let mut out = vec![0.0; t.nout() * len];
            let mut s = Vec::new();
            t.eval_batch(&vars, len, &mut s, &mut out);
            let mut o = vec![0.0; t.nout()];
            for (b, (x, y)) in pts.iter().enumerate() {
                t.eval(&[*x, *y], &mut s, &mut o);
                for r in 0..t.nout() {
                    let batch = out[r * len + b];
                    assert!(
                        o[r].to_bits() == batch.to_bits() || (o[r].is_nan() && batch.is_nan()),
                        "{}: at ({x}, {y}): single {} batch {batch}",
                        srcs[r],
                        o[r]
                    );
                }
            }
        }
    }
}
