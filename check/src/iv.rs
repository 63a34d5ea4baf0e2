//! The checker's own outward-rounded interval arithmetic (independent of the tool's): every
//! result encloses the exact real result for all arguments in the operand intervals. Basic
//! operations are rounded to nearest and then widened one ulp outward; libm results four ulps.
//! Anything undefined or out of domain yields the whole line.

use std::f64::consts::PI;

/// `[lo, hi]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct I {
    pub lo: f64,
    pub hi: f64,
}

pub const WHOLE: I = I {
    lo: f64::NEG_INFINITY,
    hi: f64::INFINITY,
};

fn dn(x: f64) -> f64 {
    if x.is_nan() {
        f64::NEG_INFINITY
    } else if x == 0.0 {
        // next_down(0) is a negative subnormal: keep the widening but never cross into NaN.
        -f64::from_bits(1)
    } else {
        x.next_down()
    }
}

fn up(x: f64) -> f64 {
    if x.is_nan() {
        f64::INFINITY
    } else if x == 0.0 {
        f64::from_bits(1)
    } else {
        x.next_up()
    }
}

fn dn4(mut x: f64) -> f64 {
    for _ in 0..4 {
        x = dn(x);
    }
    x
}

fn up4(mut x: f64) -> f64 {
    for _ in 0..4 {
        x = up(x);
    }
    x
}

pub fn mk(lo: f64, hi: f64) -> I {
    if lo.is_nan() || hi.is_nan() || lo > hi {
        WHOLE
    } else {
        I { lo, hi }
    }
}

pub fn pt(x: f64) -> I {
    mk(x, x)
}

impl I {
    pub fn has(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
    pub fn within(&self, o: &I) -> bool {
        o.lo <= self.lo && self.hi <= o.hi
    }
    pub fn is_pt(&self) -> bool {
        self.lo == self.hi
    }
}

/// Exact inputs give exact results where the operation is exact: `0 + x`, `x * 0`, `x * 1`.
pub fn add(a: I, b: I) -> I {
    if a.is_pt() && a.lo == 0.0 {
        return b;
    }
    if b.is_pt() && b.lo == 0.0 {
        return a;
    }
    mk(dn(a.lo + b.lo), up(a.hi + b.hi))
}

pub fn neg(a: I) -> I {
    I {
        lo: -a.hi,
        hi: -a.lo,
    }
}

pub fn sub(a: I, b: I) -> I {
    add(a, neg(b))
}

fn prod(x: f64, y: f64) -> f64 {
    if x == 0.0 || y == 0.0 {
        0.0
    } else {
        x * y
    }
}

pub fn mul(a: I, b: I) -> I {
    if (a.is_pt() && a.lo == 0.0) || (b.is_pt() && b.lo == 0.0) {
        return pt(0.0);
    }
    if a.is_pt() && a.lo == 1.0 {
        return b;
    }
    if b.is_pt() && b.lo == 1.0 {
        return a;
    }
    let c = [
        prod(a.lo, b.lo),
        prod(a.lo, b.hi),
        prod(a.hi, b.lo),
        prod(a.hi, b.hi),
    ];
    let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    mk(dn(lo), up(hi))
}

pub fn div(a: I, b: I) -> I {
    if b.lo <= 0.0 && b.hi >= 0.0 {
        return WHOLE;
    }
    if a.is_pt() && a.lo == 0.0 {
        return pt(0.0);
    }
    let c = [a.lo / b.lo, a.lo / b.hi, a.hi / b.lo, a.hi / b.hi];
    let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    mk(dn(lo), up(hi))
}

/// `x²` (non-negative, tight).
pub fn sq(a: I) -> I {
    let (m, g) = if a.lo >= 0.0 {
        (a.lo, a.hi)
    } else if a.hi <= 0.0 {
        (-a.hi, -a.lo)
    } else {
        (0.0, a.lo.abs().max(a.hi))
    };
    mk(dn(m * m).max(0.0), up(g * g))
}

/// Integer power by repeated multiplication of magnitudes (tight for even powers).
pub fn powi(a: I, k: i32) -> I {
    if k == 0 {
        return pt(1.0);
    }
    if k < 0 {
        return div(pt(1.0), powi(a, -k));
    }
    if k % 2 == 0 {
        let s = sq(a);
        let mut r = pt(1.0);
        for _ in 0..k / 2 {
            r = mul(r, s);
        }
        mk(r.lo.max(0.0), r.hi)
    } else {
        // Odd: monotone; compute the ends separately.
        let end = |x: f64, lower: bool| -> f64 {
            let mut v = pt(x);
            for _ in 1..k {
                v = mul(v, pt(x));
            }
            if lower {
                v.lo
            } else {
                v.hi
            }
        };
        mk(end(a.lo, true), end(a.hi, false))
    }
}

pub fn sqrt(a: I) -> I {
    if a.lo < 0.0 {
        return WHOLE;
    }
    mk(dn(a.lo.sqrt()).max(0.0), up(a.hi.sqrt()))
}

pub fn exp(a: I) -> I {
    if a.is_pt() && a.lo == 0.0 {
        return pt(1.0);
    }
    mk(dn4(a.lo.exp()).max(0.0), up4(a.hi.exp()))
}

pub fn ln(a: I) -> I {
    if a.lo <= 0.0 {
        return WHOLE;
    }
    if a.is_pt() && a.lo == 1.0 {
        return pt(0.0);
    }
    mk(dn4(a.lo.ln()), up4(a.hi.ln()))
}

pub fn powf(a: I, y: I) -> I {
    if y.is_pt() && y.lo.fract() == 0.0 && y.lo.abs() < 1e9 {
        return powi(a, y.lo as i32);
    }
    if a.lo < 0.0 || (a.lo == 0.0 && y.lo <= 0.0) {
        return WHOLE;
    }
    if a.lo == 0.0 {
        let r = exp(mul(
            y,
            ln(mk(f64::MIN_POSITIVE, a.hi.max(f64::MIN_POSITIVE))),
        ));
        return mk(0.0, r.hi);
    }
    exp(mul(y, ln(a)))
}

pub fn tanh(a: I) -> I {
    if a.is_pt() && a.lo == 0.0 {
        return pt(0.0);
    }
    mk(dn4(a.lo.tanh()).max(-1.0), up4(a.hi.tanh()).min(1.0))
}

/// Whether some multiple `k·π` with `k ≡ r (mod 2)` may lie in `a` (conservatively).
fn hits_multiple_of_pi(a: I, r: i64) -> bool {
    let k0 = (a.lo / PI).floor() as i64 - 2;
    let k1 = (a.hi / PI).ceil() as i64 + 2;
    (k0..=k1).any(|k| {
        k.rem_euclid(2) == r && {
            let x = mul(pt(k as f64), mk(dn(PI), up(PI)));
            x.hi >= a.lo && x.lo <= a.hi
        }
    })
}

pub fn cos(a: I) -> I {
    if a.is_pt() && a.lo == 0.0 {
        return pt(1.0);
    }
    if !(a.lo.is_finite() && a.hi.is_finite()) || a.hi - a.lo >= 6.0 {
        return mk(-1.0, 1.0);
    }
    let (p, q) = (a.lo.cos(), a.hi.cos());
    let mut lo = dn4(p.min(q));
    let mut hi = up4(p.max(q));
    if hits_multiple_of_pi(a, 0) {
        hi = 1.0;
    }
    if hits_multiple_of_pi(a, 1) {
        lo = -1.0;
    }
    mk(lo.max(-1.0), hi.min(1.0))
}

pub fn sin(a: I) -> I {
    if a.is_pt() && a.lo == 0.0 {
        return pt(0.0);
    }
    // sin(x) = cos(x − π/2), with π/2 enclosed.
    let half_pi = mk(dn(PI / 2.0), up(PI / 2.0));
    cos(sub(a, half_pi))
}

pub fn tan(a: I) -> I {
    if a.is_pt() && a.lo == 0.0 {
        return pt(0.0);
    }
    if !(a.lo.is_finite() && a.hi.is_finite()) || a.hi - a.lo >= 3.0 {
        return WHOLE;
    }
    // Poles at π/2 + kπ, i.e. where cos vanishes.
    let c = cos(a);
    if c.lo <= 0.0 && c.hi >= 0.0 {
        return WHOLE;
    }
    mk(dn4(a.lo.tan()), up4(a.hi.tan()))
}

pub fn abs(a: I) -> I {
    if a.lo >= 0.0 {
        a
    } else if a.hi <= 0.0 {
        neg(a)
    } else {
        mk(0.0, a.hi.max(-a.lo))
    }
}

pub fn min(a: I, b: I) -> I {
    mk(a.lo.min(b.lo), a.hi.min(b.hi))
}

pub fn max(a: I, b: I) -> I {
    mk(a.lo.max(b.lo), a.hi.max(b.hi))
}

pub fn hull(a: I, b: I) -> I {
    mk(a.lo.min(b.lo), a.hi.max(b.hi))
}

/// Product of box widths rounded down.
pub fn volume_lower(b: &[I]) -> f64 {
    let mut v = 1.0f64;
    for x in b {
        let w = dn(x.hi - x.lo).max(0.0);
        v = dn(v * w).max(0.0);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basic_enclosures() {
        let a = mk(-1.0, 2.0);
        assert!(sq(a).lo == 0.0 && sq(a).hi >= 4.0);
        assert_eq!(div(pt(1.0), a), WHOLE);
        assert!(cos(mk(3.0, 3.3)).lo == -1.0);
        assert!(sin(mk(1.4, 1.7)).hi == 1.0);
        assert_eq!(sin(pt(0.0)), pt(0.0));
        assert_eq!(sqrt(mk(-1e-300, 1.0)), WHOLE);
        assert_eq!(tan(mk(1.5, 1.6)), WHOLE);
        let t = tan(mk(0.1, 0.2));
        assert!(t.has(0.15f64.tan()));
    }
}
