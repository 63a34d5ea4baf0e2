//! Outward-rounded interval arithmetic: the one `Interval` type every claim of the certifier rests
//! on. Guarantee: for every operation, the exact real result for any arguments inside the operand
//! intervals lies inside the returned interval (basic operations are rounded to nearest and then
//! widened one ulp outward; libm functions are widened by `LIBM_ULPS`). An empty or NaN result is
//! represented as the entire line `[-inf, inf]`, never as a silently narrow interval; the tapes
//! read the entire line as "possibly undefined" and keep it through every later operation.

use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Outward widening applied to libm results (sin, exp, ...), in ulps.
pub const LIBM_ULPS: u32 = 4;

/// Directed-rounding helpers on `f64`: `*_up` is `>=` the exact result, `*_down` is `<=`.
pub mod round {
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
    /// Widen by `k` ulps upward.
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
    /// Rounding error of `s = fl(a + b)` (Knuth's TwoSum): `a + b = s + err` exactly when no
    /// overflow occurs. Lets us widen only when the sum was inexact, and only on the side the
    /// exact value lies on.
    #[inline]
    fn two_sum_err(a: f64, b: f64, s: f64) -> f64 {
        let bb = s - a;
        (a - (s - bb)) + (b - bb)
    }
    #[inline]
    pub fn add_up(a: f64, b: f64) -> f64 {
        let s = a + b;
        if !s.is_finite() {
            return if s.is_nan() { f64::INFINITY } else { s };
        }
        let e = two_sum_err(a, b, s);
        if e > 0.0 {
            s.next_up()
        } else {
            s
        }
    }
    #[inline]
    pub fn add_down(a: f64, b: f64) -> f64 {
        let s = a + b;
        if !s.is_finite() {
            return if s.is_nan() { f64::NEG_INFINITY } else { s };
        }
        let e = two_sum_err(a, b, s);
        if e < 0.0 {
            s.next_down()
        } else {
            s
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
    #[inline]
    pub fn mul_up(a: f64, b: f64) -> f64 {
        let p = a * b;
        // 0 * x is exact; skipping the widening keeps exact zeros exact.
        if p == 0.0 && (a == 0.0 || b == 0.0) {
            0.0
        } else {
            up(p)
        }
    }
    #[inline]
    pub fn mul_down(a: f64, b: f64) -> f64 {
        let p = a * b;
        if p == 0.0 && (a == 0.0 || b == 0.0) {
            0.0
        } else {
            down(p)
        }
    }
    #[inline]
    pub fn div_up(a: f64, b: f64) -> f64 {
        let q = a / b;
        if q == 0.0 && a == 0.0 {
            0.0
        } else {
            up(q)
        }
    }
    #[inline]
    pub fn div_down(a: f64, b: f64) -> f64 {
        let q = a / b;
        if q == 0.0 && a == 0.0 {
            0.0
        } else {
            down(q)
        }
    }
    #[inline]
    pub fn sqrt_up(a: f64) -> f64 {
        let s = a.sqrt();
        if s == 0.0 {
            0.0
        } else {
            up(s)
        }
    }
    #[inline]
    pub fn sqrt_down(a: f64) -> f64 {
        let s = a.max(0.0).sqrt();
        if s == 0.0 {
            0.0
        } else {
            down(s).max(0.0)
        }
    }
    /// Whether `fl(a·b) = p` is provably the exact product (Dekker's TwoProduct by a fused
    /// multiply-add; trusted only away from underflow, where the error term is representable),
    /// and on which side the exact value lies: `Some(e)` with `a·b = p + e` exactly.
    #[inline]
    fn two_prod_err(a: f64, b: f64, p: f64) -> Option<f64> {
        if !p.is_finite() {
            return None;
        }
        if p == 0.0 {
            return (a == 0.0 || b == 0.0).then_some(0.0);
        }
        // 2^-969: below it the error term of the product may underflow.
        if p.abs() < f64::MIN_POSITIVE * 9007199254740992.0 {
            return None;
        }
        Some(a.mul_add(b, -p))
    }
    /// `mul_up` that skips the widening when TwoProduct shows the product exact or rounded up
    /// already (as tight as possible; used on point operands, where exactness matters).
    #[inline]
    pub fn mul_up_tight(a: f64, b: f64) -> f64 {
        let p = a * b;
        match two_prod_err(a, b, p) {
            Some(e) if e <= 0.0 => p,
            _ => mul_up(a, b),
        }
    }
    /// `mul_down` with the TwoProduct test (see `mul_up_tight`).
    #[inline]
    pub fn mul_down_tight(a: f64, b: f64) -> f64 {
        let p = a * b;
        match two_prod_err(a, b, p) {
            Some(e) if e >= 0.0 => p,
            _ => mul_down(a, b),
        }
    }
    /// Upper bound on `Σ a_i b_i`.
    pub fn dot_up(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .fold(0.0, |s, (x, y)| add_up(s, mul_up(*x, *y)))
    }
    /// Lower bound on `Σ a_i b_i`.
    pub fn dot_down(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .fold(0.0, |s, (x, y)| add_down(s, mul_down(*x, *y)))
    }
}

/// A closed interval `[lo, hi]` of reals (ends may be infinite).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Default for Interval {
    fn default() -> Self {
        Interval::ZERO
    }
}

impl Interval {
    pub const ZERO: Interval = Interval { lo: 0.0, hi: 0.0 };
    pub const ONE: Interval = Interval { lo: 1.0, hi: 1.0 };
    pub const ENTIRE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };

    /// `[lo, hi]`; a NaN end or `lo > hi` gives the entire line (the safe answer).
    #[inline]
    pub fn new(lo: f64, hi: f64) -> Interval {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            Interval::ENTIRE
        } else {
            Interval { lo, hi }
        }
    }
    #[inline]
    pub fn point(x: f64) -> Interval {
        Interval::new(x, x)
    }
    #[inline]
    pub fn is_point(&self) -> bool {
        self.lo == self.hi
    }
    /// The entire line: also the mark of a possibly undefined value (see the module note).
    #[inline]
    pub fn is_entire(&self) -> bool {
        self.lo == f64::NEG_INFINITY && self.hi == f64::INFINITY
    }
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }
    /// Midpoint (a plain f64 inside the interval; not rounded in any direction).
    #[inline]
    pub fn mid(&self) -> f64 {
        if self.lo == self.hi {
            return self.lo;
        }
        let m = 0.5 * self.lo + 0.5 * self.hi;
        if m.is_finite() {
            m.clamp(self.lo, self.hi)
        } else if self.lo.is_finite() {
            self.lo
        } else if self.hi.is_finite() {
            self.hi
        } else {
            0.0
        }
    }
    /// Upper bound on the width.
    #[inline]
    pub fn width(&self) -> f64 {
        round::sub_up(self.hi, self.lo)
    }
    /// Upper bound on the radius around `mid()`.
    #[inline]
    pub fn rad(&self) -> f64 {
        let m = self.mid();
        round::sub_up(self.hi, m).max(round::sub_up(m, self.lo))
    }
    /// Largest absolute value.
    #[inline]
    pub fn mag(&self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }
    /// Smallest absolute value.
    #[inline]
    pub fn mig(&self) -> f64 {
        if self.lo <= 0.0 && self.hi >= 0.0 {
            0.0
        } else {
            self.lo.abs().min(self.hi.abs())
        }
    }
    #[inline]
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
    #[inline]
    pub fn contains_zero(&self) -> bool {
        self.lo <= 0.0 && 0.0 <= self.hi
    }
    #[inline]
    pub fn subset_of(&self, other: &Interval) -> bool {
        other.lo <= self.lo && self.hi <= other.hi
    }
    #[inline]
    pub fn hull(&self, other: &Interval) -> Interval {
        Interval::new(self.lo.min(other.lo), self.hi.max(other.hi))
    }
    #[inline]
    pub fn intersect(&self, other: &Interval) -> Option<Interval> {
        let lo = self.lo.max(other.lo);
        let hi = self.hi.min(other.hi);
        if lo <= hi {
            Some(Interval { lo, hi })
        } else {
            None
        }
    }

    /// `x²`, tight (non-negative, unlike `x*x` for intervals containing 0).
    pub fn sqr(self) -> Interval {
        let a = self.mig();
        let b = self.mag();
        if self.is_point() {
            return Interval::new(round::mul_down_tight(a, a), round::mul_up_tight(b, b));
        }
        Interval::new(round::mul_down(a, a), round::mul_up(b, b))
    }

    /// Integer power, tight for even powers.
    pub fn powi(self, k: i32) -> Interval {
        if k == 0 {
            return Interval::ONE;
        }
        if k < 0 {
            return Interval::ONE / self.powi(-k);
        }
        if k == 1 {
            return self;
        }
        if k == 2 {
            return self.sqr();
        }
        if self.is_point() && self.lo.is_finite() {
            // A point stays a point while every product is exact (e.g. 0.25³).
            let x = self.lo;
            let (a, neg) = (x.abs(), x < 0.0 && k % 2 == 1);
            let (mut lo, mut hi) = (1.0f64, 1.0f64);
            for _ in 0..k {
                lo = round::mul_down_tight(lo, a);
                hi = round::mul_up_tight(hi, a);
            }
            let lo = lo.max(0.0);
            return if neg {
                Interval::new(-hi, -lo)
            } else {
                Interval::new(lo, hi)
            };
        }
        if k % 2 == 0 {
            let lo = pow_down(self.mig(), k as u32);
            let hi = pow_up(self.mag(), k as u32);
            Interval::new(lo, hi)
        } else {
            // Odd powers are monotone increasing.
            let lo = if self.lo >= 0.0 {
                pow_down(self.lo, k as u32)
            } else {
                -pow_up(-self.lo, k as u32)
            };
            let hi = if self.hi >= 0.0 {
                pow_up(self.hi, k as u32)
            } else {
                -pow_down(-self.hi, k as u32)
            };
            Interval::new(lo, hi)
        }
    }

    /// `x^y` for real `y`, defined as `exp(y·ln x)` on `x > 0` (and `0^y = 0` for `y > 0`).
    /// A box that reaches outside the domain gives the entire line: claims never rest on points
    /// where the expression is undefined.
    pub fn powf(self, y: Interval) -> Interval {
        if y.is_point() && y.lo == y.lo.trunc() && y.lo.abs() < 1e9 {
            return self.powi(y.lo as i32);
        }
        // Strict domain: a box reaching outside x >= 0 (x > 0 for y <= 0) gives the entire line.
        if self.lo < 0.0 || (self.lo == 0.0 && y.lo <= 0.0) {
            return Interval::ENTIRE;
        }
        if self.lo == 0.0 {
            // x^y -> 0 as x -> 0+ for positive y.
            let pos = Interval::new(f64::MIN_POSITIVE, self.hi);
            let r = (y * pos.ln()).exp();
            return Interval::new(0.0, r.hi);
        }
        let x = Interval::new(self.lo.max(0.0), self.hi);
        (y * x.ln()).exp()
    }

    /// Square root; a box reaching below 0 (outside the domain) gives the entire line.
    pub fn sqrt(self) -> Interval {
        if self.lo < 0.0 {
            return Interval::ENTIRE;
        }
        Interval::new(round::sqrt_down(self.lo.max(0.0)), round::sqrt_up(self.hi))
    }

    pub fn exp(self) -> Interval {
        if self.is_point() && self.lo == 0.0 {
            return Interval::ONE;
        }
        let lo = round::down_n(self.lo.exp(), LIBM_ULPS).max(0.0);
        let hi = round::up_n(self.hi.exp(), LIBM_ULPS);
        Interval::new(lo, hi)
    }

    /// Natural logarithm; a box reaching 0 or below (outside the domain) gives the entire line.
    pub fn ln(self) -> Interval {
        if self.lo <= 0.0 {
            return Interval::ENTIRE;
        }
        if self.is_point() && self.lo == 1.0 {
            return Interval::ZERO;
        }
        let lo = round::down_n(self.lo.ln(), LIBM_ULPS);
        Interval::new(lo, round::up_n(self.hi.ln(), LIBM_ULPS))
    }

    pub fn tanh(self) -> Interval {
        if self.is_point() && self.lo == 0.0 {
            return Interval::ZERO;
        }
        let lo = round::down_n(self.lo.tanh(), LIBM_ULPS).max(-1.0);
        let hi = round::up_n(self.hi.tanh(), LIBM_ULPS).min(1.0);
        Interval::new(lo, hi)
    }

    pub fn sin(self) -> Interval {
        if self.is_point() && self.lo == 0.0 {
            return Interval::ZERO;
        }
        // sin(x) = cos(x - pi/2); shift with outward rounding (pi/2 itself is inexact, so the
        // shift is widened by an extra ulp of the argument scale).
        let shifted = self - Interval::new(round::down(FRAC_PI_2), round::up(FRAC_PI_2));
        shifted.cos()
    }

    pub fn cos(self) -> Interval {
        if !self.is_finite() || self.width() >= 2.0 * PI {
            return Interval::new(-1.0, 1.0);
        }
        if self.is_point() && self.lo == 0.0 {
            return Interval::ONE;
        }
        let lo_c = self.lo.cos();
        let hi_c = self.hi.cos();
        let mut lo = lo_c.min(hi_c);
        let mut hi = lo_c.max(hi_c);
        // Extrema of cos at k*pi: include +1 at even k, -1 at odd k inside the interval. The
        // candidate k's are found with margins so rounding in the division cannot skip one.
        let k_lo = ((self.lo / PI) - 1e-9).floor() as i64 - 1;
        let k_hi = ((self.hi / PI) + 1e-9).ceil() as i64 + 1;
        for k in k_lo..=k_hi {
            let kp = Interval::point(k as f64) * Interval::new(round::down(PI), round::up(PI));
            // If k*pi possibly lies within [lo, hi], include the extremum.
            if kp.hi >= self.lo && kp.lo <= self.hi {
                if k.rem_euclid(2) == 0 {
                    hi = 1.0;
                } else {
                    lo = -1.0;
                }
            }
        }
        Interval::new(
            round::down_n(lo, LIBM_ULPS).max(-1.0),
            round::up_n(hi, LIBM_ULPS).min(1.0),
        )
    }

    /// `tan` on an interval that does not contain a pole; otherwise the entire line.
    pub fn tan(self) -> Interval {
        if self.is_point() && self.lo == 0.0 {
            return Interval::ZERO;
        }
        if !self.is_finite() || self.width() >= PI {
            return Interval::ENTIRE;
        }
        // Poles at pi/2 + k*pi; check with a margin.
        let k_lo = ((self.lo - FRAC_PI_2) / PI - 1e-9).floor() as i64 - 1;
        let k_hi = ((self.hi - FRAC_PI_2) / PI + 1e-9).ceil() as i64 + 1;
        for k in k_lo..=k_hi {
            let pole = Interval::new(round::down(FRAC_PI_2), round::up(FRAC_PI_2))
                + Interval::point(k as f64) * Interval::new(round::down(PI), round::up(PI));
            if pole.hi >= self.lo && pole.lo <= self.hi {
                return Interval::ENTIRE;
            }
        }
        Interval::new(
            round::down_n(self.lo.tan(), LIBM_ULPS),
            round::up_n(self.hi.tan(), LIBM_ULPS),
        )
    }

    pub fn abs(self) -> Interval {
        Interval::new(self.mig(), self.mag())
    }

    pub fn min(self, o: Interval) -> Interval {
        Interval::new(self.lo.min(o.lo), self.hi.min(o.hi))
    }

    pub fn max(self, o: Interval) -> Interval {
        Interval::new(self.lo.max(o.lo), self.hi.max(o.hi))
    }

    /// `max(x, 0)`.
    pub fn relu(self) -> Interval {
        Interval::new(self.lo.max(0.0), self.hi.max(0.0))
    }
}

/// Lower bound on `x^k` for `x >= 0` (repeated rounded multiplication).
fn pow_down(x: f64, k: u32) -> f64 {
    let mut r = 1.0;
    for _ in 0..k {
        r = round::mul_down(r, x);
    }
    r.max(0.0)
}

/// Upper bound on `x^k` for `x >= 0`.
fn pow_up(x: f64, k: u32) -> f64 {
    let mut r = 1.0;
    for _ in 0..k {
        r = round::mul_up(r, x);
    }
    r
}

impl Add for Interval {
    type Output = Interval;
    #[inline]
    fn add(self, o: Interval) -> Interval {
        Interval::new(round::add_down(self.lo, o.lo), round::add_up(self.hi, o.hi))
    }
}

impl Sub for Interval {
    type Output = Interval;
    #[inline]
    fn sub(self, o: Interval) -> Interval {
        Interval::new(round::sub_down(self.lo, o.hi), round::sub_up(self.hi, o.lo))
    }
}

impl Neg for Interval {
    type Output = Interval;
    #[inline]
    fn neg(self) -> Interval {
        Interval {
            lo: -self.hi,
            hi: -self.lo,
        }
    }
}

impl Interval {
    /// `c · self` for a real `c` (two rounded products instead of four).
    #[inline]
    fn scale(self, c: f64) -> Interval {
        if c == 0.0 {
            // 0 · x = 0 for every real x in the interval (ends may be infinite).
            return Interval::ZERO;
        }
        if self.is_point() {
            // Point times point: exact products stay points (TwoProduct).
            let x = self.lo;
            return Interval::new(round::mul_down_tight(c, x), round::mul_up_tight(c, x));
        }
        if c > 0.0 {
            Interval::new(round::mul_down(c, self.lo), round::mul_up(c, self.hi))
        } else {
            Interval::new(round::mul_down(c, self.hi), round::mul_up(c, self.lo))
        }
    }
}

impl Mul for Interval {
    type Output = Interval;
    #[inline]
    fn mul(self, o: Interval) -> Interval {
        if self.is_point() {
            return o.scale(self.lo);
        }
        if o.is_point() {
            return self.scale(o.lo);
        }
        // 0 * inf is treated as 0 (the products of finite reals inside the operands).
        let m = |a: f64, b: f64, up: bool| -> f64 {
            if a == 0.0 || b == 0.0 {
                0.0
            } else if up {
                round::mul_up(a, b)
            } else {
                round::mul_down(a, b)
            }
        };
        let (a, b, c, d) = (self.lo, self.hi, o.lo, o.hi);
        // Sign cases: two products where the signs are known, four only when both straddle 0.
        let (lo, hi) = if a >= 0.0 {
            if c >= 0.0 {
                (m(a, c, false), m(b, d, true))
            } else if d <= 0.0 {
                (m(b, c, false), m(a, d, true))
            } else {
                (m(b, c, false), m(b, d, true))
            }
        } else if b <= 0.0 {
            if c >= 0.0 {
                (m(a, d, false), m(b, c, true))
            } else if d <= 0.0 {
                (m(b, d, false), m(a, c, true))
            } else {
                (m(a, d, false), m(a, c, true))
            }
        } else if c >= 0.0 {
            (m(a, d, false), m(b, d, true))
        } else if d <= 0.0 {
            (m(b, c, false), m(a, c, true))
        } else {
            (
                m(a, d, false).min(m(b, c, false)),
                m(a, c, true).max(m(b, d, true)),
            )
        };
        Interval::new(lo, hi)
    }
}

impl Div for Interval {
    type Output = Interval;
    /// Division; a divisor containing 0 gives the entire line (the hull of the two-piece
    /// extended result), except `0 / y` which is exactly 0.
    #[inline]
    fn div(self, o: Interval) -> Interval {
        if self.is_point() && self.lo == 0.0 && !(o.is_point() && o.lo == 0.0) {
            return Interval::ZERO;
        }
        if o.contains_zero() {
            return Interval::ENTIRE;
        }
        let d = |a: f64, b: f64, up: bool| -> f64 {
            if up {
                round::div_up(a, b)
            } else {
                round::div_down(a, b)
            }
        };
        let lo = d(self.lo, o.lo, false)
            .min(d(self.lo, o.hi, false))
            .min(d(self.hi, o.lo, false))
            .min(d(self.hi, o.hi, false));
        let hi = d(self.lo, o.lo, true)
            .max(d(self.lo, o.hi, true))
            .max(d(self.hi, o.lo, true))
            .max(d(self.hi, o.hi, true));
        Interval::new(lo, hi)
    }
}

macro_rules! scalar_ops {
    ($($tr:ident $f:ident),*) => {$(
        impl $tr<f64> for Interval {
            type Output = Interval;
            #[inline]
            fn $f(self, o: f64) -> Interval {
                self.$f(Interval::point(o))
            }
        }
        impl $tr<Interval> for f64 {
            type Output = Interval;
            #[inline]
            fn $f(self, o: Interval) -> Interval {
                Interval::point(self).$f(o)
            }
        }
    )*};
}
scalar_ops!(Add add, Sub sub, Mul mul, Div div);

/// A box: one interval per coordinate.
pub type IBox = Vec<Interval>;

/// Volume of a box, rounded down (a sound lower bound).
pub fn volume_down(b: &[Interval]) -> f64 {
    b.iter().fold(1.0, |v, i| {
        round::mul_down(v, round::sub_down(i.hi, i.lo).max(0.0))
    })
}

/// Volume of a box, rounded up.
pub fn volume_up(b: &[Interval]) -> f64 {
    b.iter().fold(1.0, |v, i| round::mul_up(v, i.width()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_point_products_stay_points_and_inexact_ones_enclose() {
        // 0.25³ = 0.015625 and 0.1·0 = 0 are exact: points stay points.
        assert_eq!(Interval::point(0.25).powi(3), Interval::point(0.015625));
        assert_eq!(Interval::point(-0.5).powi(3), Interval::point(-0.125));
        assert_eq!(Interval::point(0.25).sqr(), Interval::point(0.0625));
        assert_eq!(Interval::point(0.1) * Interval::point(0.0), Interval::ZERO);
        assert_eq!(
            Interval::point(3.0) * Interval::point(-0.5),
            Interval::point(-1.5)
        );
        // Inexact products are widened to the side of the exact value (checked by FMA: the
        // sign of a·b − end is exact).
        let mut seed = 0x9e3779b97f4a7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 8.0 - 4.0
        };
        for _ in 0..10_000 {
            let (a, b) = (next(), next());
            let r = Interval::point(a) * Interval::point(b);
            assert!(a.mul_add(b, -r.lo) >= 0.0 && a.mul_add(b, -r.hi) <= 0.0);
            assert!(r.hi == r.lo || r.hi == r.lo.next_up() || r.hi == r.lo.next_up().next_up());
            let p = Interval::point(a).powi(3);
            let exact = a * a * a;
            assert!(p.lo <= exact && exact <= p.hi);
        }
        // Tiny products near underflow are widened (the error term is not trusted there).
        let t = Interval::point(1e-160) * Interval::point(1e-160);
        assert!(t.lo < t.hi);
    }

    #[test]
    fn sqr_is_tighter_than_mul() {
        let x = Interval::new(-1.0, 2.0);
        assert_eq!(x.sqr().lo, 0.0);
        assert!((x * x).lo < 0.0);
        assert!(x.sqr().hi >= 4.0);
    }

    #[test]
    fn division_by_zero_containing_is_entire() {
        let r = Interval::new(1.0, 2.0) / Interval::new(-1.0, 1.0);
        assert_eq!(r, Interval::ENTIRE);
        assert_eq!(Interval::ZERO / Interval::new(-1.0, 1.0), Interval::ZERO);
    }

    #[test]
    fn cos_covers_extrema() {
        let r = Interval::new(-0.1, 0.1).cos();
        assert_eq!(r.hi, 1.0);
        let r = Interval::new(3.0, 3.3).cos();
        assert_eq!(r.lo, -1.0);
        let r = Interval::new(1.0, 1.2).sin();
        assert!(r.contains(1.0f64.sin()) && r.contains(1.2f64.sin()));
        assert!(r.hi < 1.0);
    }

    #[test]
    fn odd_zero_point_is_exact() {
        assert_eq!(Interval::ZERO.sin(), Interval::ZERO);
        assert_eq!(Interval::ZERO.tanh(), Interval::ZERO);
        assert_eq!(Interval::ZERO.exp(), Interval::ONE);
    }

    #[test]
    fn log_and_sqrt_near_zero() {
        assert_eq!(Interval::new(0.0, 1.0).ln(), Interval::ENTIRE);
        let l = Interval::new(1e-300, 1.0).ln();
        assert!(l.lo <= (1e-300f64).ln() && l.hi >= 0.0);
        assert_eq!(Interval::new(-1e-300, 4.0).sqrt(), Interval::ENTIRE);
        let s = Interval::new(0.0, 4.0).sqrt();
        assert_eq!(s.lo, 0.0);
        assert!(s.hi >= 2.0);
        // Exact sums are not widened: 0 + 0 stays 0, so sqrt(x^2 + y^2) stays defined.
        let z = Interval::new(-1.0, 1.0).sqr() + Interval::new(-2.0, 2.0).sqr();
        assert_eq!(z.lo, 0.0);
        assert!(z.sqrt().hi >= 5f64.sqrt());
    }

    #[test]
    fn product_sign_cases_match_the_four_corner_rule() {
        let vals = [
            -3.0,
            -1.5,
            -0.0,
            0.0,
            0.5,
            2.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for &a in &vals {
            for &b in &vals {
                for &c in &vals {
                    for &d in &vals {
                        if a > b || c > d {
                            continue;
                        }
                        let x = Interval::new(a, b);
                        let y = Interval::new(c, d);
                        let r = x * y;
                        for p in [a, b, 0.5 * (a + b)] {
                            for q in [c, d, 0.5 * (c + d)] {
                                if !(p.is_finite() && q.is_finite())
                                    || p < a
                                    || p > b
                                    || q < c
                                    || q > d
                                {
                                    continue;
                                }
                                assert!(
                                    r.contains(p * q),
                                    "{x:?} * {y:?} = {r:?} misses {p} * {q}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn huge_powers_do_not_wrap() {
        let r = Interval::new(-10.0, 10.0).powi(400);
        assert_eq!(r.lo, 0.0);
        assert_eq!(r.hi, f64::INFINITY);
        let r = Interval::new(-2.0, -1.0).powi(3);
        assert!(r.lo <= -8.0 && r.hi >= -1.0);
    }
}
