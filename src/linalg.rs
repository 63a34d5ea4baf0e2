//! Sound small dense interval linear algebra: interval Cholesky (positive definiteness), upper
//! bounds on `(P⁻¹)_ii` and on `vᵀP⁻¹v`, Frobenius norms, products. Guarantee: every
//! `Some`/`true` answer holds for the exact real matrices (outward-rounded arithmetic throughout);
//! `None`/`false` means "not shown".
// Index loops mirror the matrix formulas.
#![allow(clippy::needless_range_loop)]

use crate::interval::{round, Interval};

/// Interval matrix, row-major `Vec` of rows.
pub type IMat = Vec<Vec<Interval>>;

pub fn to_imat(p: &[Vec<f64>]) -> IMat {
    p.iter()
        .map(|r| r.iter().map(|&v| Interval::point(v)).collect())
        .collect()
}

/// Interval Cholesky `A = L Lᵀ` of a symmetric interval matrix (only the lower triangle is
/// read). Returns the interval factor if every pivot is provably positive: then every symmetric
/// matrix inside `A` is positive definite.
pub fn interval_cholesky(a: &IMat) -> Option<IMat> {
    let n = a.len();
    let mut l = vec![vec![Interval::ZERO; n]; n];
    for j in 0..n {
        let mut s = a[j][j];
        for k in 0..j {
            s = s - l[j][k].sqr();
        }
        if !(s.lo > 0.0) || !s.is_finite() {
            return None;
        }
        let d = s.sqrt();
        l[j][j] = d;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s = s - l[i][k] * l[j][k];
            }
            l[i][j] = s / d;
            if !l[i][j].is_finite() {
                return None;
            }
        }
    }
    Some(l)
}

/// Whether `P` (point matrix) is bitwise symmetric and passes interval Cholesky.
pub fn is_spd(p: &[Vec<f64>]) -> bool {
    let n = p.len();
    let sym = (0..n).all(|i| p[i].len() == n && (0..n).all(|j| p[i][j] == p[j][i]));
    sym && p.iter().flatten().all(|v| v.is_finite()) && interval_cholesky(&to_imat(p)).is_some()
}

/// Symmetrize bitwise: `P_ij = P_ji = 0.5*(P_ij + P_ji)` (the same f64 operation for both).
pub fn symmetrize(p: &mut [Vec<f64>]) {
    let n = p.len();
    for i in 0..n {
        for j in i + 1..n {
            let v = 0.5 * (p[i][j] + p[j][i]);
            p[i][j] = v;
            p[j][i] = v;
        }
    }
}

/// Upper bounds on `(P⁻¹)_ii` for all `i`: with `P = LLᵀ` (interval Cholesky),
/// `(P⁻¹)_ii = |L⁻¹ e_i|²`, and `L⁻¹ e_i` is enclosed by interval forward substitution.
pub fn pinv_diag_up(p: &[Vec<f64>]) -> Option<Vec<f64>> {
    let l = interval_cholesky(&to_imat(p))?;
    let n = p.len();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut y = vec![Interval::ZERO; n];
        for r in 0..n {
            let mut s = if r == i {
                Interval::ONE
            } else {
                Interval::ZERO
            };
            for k in 0..r {
                s = s - l[r][k] * y[k];
            }
            y[r] = s / l[r][r];
        }
        let mut sum = Interval::ZERO;
        for v in &y {
            sum = sum + v.sqr();
        }
        if !sum.is_finite() {
            return None;
        }
        out.push(sum.hi);
    }
    Some(out)
}

/// Upper bound on `vᵀP⁻¹v` for a point vector `v`: with `P = LLᵀ`, `vᵀP⁻¹v = |L⁻¹v|²`
/// (interval forward substitution). `None` if `P` fails interval Cholesky.
pub fn inv_quad_form_up(p: &[Vec<f64>], v: &[f64]) -> Option<f64> {
    let l = interval_cholesky(&to_imat(p))?;
    let n = p.len();
    let mut y = vec![Interval::ZERO; n];
    for r in 0..n {
        let mut s = Interval::point(v[r]);
        for k in 0..r {
            s = s - l[r][k] * y[k];
        }
        y[r] = s / l[r][r];
    }
    let sum = y.iter().fold(Interval::ZERO, |a, v| a + v.sqr());
    sum.is_finite().then_some(sum.hi)
}

/// Upper bound on the Frobenius norm of an interval matrix (largest magnitudes).
pub fn frobenius_up(a: &IMat) -> f64 {
    let mut s = 0.0;
    for v in a.iter().flatten() {
        let m = v.mag();
        s = round::add_up(s, round::mul_up(m, m));
    }
    round::sqrt_up(s)
}

/// Interval matrix product.
pub fn imat_mul(a: &IMat, b: &IMat) -> IMat {
    let n = a.len();
    let k = b.len();
    let m = if k == 0 { 0 } else { b[0].len() };
    let mut c = vec![vec![Interval::ZERO; m]; n];
    for i in 0..n {
        for j in 0..m {
            let mut s = Interval::ZERO;
            for l in 0..k {
                s = s + a[i][l] * b[l][j];
            }
            c[i][j] = s;
        }
    }
    c
}

pub fn imat_transpose(a: &IMat) -> IMat {
    if a.is_empty() {
        return Vec::new();
    }
    (0..a[0].len())
        .map(|j| a.iter().map(|r| r[j]).collect())
        .collect()
}

/// `a·x` for a point `a` (the same result as `Interval::point(a) * x`, with two products
/// instead of four).
#[inline]
pub fn scale(a: f64, x: Interval) -> Interval {
    if a == 0.0 {
        Interval::ZERO
    } else if x.is_point() {
        Interval::new(round::mul_down_tight(a, x.lo), round::mul_up_tight(a, x.lo))
    } else if a > 0.0 {
        Interval::new(round::mul_down(a, x.lo), round::mul_up(a, x.hi))
    } else {
        Interval::new(round::mul_down(a, x.hi), round::mul_up(a, x.lo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_matches_interval_product() {
        for a in [0.0, 0.3, -1.7, 1e-300, -2.5e10] {
            for x in [
                Interval::new(-1.0, 2.0),
                Interval::new(0.1, 0.3),
                Interval::new(-5.0, -0.25),
                Interval::ZERO,
            ] {
                assert_eq!(scale(a, x), Interval::point(a) * x, "{a} * {x:?}");
            }
        }
    }

    #[test]
    fn cholesky_detects_definiteness() {
        assert!(is_spd(&[vec![2.0, 1.0], vec![1.0, 2.0]]));
        assert!(!is_spd(&[vec![1.0, 2.0], vec![2.0, 1.0]]));
        // Singular: not provably positive definite.
        assert!(!is_spd(&[vec![1.0, 1.0], vec![1.0, 1.0]]));
        // Not bitwise symmetric.
        assert!(!is_spd(&[vec![2.0, 1.0], vec![1.0 + 1e-16 * 2.0, 2.0]]));
    }

    #[test]
    fn pinv_diag_encloses_inverse() {
        let p = vec![
            vec![2.0, 0.5, 0.1],
            vec![0.5, 1.0, 0.2],
            vec![0.1, 0.2, 3.0],
        ];
        let m = nalgebra::DMatrix::from_fn(3, 3, |i, j| p[i][j]);
        let inv = m.try_inverse().unwrap();
        let d = pinv_diag_up(&p).unwrap();
        for i in 0..3 {
            assert!(d[i] >= inv[(i, i)]);
            assert!(d[i] <= inv[(i, i)] * (1.0 + 1e-12));
        }
    }

    #[test]
    fn inverse_quadratic_form_encloses() {
        let p = vec![vec![2.0, 0.5], vec![0.5, 1.0]];
        let m = nalgebra::DMatrix::from_fn(2, 2, |i, j| p[i][j]);
        let inv = m.try_inverse().unwrap();
        let v = [0.3, -1.7];
        let exact = v[0] * (inv[(0, 0)] * v[0] + inv[(0, 1)] * v[1])
            + v[1] * (inv[(1, 0)] * v[0] + inv[(1, 1)] * v[1]);
        let up = inv_quad_form_up(&p, &v).unwrap();
        assert!(
            up >= exact && up <= exact * (1.0 + 1e-12),
            "{up} vs {exact}"
        );
    }
}

/// Entrywise upper bounds on `|L⁻¹|` for an enclosing lower-triangular factor `L` (interval
/// forward substitution on the unit vectors).
pub fn inv_lower_mag(l: &IMat) -> Vec<Vec<f64>> {
    let n = l.len();
    let mut out = vec![vec![0.0; n]; n];
    for j in 0..n {
        let mut y = vec![Interval::ZERO; n];
        for k in j..n {
            let mut t = if k == j {
                Interval::ONE
            } else {
                Interval::ZERO
            };
            for i in j..k {
                t = t - l[k][i] * y[i];
            }
            y[k] = t / l[k][k];
        }
        for k in j..n {
            out[k][j] = y[k].mag();
        }
    }
    out
}
