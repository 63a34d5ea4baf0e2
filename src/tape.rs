//! Compiled expressions: a multi-output tape (straight-line code with shared subexpressions)
//! evaluated in `f64` (single points and allocation-free batches), in outward-rounded intervals,
//! and with forward-mode derivatives in both. Guarantee: interval evaluation encloses the real
//! value at every point of the argument box, and interval derivatives enclose every (generalized)
//! derivative there, so they are usable in mean-value forms. A sub-expression that may be
//! undefined somewhere in the box (e.g. `log` of a box reaching 0) makes every value depending on
//! it the entire line, even through `sin`, `max` or `0·x`: no claim rests on undefined points.

use crate::expr::{BinOp, Expr, Func};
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
}

/// Arithmetic the tape can run on: `f64` and `Interval`.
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
        f64::powi(self, k)
    }
    #[inline]
    fn powf(self, y: f64) -> f64 {
        f64::powf(self, y)
    }
    #[inline]
    fn sin(self) -> f64 {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> f64 {
        f64::cos(self)
    }
    #[inline]
    fn tan(self) -> f64 {
        f64::tan(self)
    }
    #[inline]
    fn exp(self) -> f64 {
        f64::exp(self)
    }
    #[inline]
    fn ln(self) -> f64 {
        f64::ln(self)
    }
    #[inline]
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    #[inline]
    fn tanh(self) -> f64 {
        f64::tanh(self)
    }
    #[inline]
    fn abs(self) -> f64 {
        f64::abs(self)
    }
    /// NaN-propagating (unlike `f64::min`): an undefined argument makes the result undefined.
    #[inline]
    fn min(self, o: f64) -> f64 {
        nan_min(self, o)
    }
    #[inline]
    fn max(self, o: f64) -> f64 {
        nan_max(self, o)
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
    fn sqr(self) -> Interval {
        Interval::sqr(self)
    }
    #[inline]
    fn powi(self, k: i32) -> Interval {
        Interval::powi(self, k)
    }
    #[inline]
    fn powf(self, y: Interval) -> Interval {
        Interval::powf(self, y)
    }
    #[inline]
    fn sin(self) -> Interval {
        Interval::sin(self)
    }
    #[inline]
    fn cos(self) -> Interval {
        Interval::cos(self)
    }
    #[inline]
    fn tan(self) -> Interval {
        Interval::tan(self)
    }
    #[inline]
    fn exp(self) -> Interval {
        Interval::exp(self)
    }
    #[inline]
    fn ln(self) -> Interval {
        Interval::ln(self)
    }
    #[inline]
    fn sqrt(self) -> Interval {
        Interval::sqrt(self)
    }
    #[inline]
    fn tanh(self) -> Interval {
        Interval::tanh(self)
    }
    #[inline]
    fn abs(self) -> Interval {
        Interval::abs(self)
    }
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

#[inline]
fn nan_min(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.min(b)
    }
}

#[inline]
fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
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
        let i = self.ops.len() as u32;
        self.ops.push(op);
        self.memo.insert(key, i);
        i
    }
    fn un(&mut self, tag: u8, a: u32, op: Op) -> u32 {
        self.push(Key::Op(tag, a, 0, 0), op)
    }
    fn emit(&mut self, e: &Expr) -> u32 {
        match e {
            Expr::Num(v) => self.push(Key::Const(v.to_bits()), Op::Const(*v)),
            Expr::Var(i) => self.push(Key::Op(0, *i as u32, 0, 0), Op::Var(*i as u32)),
            Expr::Neg(a) => {
                let a = self.emit(a);
                self.un(1, a, Op::Neg(a))
            }
            Expr::Bin(op, a, b) => {
                let a = self.emit(a);
                let b = self.emit(b);
                let (tag, o) = match op {
                    BinOp::Add => (2, Op::Add(a, b)),
                    BinOp::Sub => (3, Op::Sub(a, b)),
                    BinOp::Mul => (4, Op::Mul(a, b)),
                    BinOp::Div => (5, Op::Div(a, b)),
                };
                self.push(Key::Op(tag, a, b, 0), o)
            }
            Expr::PowI(a, k) => {
                let a = self.emit(a);
                match *k {
                    1 => a,
                    2 => self.un(6, a, Op::Sqr(a)),
                    k => self.push(Key::Op(7, a, 0, k as i64), Op::PowI(a, k)),
                }
            }
            Expr::Pow(a, b) => {
                let a = self.emit(a);
                let b = self.emit(b);
                self.push(Key::Op(8, a, b, 0), Op::Pow(a, b))
            }
            Expr::Call(f, args) => {
                let a = self.emit(&args[0]);
                match f {
                    Func::Min | Func::Max => {
                        let b = self.emit(&args[1]);
                        if *f == Func::Min {
                            self.push(Key::Op(9, a, b, 0), Op::Min(a, b))
                        } else {
                            self.push(Key::Op(10, a, b, 0), Op::Max(a, b))
                        }
                    }
                    Func::Sin => self.un(11, a, Op::Sin(a)),
                    Func::Cos => self.un(12, a, Op::Cos(a)),
                    Func::Tan => self.un(13, a, Op::Tan(a)),
                    Func::Exp => self.un(14, a, Op::Exp(a)),
                    Func::Log => self.un(15, a, Op::Log(a)),
                    Func::Sqrt => self.un(16, a, Op::Sqrt(a)),
                    Func::Tanh => self.un(17, a, Op::Tanh(a)),
                    Func::Abs => self.un(18, a, Op::Abs(a)),
                }
            }
        }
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
            let v = match *op {
                Op::Const(c) => T::cst(c),
                Op::Var(i) => vars[i as usize],
                Op::Add(a, b) => s[a as usize] + s[b as usize],
                Op::Sub(a, b) => s[a as usize] - s[b as usize],
                Op::Mul(a, b) => s[a as usize] * s[b as usize],
                Op::Div(a, b) => s[a as usize] / s[b as usize],
                Op::Neg(a) => -s[a as usize],
                Op::Sqr(a) => s[a as usize].sqr(),
                Op::PowI(a, k) => s[a as usize].powi(k),
                Op::Pow(a, b) => s[a as usize].powf(s[b as usize]),
                Op::Sin(a) => s[a as usize].sin(),
                Op::Cos(a) => s[a as usize].cos(),
                Op::Tan(a) => s[a as usize].tan(),
                Op::Exp(a) => s[a as usize].exp(),
                Op::Log(a) => s[a as usize].ln(),
                Op::Sqrt(a) => s[a as usize].sqrt(),
                Op::Tanh(a) => s[a as usize].tanh(),
                Op::Abs(a) => s[a as usize].abs(),
                Op::Min(a, b) => s[a as usize].min(s[b as usize]),
                Op::Max(a, b) => s[a as usize].max(s[b as usize]),
            };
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
            let ga = |a: u32| &done[a as usize * nv..(a as usize + 1) * nv];
            // d(op) = ca * d(a) + cb * d(b)
            let (val, ca, a, cb, b): (T, T, Option<u32>, T, Option<u32>) = match *op {
                Op::Const(c) => (T::cst(c), zero, None, zero, None),
                Op::Var(i) => {
                    gk[i as usize] = T::cst(1.0);
                    (vars[i as usize], zero, None, zero, None)
                }
                Op::Add(x, y) => (
                    v[x as usize] + v[y as usize],
                    T::cst(1.0),
                    Some(x),
                    T::cst(1.0),
                    Some(y),
                ),
                Op::Sub(x, y) => (
                    v[x as usize] - v[y as usize],
                    T::cst(1.0),
                    Some(x),
                    T::cst(-1.0),
                    Some(y),
                ),
                Op::Mul(x, y) => (
                    v[x as usize] * v[y as usize],
                    v[y as usize],
                    Some(x),
                    v[x as usize],
                    Some(y),
                ),
                Op::Div(x, y) => {
                    let inv = T::cst(1.0) / v[y as usize];
                    let q = v[x as usize] / v[y as usize];
                    (q, inv, Some(x), -(q * inv), Some(y))
                }
                Op::Neg(x) => (-v[x as usize], T::cst(-1.0), Some(x), zero, None),
                Op::Sqr(x) => (
                    v[x as usize].sqr(),
                    T::cst(2.0) * v[x as usize],
                    Some(x),
                    zero,
                    None,
                ),
                Op::PowI(x, p) => (
                    v[x as usize].powi(p),
                    T::cst(p as f64) * v[x as usize].powi(p - 1),
                    Some(x),
                    zero,
                    None,
                ),
                Op::Pow(x, y) => {
                    let r = v[x as usize].powf(v[y as usize]);
                    // d(a^b) = b a^(b-1) da + a^b ln(a) db
                    let ca = v[y as usize] * v[x as usize].powf(v[y as usize] - T::cst(1.0));
                    let cb = r * v[x as usize].ln();
                    (r, ca, Some(x), cb, Some(y))
                }
                Op::Sin(x) => (
                    v[x as usize].sin(),
                    v[x as usize].cos(),
                    Some(x),
                    zero,
                    None,
                ),
                Op::Cos(x) => (
                    v[x as usize].cos(),
                    -v[x as usize].sin(),
                    Some(x),
                    zero,
                    None,
                ),
                Op::Tan(x) => {
                    let t = v[x as usize].tan();
                    (t, T::cst(1.0) + t.sqr(), Some(x), zero, None)
                }
                Op::Exp(x) => {
                    let e = v[x as usize].exp();
                    (e, e, Some(x), zero, None)
                }
                Op::Log(x) => (
                    v[x as usize].ln(),
                    T::cst(1.0) / v[x as usize],
                    Some(x),
                    zero,
                    None,
                ),
                Op::Sqrt(x) => {
                    let s = v[x as usize].sqrt();
                    (s, T::cst(0.5) / s, Some(x), zero, None)
                }
                Op::Tanh(x) => {
                    let t = v[x as usize].tanh();
                    (t, T::cst(1.0) - t.sqr(), Some(x), zero, None)
                }
                Op::Abs(x) => (
                    v[x as usize].abs(),
                    v[x as usize].abs_deriv(),
                    Some(x),
                    zero,
                    None,
                ),
                Op::Min(x, y) => {
                    let (wa, wb) = T::min_weights(v[x as usize], v[y as usize]);
                    (v[x as usize].min(v[y as usize]), wa, Some(x), wb, Some(y))
                }
                Op::Max(x, y) => {
                    // max(a, b) = -min(-a, -b): the weights are those of min on the negations.
                    let (wa, wb) = T::min_weights(-v[x as usize], -v[y as usize]);
                    (v[x as usize].max(v[y as usize]), wa, Some(x), wb, Some(y))
                }
            };
            if T::STRICT && (val.undefined() || op.reads_undefined(v)) {
                // An undefined value has no derivative to enclose.
                gk.fill(T::poison());
                v.push(T::poison());
                continue;
            }
            if let Some(a) = a {
                let gaa = ga(a);
                for j in 0..nv {
                    gk[j] = ca * gaa[j];
                }
            }
            if let Some(b) = b {
                let gbb = ga(b);
                for j in 0..nv {
                    gk[j] = gk[j] + cb * gbb[j];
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
            let s = |a: u32| &done[a as usize * len..(a as usize + 1) * len];
            macro_rules! map1 {
                ($a:expr, |$x:ident| $e:expr) => {{
                    for (d, &$x) in dst.iter_mut().zip(s($a)) {
                        *d = $e;
                    }
                }};
            }
            macro_rules! map2 {
                ($a:expr, $b:expr, |$x:ident, $y:ident| $e:expr) => {{
                    for ((d, &$x), &$y) in dst.iter_mut().zip(s($a)).zip(s($b)) {
                        *d = $e;
                    }
                }};
            }
            match *op {
                Op::Const(c) => dst.fill(c),
                Op::Var(i) => dst.copy_from_slice(&vars[i as usize * len..(i as usize + 1) * len]),
                Op::Add(a, b) => map2!(a, b, |x, y| x + y),
                Op::Sub(a, b) => map2!(a, b, |x, y| x - y),
                Op::Mul(a, b) => map2!(a, b, |x, y| x * y),
                Op::Div(a, b) => map2!(a, b, |x, y| x / y),
                Op::Neg(a) => map1!(a, |x| -x),
                Op::Sqr(a) => map1!(a, |x| x * x),
                Op::PowI(a, p) => {
                    if p == 3 {
                        map1!(a, |x| x * x * x)
                    } else {
                        map1!(a, |x| x.powi(p))
                    }
                }
                Op::Pow(a, b) => map2!(a, b, |x, y| x.powf(y)),
                Op::Sin(a) => map1!(a, |x| x.sin()),
                Op::Cos(a) => map1!(a, |x| x.cos()),
                Op::Tan(a) => map1!(a, |x| x.tan()),
                Op::Exp(a) => map1!(a, |x| x.exp()),
                Op::Log(a) => map1!(a, |x| x.ln()),
                Op::Sqrt(a) => map1!(a, |x| x.sqrt()),
                Op::Tanh(a) => map1!(a, |x| x.tanh()),
                Op::Abs(a) => map1!(a, |x| x.abs()),
                Op::Min(a, b) => map2!(a, b, |x, y| nan_min(x, y)),
                Op::Max(a, b) => map2!(a, b, |x, y| nan_max(x, y)),
            }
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
}
