//! The checker's own outward-rounded interval arithmetic (written independently of the
//! certifier's). Guarantee: for every operation, the exact real result for every choice of
//! arguments inside the operand intervals lies in the returned interval. Basic operations are
//! rounded to nearest and widened one ulp outward unless an error-free transformation shows the
//! rounded result is exact; libm results are widened by [`LIBM_ULPS`] ulps; `sin tan tanh` of the
//! exact point 0, `exp(0)`, `log(1)` and `cos(0)` are exact. Anything undefined or NaN becomes the
//! entire line, so a claim resting on it fails instead of passing.

use std::f64::consts::{FRAC_PI_2, PI};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Outward widening applied to libm results, in ulps.
pub const LIBM_ULPS: u32 = 4;

/// Directed rounding of single f64 operations: `*_up(..) >=` the exact result, `*_down(..) <=`.
pub mod rnd {
    /// Next float above (NaN → +inf, so a NaN can only loosen an upper bound).
    #[inline]
    pub fn up(x: f64) -> f64 {
        if x.is_nan() {
            f64::INFINITY
        } else {
            x.next_up()
        }
    }
    #[inline]
    pub fn down(x: f64) -> f64 {
        if x.is_nan() {
            f64::NEG_INFINITY
        } else {
            x.next_down()
        }
    }
    #[inline]
    pub fn up_n(mut x: f64, k: u32) -> f64 {
        for _ in 0..k {
            x = up(x);
        }
        x
    }
    #[inline]
    pub fn down_n(mut x: f64, k: u32) -> f64 {
        for _ in 0..k {
            x = down(x);
        }
        x
    }

    /// Knuth's TwoSum: `s = fl(a+b)` and the exact error `a + b − s` (valid when `s` is finite).
    #[inline]
    pub fn two_sum(a: f64, b: f64) -> (f64, f64) {
        let s = a + b;
        let bb = s - a;
        let e = (a - (s - bb)) + (b - bb);
        (s, e)
    }

    /// Dekker's TwoProduct (Veltkamp splitting, no FMA needed): `p = fl(a·b)` and the exact error,
    /// valid when no overflow or underflow occurs (checked by `mul_exact`).
    #[inline]
    fn two_prod(a: f64, b: f64) -> (f64, f64) {
        const SPLIT: f64 = 134217729.0; // 2^27 + 1
        let p = a * b;
        let ca = SPLIT * a;
        let ah = ca - (ca - a);
        let al = a - ah;
        let cb = SPLIT * b;
        let bh = cb - (cb - b);
        let bl = b - bh;
        let e = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
        (p, e)
    }

    /// Whether `fl(a·b) = a·b` exactly, decided conservatively (false when unsure).
    #[inline]
    pub fn mul_exact(a: f64, b: f64, p: f64) -> bool {
        if a == 0.0 || b == 0.0 {
            return true;
        }
        let (aa, bb, pp) = (a.abs(), b.abs(), p.abs());
        // Ranges in which splitting cannot overflow and the error term cannot underflow.
        if !(aa < 1e290 && bb < 1e290 && pp < 1e290 && aa > 1e-280 && bb > 1e-280 && pp > 1e-280) {
            return false;
        }
        two_prod(a, b).1 == 0.0
    }

    #[inline]
    pub fn add_up(a: f64, b: f64) -> f64 {
        let (s, e) = two_sum(a, b);
        if s.is_finite() && e <= 0.0 {
            s
        } else {
            up(s)
        }
    }
    #[inline]
    pub fn add_down(a: f64, b: f64) -> f64 {
        let (s, e) = two_sum(a, b);
        if s.is_finite() && e >= 0.0 {
            s
        } else {
            down(s)
        }
    }
    #[inline]
    pub fn sub_up(a: f64, b: f64) -> f64 {
        add_up(a, -b)
    }
    #[inline]
    pub fn sub_down(a: f64, b: f64) -> f64 {
        add_down(a, -b)
    }
    /// `0·x = 0` for every real `x`, including the ends of an unbounded interval.
    #[inline]
    pub fn mul_up(a: f64, b: f64) -> f64 {
        if a == 0.0 || b == 0.0 {
            return 0.0;
        }
        let p = a * b;
        if p.is_finite() && mul_exact(a, b, p) {
            p
        } else {
            up(p)
        }
    }
    #[inline]
    pub fn mul_down(a: f64, b: f64) -> f64 {
        if a == 0.0 || b == 0.0 {
            return 0.0;
        }
        let p = a * b;
        if p.is_finite() && mul_exact(a, b, p) {
            p
        } else {
            down(p)
        }
    }
    /// Fast variants for hot loops: one ulp outward unless an operand is zero.
    #[inline]
    pub fn fmul_up(a: f64, b: f64) -> f64 {
        if a == 0.0 || b == 0.0 {
            0.0
        } else {
            up(a * b)
        }
    }
    #[inline]
    pub fn fmul_down(a: f64, b: f64) -> f64 {
        if a == 0.0 || b == 0.0 {
            0.0
        } else {
            down(a * b)
        }
    }
    #[inline]
    pub fn fadd_up(a: f64, b: f64) -> f64 {
        if b == 0.0 {
            a
        } else if a == 0.0 {
            b
        } else {
            up(a + b)
        }
    }
    #[inline]
    pub fn fadd_down(a: f64, b: f64) -> f64 {
        if b == 0.0 {
            a
        } else if a == 0.0 {
            b
        } else {
            down(a + b)
        }
    }
    #[inline]
    pub fn div_up(a: f64, b: f64) -> f64 {
        let q = a / b;
        if a == 0.0 && b != 0.0 {
            return 0.0;
        }
        if q.is_finite() && q != 0.0 && mul_exact(q, b, q * b) && q * b == a {
            q
        } else {
            up(q)
        }
    }
    #[inline]
    pub fn div_down(a: f64, b: f64) -> f64 {
        let q = a / b;
        if a == 0.0 && b != 0.0 {
            return 0.0;
        }
        if q.is_finite() && q != 0.0 && mul_exact(q, b, q * b) && q * b == a {
            q
        } else {
            down(q)
        }
    }
    #[inline]
    pub fn sqrt_up(a: f64) -> f64 {
        if a.is_nan() || a < 0.0 {
            return f64::INFINITY;
        }
        let s = a.sqrt();
        if s == 0.0 || (mul_exact(s, s, s * s) && s * s == a) {
            s
        } else {
            up(s)
        }
    }
    #[inline]
    pub fn sqrt_down(a: f64) -> f64 {
        if a.is_nan() {
            return 0.0;
        }
        let a = a.max(0.0);
        let s = a.sqrt();
        if s == 0.0 || (mul_exact(s, s, s * s) && s * s == a) {
            s
        } else {
            down(s).max(0.0)
        }
    }
}

use rnd::*;

/// A closed interval `[lo, hi]` of reals; ends may be infinite. `lo <= hi` always holds for
/// values produced by this module.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct I {
    pub lo: f64,
    pub hi: f64,
}

impl Default for I {
    fn default() -> Self {
        I::point(0.0)
    }
}

impl I {
    pub const ENTIRE: I = I {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };
    pub const ZERO: I = I { lo: 0.0, hi: 0.0 };
    pub const ONE: I = I { lo: 1.0, hi: 1.0 };
    /// `[0, 1]`: the derivative of an unstable ReLU.
    pub const UNIT: I = I { lo: 0.0, hi: 1.0 };

    /// Build `[lo, hi]`; anything NaN or reversed becomes the entire line.
    #[inline]
    pub fn new(lo: f64, hi: f64) -> I {
        if lo <= hi {
            I { lo, hi }
        } else {
            I::ENTIRE
        }
    }
    #[inline]
    pub fn point(x: f64) -> I {
        I::new(x, x)
    }
    #[inline]
    pub fn is_point(self) -> bool {
        self.lo == self.hi
    }
    #[inline]
    pub fn contains(self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
    #[inline]
    pub fn contains_zero(self) -> bool {
        self.lo <= 0.0 && 0.0 <= self.hi
    }
    #[inline]
    pub fn subset_of(self, o: I) -> bool {
        o.lo <= self.lo && self.hi <= o.hi
    }
    #[inline]
    pub fn overlaps(self, o: I) -> bool {
        self.lo <= o.hi && o.lo <= self.hi
    }
    #[inline]
    pub fn hull(self, o: I) -> I {
        I::new(self.lo.min(o.lo), self.hi.max(o.hi))
    }
    /// Intersection of two enclosures of the same quantity. Both contain the true value, so an
    /// empty result can only come from an undefined quantity; then `self` is returned unchanged.
    #[inline]
    pub fn meet(self, o: I) -> I {
        let lo = self.lo.max(o.lo);
        let hi = self.hi.min(o.hi);
        if lo <= hi {
            I { lo, hi }
        } else {
            self
        }
    }
    /// A float inside the interval near its middle (the mean-value forms' centre).
    #[inline]
    pub fn mid(self) -> f64 {
        if self.lo == f64::NEG_INFINITY || self.hi == f64::INFINITY {
            return if self.contains(0.0) {
                0.0
            } else if self.lo.is_finite() {
                self.lo
            } else {
                self.hi
            };
        }
        let m = self.lo + 0.5 * (self.hi - self.lo);
        m.clamp(self.lo, self.hi)
    }
    /// Upper bound on `max(hi − c, c − lo)`.
    #[inline]
    pub fn rad_about(self, c: f64) -> f64 {
        sub_up(self.hi, c).max(sub_up(c, self.lo)).max(0.0)
    }
    /// Upper bound on `hi − lo`.
    #[inline]
    pub fn width_up(self) -> f64 {
        sub_up(self.hi, self.lo)
    }
    /// Upper bound on `|x|` over the interval.
    #[inline]
    pub fn mag(self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }
    /// Lower bound on `|x|` over the interval.
    #[inline]
    pub fn mig(self) -> f64 {
        if self.contains_zero() {
            0.0
        } else {
            self.lo.abs().min(self.hi.abs())
        }
    }
    #[inline]
    pub fn is_finite(self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// Tight square: `[0, ..]` when the interval contains 0.
    #[inline]
    pub fn sqr(self) -> I {
        if self.lo >= 0.0 {
            I::new(mul_down(self.lo, self.lo), mul_up(self.hi, self.hi))
        } else if self.hi <= 0.0 {
            I::new(mul_down(self.hi, self.hi), mul_up(self.lo, self.lo))
        } else {
            let m = self.mag();
            I::new(0.0, mul_up(m, m))
        }
    }

    /// Integer power; even powers are tight around 0; negative powers are `1/x^|k|`.
    pub fn powi(self, k: i32) -> I {
        if k == 0 {
            return I::ONE;
        }
        if k < 0 {
            return I::ONE / self.powi(k.unsigned_abs().min(1 << 20) as i32);
        }
        let k = k as u32;
        let pu = |a: f64| {
            let mut r = 1.0;
            for _ in 0..k {
                r = mul_up(r, a);
            }
            r
        };
        let pd = |a: f64| {
            let mut r = 1.0;
            for _ in 0..k {
                r = mul_down(r, a);
            }
            r
        };
        if k.is_multiple_of(2) {
            let a = I::new(self.mig(), self.mag());
            I::new(pd(a.lo), pu(a.hi))
        } else {
            let lo = if self.lo >= 0.0 {
                pd(self.lo)
            } else {
                -pu(-self.lo)
            };
            let hi = if self.hi >= 0.0 {
                pu(self.hi)
            } else {
                -pd(-self.hi)
            };
            I::new(lo, hi)
        }
    }

    pub fn sqrt(self) -> I {
        if !(self.lo >= 0.0) {
            return I::ENTIRE;
        }
        I::new(sqrt_down(self.lo), sqrt_up(self.hi))
    }

    pub fn abs(self) -> I {
        I::new(self.mig(), self.mag())
    }
    pub fn min(self, o: I) -> I {
        I::new(self.lo.min(o.lo), self.hi.min(o.hi))
    }
    pub fn max(self, o: I) -> I {
        I::new(self.lo.max(o.lo), self.hi.max(o.hi))
    }
    pub fn relu(self) -> I {
        I::new(self.lo.max(0.0), self.hi.max(0.0))
    }

    /// Monotone increasing libm function applied at both ends, widened by `LIBM_ULPS`, with
    /// `exact` giving the exact value at special points.
    #[inline]
    fn mono_inc(self, f: fn(f64) -> f64, exact: fn(f64) -> Option<f64>) -> I {
        let lo = exact(self.lo).unwrap_or_else(|| down_n(f(self.lo), LIBM_ULPS));
        let hi = exact(self.hi).unwrap_or_else(|| up_n(f(self.hi), LIBM_ULPS));
        I::new(lo, hi)
    }

    pub fn exp(self) -> I {
        let r = self.mono_inc(f64::exp, |x| (x == 0.0).then_some(1.0));
        I::new(r.lo.max(0.0), r.hi)
    }

    /// Natural logarithm; the entire line unless the interval is inside `(0, inf]`.
    pub fn ln(self) -> I {
        if !(self.lo > 0.0) {
            return I::ENTIRE;
        }
        self.mono_inc(f64::ln, |x| (x == 1.0).then_some(0.0))
    }

    pub fn tanh(self) -> I {
        let r = self.mono_inc(f64::tanh, |x| (x == 0.0).then_some(0.0));
        I::new(r.lo.max(-1.0), r.hi.min(1.0))
    }

    /// Integers `k` with `k·π + phase` possibly in the interval (conservative: a critical point
    /// near an end is included, which can only widen the result).
    fn crit_range(self, phase: f64) -> Option<(i64, i64)> {
        if !(self.lo.abs() < 1e9 && self.hi.abs() < 1e9) {
            return None;
        }
        let tl = (self.lo - phase) / PI;
        let th = (self.hi - phase) / PI;
        let eps = 1e-9;
        Some(((tl - eps).ceil() as i64, (th + eps).floor() as i64))
    }

    fn libm_at(x: f64, f: fn(f64) -> f64, exact: Option<f64>) -> I {
        match exact {
            Some(v) => I::point(v),
            None => {
                let v = f(x);
                I::new(down_n(v, LIBM_ULPS), up_n(v, LIBM_ULPS))
            }
        }
    }

    pub fn sin(self) -> I {
        if !(self.hi - self.lo < 6.0) {
            return I::new(-1.0, 1.0);
        }
        let Some((k0, k1)) = self.crit_range(FRAC_PI_2) else {
            return I::new(-1.0, 1.0);
        };
        let a = I::libm_at(self.lo, f64::sin, (self.lo == 0.0).then_some(0.0));
        let b = I::libm_at(self.hi, f64::sin, (self.hi == 0.0).then_some(0.0));
        let mut r = a.hull(b);
        // sin(π/2 + kπ) = +1 for even k, −1 for odd k.
        for k in k0..=k1 {
            if k.rem_euclid(2) == 0 {
                r.hi = 1.0;
            } else {
                r.lo = -1.0;
            }
        }
        I::new(r.lo.max(-1.0), r.hi.min(1.0))
    }

    pub fn cos(self) -> I {
        if !(self.hi - self.lo < 6.0) {
            return I::new(-1.0, 1.0);
        }
        let Some((k0, k1)) = self.crit_range(0.0) else {
            return I::new(-1.0, 1.0);
        };
        let a = I::libm_at(self.lo, f64::cos, (self.lo == 0.0).then_some(1.0));
        let b = I::libm_at(self.hi, f64::cos, (self.hi == 0.0).then_some(1.0));
        let mut r = a.hull(b);
        // cos(kπ) = +1 for even k, −1 for odd k.
        for k in k0..=k1 {
            if k.rem_euclid(2) == 0 {
                r.hi = 1.0;
            } else {
                r.lo = -1.0;
            }
        }
        I::new(r.lo.max(-1.0), r.hi.min(1.0))
    }

    /// Tangent; the entire line if a pole `π/2 + kπ` may lie in the interval.
    pub fn tan(self) -> I {
        if !(self.hi - self.lo < 3.0) {
            return I::ENTIRE;
        }
        match self.crit_range(FRAC_PI_2) {
            Some((k0, k1)) if k0 > k1 => {}
            _ => return I::ENTIRE,
        }
        self.mono_inc(f64::tan, |x| (x == 0.0).then_some(0.0))
    }

    /// Real power `a^b = exp(b·ln a)`, defined for `a > 0` (and `a >= 0` when `b > 0`).
    pub fn pow(self, b: I) -> I {
        if b.is_point() && b.lo.is_finite() {
            let e = b.lo;
            if e == 0.0 {
                return if self.lo >= 0.0 { I::ONE } else { I::ENTIRE };
            }
            let ok = if e > 0.0 {
                self.lo >= 0.0
            } else {
                self.lo > 0.0
            };
            if !ok {
                return I::ENTIRE;
            }
            let at = |x: f64, upward: bool| -> f64 {
                if x == 0.0 {
                    return 0.0;
                }
                if x == 1.0 {
                    return 1.0;
                }
                let v = x.powf(e);
                if upward {
                    up_n(v, LIBM_ULPS)
                } else {
                    down_n(v, LIBM_ULPS).max(0.0)
                }
            };
            return if e > 0.0 {
                I::new(at(self.lo, false), at(self.hi, true))
            } else {
                I::new(at(self.hi, false), at(self.lo, true))
            };
        }
        if !(self.lo > 0.0) {
            return I::ENTIRE;
        }
        (b * self.ln()).exp()
    }

    /// Product rounded one ulp outward without the exactness test (hot loops).
    #[inline]
    pub fn mul_fast(self, o: I) -> I {
        let (a, b, c, d) = (self.lo, self.hi, o.lo, o.hi);
        if a >= 0.0 && c >= 0.0 {
            return I::new(fmul_down(a, c), fmul_up(b, d));
        }
        let lo = fmul_down(a, c)
            .min(fmul_down(a, d))
            .min(fmul_down(b, c))
            .min(fmul_down(b, d));
        let hi = fmul_up(a, c)
            .max(fmul_up(a, d))
            .max(fmul_up(b, c))
            .max(fmul_up(b, d));
        I::new(lo, hi)
    }

    /// `self` scaled by a float (both ends), outward rounded.
    #[inline]
    pub fn scale(self, c: f64) -> I {
        self * I::point(c)
    }
}

impl Add for I {
    type Output = I;
    #[inline]
    fn add(self, o: I) -> I {
        I::new(add_down(self.lo, o.lo), add_up(self.hi, o.hi))
    }
}
impl Sub for I {
    type Output = I;
    #[inline]
    fn sub(self, o: I) -> I {
        I::new(sub_down(self.lo, o.hi), sub_up(self.hi, o.lo))
    }
}
impl Neg for I {
    type Output = I;
    #[inline]
    fn neg(self) -> I {
        I {
            lo: -self.hi,
            hi: -self.lo,
        }
    }
}
impl Mul for I {
    type Output = I;
    #[inline]
    fn mul(self, o: I) -> I {
        let (a, b, c, d) = (self.lo, self.hi, o.lo, o.hi);
        if a >= 0.0 && c >= 0.0 {
            return I::new(mul_down(a, c), mul_up(b, d));
        }
        let lo = mul_down(a, c)
            .min(mul_down(a, d))
            .min(mul_down(b, c))
            .min(mul_down(b, d));
        let hi = mul_up(a, c)
            .max(mul_up(a, d))
            .max(mul_up(b, c))
            .max(mul_up(b, d));
        I::new(lo, hi)
    }
}
impl Div for I {
    type Output = I;
    /// Division; a divisor containing 0 gives the entire line.
    #[inline]
    fn div(self, o: I) -> I {
        if o.contains_zero() || o.lo.is_nan() || o.hi.is_nan() {
            return I::ENTIRE;
        }
        let (a, b, c, d) = (self.lo, self.hi, o.lo, o.hi);
        let lo = div_down(a, c)
            .min(div_down(a, d))
            .min(div_down(b, c))
            .min(div_down(b, d));
        let hi = div_up(a, c)
            .max(div_up(a, d))
            .max(div_up(b, c))
            .max(div_up(b, d));
        I::new(lo, hi)
    }
}
impl Add<f64> for I {
    type Output = I;
    fn add(self, o: f64) -> I {
        self + I::point(o)
    }
}
impl Sub<f64> for I {
    type Output = I;
    fn sub(self, o: f64) -> I {
        self - I::point(o)
    }
}
impl Mul<f64> for I {
    type Output = I;
    fn mul(self, o: f64) -> I {
        self * I::point(o)
    }
}

/// Lower bound on the volume of a box (product of widths rounded down).
pub fn volume_down(b: &[I]) -> f64 {
    b.iter()
        .fold(1.0, |v, x| mul_down(v, sub_down(x.hi, x.lo).max(0.0)))
}

/// Upper bound on the volume of a box.
pub fn volume_up(b: &[I]) -> f64 {
    b.iter().fold(1.0, |v, x| mul_up(v, sub_up(x.hi, x.lo)))
}

/// Enclosure of the dot product of two float vectors, from the plain float sum and an a-priori
/// error bound (|fl(Σ) − Σ| ≤ γ_k·Σ|a_i b_i| plus underflow terms); cheaper than rounding each
/// term and equally sound.
#[inline]
pub fn dot_enc(a: &[f64], b: &[f64]) -> (f64, f64) {
    let mut s = 0.0;
    let mut sa = 0.0;
    for (x, y) in a.iter().zip(b) {
        let p = x * y;
        s += p;
        sa += p.abs();
    }
    let k = a.len().min(b.len()) as f64;
    // γ_k/(1−γ_k)^2 ≤ 1.01·k·u for k·u < 1e-3, u = 2^-53; the float sum of |p_i| is within a
    // factor (1−γ_k) of the exact one. Underflow adds at most 2^-1075 per product.
    let err = up(sa * ((k + 2.0) * 1.13e-16)) + (k + 1.0) * f64::from_bits(1);
    if !(s.is_finite() && err.is_finite()) || k > 1e12 {
        return (f64::NEG_INFINITY, f64::INFINITY);
    }
    (down(s - err), up(s + err))
}

/// Upper bound on `Σ a_i b_i` for non-negative vectors.
#[inline]
pub fn dot_up_nonneg(a: &[f64], b: &[f64]) -> f64 {
    dot_enc(a, b).1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_operations_stay_exact() {
        assert_eq!(I::point(0.0) + I::point(0.0), I::point(0.0));
        assert_eq!(I::point(0.1) * I::point(0.0), I::point(0.0));
        assert_eq!(I::point(0.5) * I::point(0.5), I::point(0.25));
        assert_eq!(I::point(1.0) - I::point(0.25), I::point(0.75));
        assert_eq!(I::point(1.75) / I::point(2.0), I::point(0.875));
        assert_eq!(I::point(0.0).sin(), I::point(0.0));
        assert_eq!(I::point(0.0).cos(), I::point(1.0));
        assert_eq!(I::point(0.0).exp(), I::point(1.0));
        assert_eq!(I::point(1.0).ln(), I::point(0.0));
        assert_eq!(I::point(0.0).tanh(), I::point(0.0));
        assert_eq!(I::point(4.0).sqrt(), I::point(2.0));
    }

    #[test]
    fn inexact_operations_widen() {
        let s = I::point(0.1) + I::point(0.2);
        assert!(s.lo < s.hi && s.contains(0.1 + 0.2));
        let p = I::point(0.1) * I::point(0.3);
        assert!(p.lo < p.hi);
        let q = I::point(1.0) / I::point(3.0);
        assert!(q.lo < 1.0 / 3.0 && 1.0 / 3.0 < q.hi);
    }

    #[test]
    fn special_cases() {
        assert_eq!(I::new(-1.0, 2.0).sqr(), I::new(0.0, 4.0));
        assert_eq!(I::new(-2.0, 1.0).powi(4), I::new(0.0, 16.0));
        assert_eq!(I::new(-2.0, 1.0).powi(3), I::new(-8.0, 1.0));
        assert_eq!(I::new(1.0, 2.0) / I::new(-1.0, 1.0), I::ENTIRE);
        assert_eq!(I::new(-1.0, 2.0).sqrt(), I::ENTIRE);
        assert_eq!(I::new(0.0, 2.0).ln(), I::ENTIRE);
        assert_eq!(I::new(0.0, 7.0).sin(), I::new(-1.0, 1.0));
        let s = I::new(0.0, 2.0).sin();
        assert_eq!(s.hi, 1.0);
        assert!(s.lo <= 0.0 && s.lo > -1e-300);
        let c = I::new(3.0, 3.5).cos();
        assert_eq!(c.lo, -1.0);
        assert_eq!(I::new(1.0, 2.0).tan(), I::ENTIRE);
        assert!(I::new(-1.0, 1.0).tan().is_finite());
        assert_eq!(I::new(1.0, 2.0) * I::ENTIRE, I::ENTIRE);
        assert_eq!(I::ZERO * I::ENTIRE, I::ZERO);
        let p = I::new(4.0, 9.0).pow(I::point(0.5));
        assert!(p.contains(2.0) && p.contains(3.0) && p.hi < 3.0001);
        assert_eq!(I::new(-1.0, 1.0).pow(I::point(0.5)), I::ENTIRE);
    }

    #[test]
    fn dot_enclosure_contains_exact_small_case() {
        let (lo, hi) = dot_enc(&[0.1, 0.2, 0.3], &[3.0, 2.0, 1.0]);
        assert!(lo < 1.0 && 1.0 < hi && hi - lo < 1e-14);
    }
}
