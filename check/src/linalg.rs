//! Small dense interval linear algebra for the theorem's matrix claims: interval Cholesky (a
//! proof of positive definiteness), upper bounds on the diagonal of `P⁻¹`, Frobenius norms
//! rounded up. Matrices are row-major `Vec<I>` of size n×n. Guarantees: `cholesky` returns `Some`
//! only if every symmetric real matrix whose lower-triangle entries lie in the given intervals is
//! positive definite; the returned factor encloses the exact Cholesky factor of each of them.

use crate::interval::rnd::{add_up, mul_up, sqrt_up};
use crate::interval::I;

/// Interval Cholesky `A = L Lᵀ` using the lower triangle of `a`; `None` if a pivot is not
/// provably positive.
pub fn cholesky(a: &[I], n: usize) -> Option<Vec<I>> {
    let mut l = vec![I::ZERO; n * n];
    for j in 0..n {
        let mut s = a[j * n + j];
        for k in 0..j {
            s = s - l[j * n + k].sqr();
        }
        if !(s.lo > 0.0) || !s.is_finite() {
            return None;
        }
        let d = s.sqrt();
        if !(d.lo > 0.0) {
            return None;
        }
        l[j * n + j] = d;
        for i in j + 1..n {
            let mut t = a[i * n + j];
            for k in 0..j {
                t = t - l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = t / d;
        }
    }
    Some(l)
}

/// Lower bound on the volume of `{e : eᵀPe ≤ c}` = `V_n c^{n/2} / sqrt(det P)`, from an
/// enclosing Cholesky factor `L` of `P` (`det P = Π L_ii²`) and `V_n = π^{n/2}/Γ(n/2+1)` by the
/// recursion `V_n = V_{n−2}·2π/n` (with `π` enclosed from below).
pub fn ellipsoid_volume_lower(l: &[I], n: usize, c: f64) -> f64 {
    let pi_lo = std::f64::consts::PI; // the f64 nearest π is below π
    let mut v = if n.is_multiple_of(2) {
        I::point(1.0)
    } else {
        I::point(2.0)
    };
    let mut k = if n.is_multiple_of(2) { 2 } else { 3 };
    while k <= n {
        v = v * I::point(2.0 * pi_lo) / I::point(k as f64);
        k += 2;
    }
    let sqrt_det = (0..n).fold(I::point(1.0), |d, i| d * l[i * n + i]);
    let cn = (0..n).fold(I::point(1.0), |a, _| a * I::point(c).sqrt());
    let r = v * cn / sqrt_det;
    if r.lo.is_finite() {
        r.lo.max(0.0)
    } else {
        0.0
    }
}

/// Upper bounds on `(A⁻¹)_ii = ‖L⁻¹ e_i‖²` from an enclosing Cholesky factor.
pub fn inv_diag_upper(l: &[I], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n];
    let mut y = vec![I::ZERO; n];
    for (i, o) in out.iter_mut().enumerate() {
        for v in y.iter_mut() {
            *v = I::ZERO;
        }
        for k in i..n {
            let mut t = if k == i { I::ONE } else { I::ZERO };
            for j in i..k {
                t = t - l[k * n + j] * y[j];
            }
            y[k] = t / l[k * n + k];
        }
        let mut s = 0.0;
        for v in &y[i..] {
            let m = v.mag();
            s = add_up(s, mul_up(m, m));
        }
        *o = s;
    }
    out
}

/// Upper bound on the Frobenius norm of every matrix in the interval matrix.
pub fn frobenius_upper(a: &[I]) -> f64 {
    let mut s = 0.0;
    for v in a {
        let m = v.mag();
        s = add_up(s, mul_up(m, m));
    }
    sqrt_up(s)
}

/// Interval product of `p×q` and `q×r` matrices.
pub fn matmul(a: &[I], b: &[I], p: usize, q: usize, r: usize) -> Vec<I> {
    let mut c = vec![I::ZERO; p * r];
    for i in 0..p {
        for j in 0..r {
            let mut s = I::ZERO;
            for k in 0..q {
                s = s + a[i * q + k] * b[k * r + j];
            }
            c[i * r + j] = s;
        }
    }
    c
}

/// Transpose of a `p×q` matrix.
pub fn transpose(a: &[I], p: usize, q: usize) -> Vec<I> {
    let mut t = vec![I::ZERO; p * q];
    for i in 0..p {
        for j in 0..q {
            t[j * p + i] = a[i * q + j];
        }
    }
    t
}

/// Entrywise upper bounds on `|L⁻¹|` for an enclosing lower-triangular factor `L` (interval
/// forward substitution on the unit vectors), row-major.
pub fn inv_lower_mag(l: &[I], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    let mut y = vec![I::ZERO; n];
    for j in 0..n {
        for v in y.iter_mut() {
            *v = I::ZERO;
        }
        for k in j..n {
            let mut t = if k == j { I::ONE } else { I::ZERO };
            for i in j..k {
                t = t - l[k * n + i] * y[i];
            }
            y[k] = t / l[k * n + k];
        }
        for k in j..n {
            out[k * n + j] = y[k].mag();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[f64]) -> Vec<I> {
        v.iter().map(|&x| I::point(x)).collect()
    }

    #[test]
    fn ellipsoid_volume_is_a_tight_lower_bound() {
        use std::f64::consts::PI;
        // diag(4, 1), c = 2: semi-axes sqrt(2)/2 and sqrt(2), area π.
        let l = cholesky(&pts(&[4.0, 0.0, 0.0, 1.0]), 2).unwrap();
        let v = ellipsoid_volume_lower(&l, 2, 2.0);
        assert!(v <= PI && v > PI * (1.0 - 1e-12), "{v}");
        // I/4 in 3-D at c = 1: a ball of radius 2.
        let l = cholesky(&pts(&[0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.25]), 3).unwrap();
        let exact = 4.0 / 3.0 * PI * 8.0;
        let v = ellipsoid_volume_lower(&l, 3, 1.0);
        assert!(v <= exact && v > exact * (1.0 - 1e-12), "{v} vs {exact}");
    }

    #[test]
    fn cholesky_accepts_pd_rejects_indefinite() {
        let p = pts(&[4.0, 1.0, 1.0, 3.0]);
        let l = cholesky(&p, 2).expect("pd");
        assert!(l[0].contains(2.0));
        let inv = inv_diag_upper(&l, 2);
        // P⁻¹ = [3, -1; -1, 4]/11
        assert!(inv[0] >= 3.0 / 11.0 && inv[0] < 3.0 / 11.0 + 1e-12);
        assert!(inv[1] >= 4.0 / 11.0 && inv[1] < 4.0 / 11.0 + 1e-12);
        assert!(cholesky(&pts(&[1.0, 2.0, 2.0, 1.0]), 2).is_none());
        assert!(cholesky(&pts(&[1.0, 1.0, 1.0, 1.0]), 2).is_none());
        assert!(cholesky(&pts(&[0.0]), 1).is_none());
    }

    #[test]
    fn frobenius() {
        let f = frobenius_upper(&pts(&[3.0, 4.0]));
        assert!((5.0..5.0 + 1e-14).contains(&f));
    }
}
