//! Small dense interval linear algebra for the checker: interval Cholesky (a matrix that passes
//! is positive definite), upper bounds on the diagonal of the inverse, and Frobenius norms
//! rounded up.

use crate::iv::{self, I};

/// Interval Cholesky of a symmetric interval matrix: `Some(L)` proves every symmetric matrix in
/// the enclosure positive definite (every pivot's lower end is > 0).
pub fn cholesky(a: &[Vec<I>]) -> Option<Vec<Vec<I>>> {
    let n = a.len();
    let mut l = vec![vec![iv::pt(0.0); n]; n];
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d = iv::sub(d, iv::sq(l[j][k]));
        }
        if !(d.lo > 0.0) {
            return None;
        }
        let ljj = iv::sqrt(d);
        l[j][j] = ljj;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s = iv::sub(s, iv::mul(l[i][k], l[j][k]));
            }
            l[i][j] = iv::div(s, ljj);
        }
    }
    Some(l)
}

/// Upper bounds on `(P⁻¹)_ii` from the Cholesky factor: `(P⁻¹)_ii = ‖L⁻¹ e_i‖²`.
pub fn inverse_diag_upper(l: &[Vec<I>]) -> Vec<f64> {
    let n = l.len();
    (0..n)
        .map(|i| {
            // Solve L y = e_i by forward substitution.
            let mut y = vec![iv::pt(0.0); n];
            for r in 0..n {
                let mut s = iv::pt(if r == i { 1.0 } else { 0.0 });
                for k in 0..r {
                    s = iv::sub(s, iv::mul(l[r][k], y[k]));
                }
                y[r] = iv::div(s, l[r][r]);
            }
            y.iter().fold(iv::pt(0.0), |s, v| iv::add(s, iv::sq(*v))).hi
        })
        .collect()
}

/// `‖A‖_F` rounded up, for an interval matrix (each entry bounded by its magnitude).
pub fn frobenius_upper(a: &[Vec<I>]) -> f64 {
    let s = a.iter().flatten().fold(iv::pt(0.0), |s, x| {
        iv::add(s, iv::sq(iv::pt(x.lo.abs().max(x.hi.abs()))))
    });
    iv::sqrt(s).hi
}

pub fn matmul(a: &[Vec<I>], b: &[Vec<I>]) -> Vec<Vec<I>> {
    let (n, m, p) = (a.len(), b.len(), b[0].len());
    (0..n)
        .map(|i| {
            (0..p)
                .map(|j| (0..m).fold(iv::pt(0.0), |s, k| iv::add(s, iv::mul(a[i][k], b[k][j]))))
                .collect()
        })
        .collect()
}

pub fn transpose(a: &[Vec<I>]) -> Vec<Vec<I>> {
    let (n, m) = (a.len(), a[0].len());
    (0..m).map(|j| (0..n).map(|i| a[i][j]).collect()).collect()
}

pub fn to_i(a: &[Vec<f64>]) -> Vec<Vec<I>> {
    a.iter()
        .map(|r| r.iter().map(|v| iv::pt(*v)).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_decides_definiteness() {
        let p = to_i(&[vec![2.0, 0.5], vec![0.5, 1.0]]);
        let l = cholesky(&p).expect("positive definite");
        let d = inverse_diag_upper(&l);
        // P⁻¹ = [[1, -0.5], [-0.5, 2]] / 1.75
        assert!(d[0] >= 1.0 / 1.75 && d[0] < 1.0 / 1.75 + 1e-12);
        assert!(d[1] >= 2.0 / 1.75 && d[1] < 2.0 / 1.75 + 1e-12);
        assert!(cholesky(&to_i(&[vec![1.0, 2.0], vec![2.0, 1.0]])).is_none());
        assert!(frobenius_upper(&p) >= (4.0f64 + 0.25 + 0.25 + 1.0).sqrt());
    }
}
