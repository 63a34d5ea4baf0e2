//! Sound small dense linear algebra for the quadratic baseline: interval Cholesky (positive
//! definiteness), upper bounds on `(P⁻¹)_ii`, Frobenius norms, the enclosure `ν(B)` of SCHEMA.md
//! and the bounding box of an ellipsoid `E_c`. Guarantee: every `Some`/`true` answer holds for the
//! exact real matrices (outward-rounded arithmetic throughout); `None`/`false` means "not shown".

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

/// `ν(x) = (x−x*)ᵀP(x−x*)` in f64 (a hint, not a bound).
pub fn nu(p: &[Vec<f64>], x_eq: &[f64], x: &[f64]) -> f64 {
    let n = x_eq.len();
    let mut s = 0.0;
    for i in 0..n {
        let ei = x[i] - x_eq[i];
        let mut r = 0.0;
        for j in 0..n {
            r += p[i][j] * (x[j] - x_eq[j]);
        }
        s += ei * r;
    }
    s
}

/// The enclosure of SCHEMA.md: `Σ_i P_ii·sqr(E_i) + Σ_{i<j} (2P_ij)·(E_i·E_j)`, `E = B − x*`,
/// summed in this order (diagonal terms, then pairs `(i, j)` lexicographically).
pub fn nu_interval(p: &[Vec<f64>], x_eq: &[f64], b: &[Interval]) -> Interval {
    let e: Vec<Interval> = b.iter().zip(x_eq).map(|(bi, xi)| *bi - *xi).collect();
    nu_of_e(p, &e)
}

/// `a·x` for a point `a` (the same result as `Interval::point(a) * x`, with two products
/// instead of four).
#[inline]
pub fn scale(a: f64, x: Interval) -> Interval {
    if a == 0.0 {
        Interval::ZERO
    } else if a > 0.0 {
        Interval::new(round::mul_down(a, x.lo), round::mul_up(a, x.hi))
    } else {
        Interval::new(round::mul_down(a, x.hi), round::mul_up(a, x.lo))
    }
}

/// `ν` enclosure from the error box `E = B − x*` (same formula as `nu_interval`).
pub fn nu_of_e(p: &[Vec<f64>], e: &[Interval]) -> Interval {
    let n = e.len();
    let mut s = Interval::ZERO;
    for i in 0..n {
        s = s + scale(p[i][i], e[i].sqr());
    }
    for i in 0..n {
        for j in i + 1..n {
            s = s + scale(2.0 * p[i][j], e[i] * e[j]);
        }
    }
    s
}

/// Sound bounding box of `E_c = {ν ≤ c}`: `x*_i ± sqrt(c·(P⁻¹)_ii)` with the radius rounded up,
/// then widened by the relative `pad` (so that a checker rounding differently still finds the
/// box large enough). `None` if `P` fails interval Cholesky.
pub fn ellipsoid_bbox(p: &[Vec<f64>], x_eq: &[f64], c: f64, pad: f64) -> Option<Vec<Interval>> {
    let d = pinv_diag_up(p)?;
    Some(
        x_eq.iter()
            .zip(&d)
            .map(|(&x, &dii)| {
                let r = round::sqrt_up(round::mul_up(c.max(0.0), dii));
                let r = round::mul_up(r, 1.0 + pad);
                Interval::new(round::sub_down(x, r), round::add_up(x, r))
            })
            .collect(),
    )
}

/// Volume of `E_c` as a fraction of the volume of `dom` (f64 estimate, not a claim):
/// `vol(E_c) = V_n c^{n/2} / sqrt(det P)` with `V_n` the unit-ball volume.
pub fn ellipsoid_volume_fraction(p: &[Vec<f64>], c: f64, dom: &[Interval]) -> f64 {
    let n = p.len();
    let m = nalgebra::DMatrix::from_fn(n, n, |i, j| p[i][j]);
    let det = m.determinant();
    if !(det > 0.0) || !(c > 0.0) {
        return 0.0;
    }
    let vn = std::f64::consts::PI.powf(n as f64 / 2.0) / gamma_half_plus_one(n);
    let vol = vn * c.powf(n as f64 / 2.0) / det.sqrt();
    vol / dom.iter().map(|d| d.hi - d.lo).product::<f64>()
}

/// `Γ(n/2 + 1)`.
fn gamma_half_plus_one(n: usize) -> f64 {
    // Γ(k+1) = k! for integer k; Γ(k + 3/2) = (k+1/2)(k-1/2)...(1/2)·sqrt(pi).
    if n % 2 == 0 {
        (1..=n / 2).map(|k| k as f64).product()
    } else {
        let mut g = std::f64::consts::PI.sqrt() / 2.0; // Γ(3/2)
        let mut x = 1.5;
        while x < n as f64 / 2.0 + 1.0 - 0.25 {
            g *= x;
            x += 1.0;
        }
        g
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
    fn bbox_contains_sampled_ellipsoid_points() {
        let p = vec![vec![2.0, 0.7], vec![0.7, 1.0]];
        let x_eq = [0.1, -0.2];
        let b = ellipsoid_bbox(&p, &x_eq, 0.5, 0.0).unwrap();
        for k in 0..1000 {
            let t = k as f64 * 0.00628318;
            // Boundary points of the ellipsoid via P^{-1/2}: use the Cholesky of P.
            let l11 = 2f64.sqrt();
            let l21 = 0.7 / l11;
            let l22 = (1.0 - l21 * l21).sqrt();
            let (y1, y2) = (0.5f64.sqrt() * t.cos(), 0.5f64.sqrt() * t.sin());
            // Solve Lᵀ e = y.
            let e2 = y2 / l22;
            let e1 = (y1 - l21 * e2) / l11;
            let x = [x_eq[0] + e1, x_eq[1] + e2];
            assert!((nu(&p, &x_eq, &x) - 0.5).abs() < 1e-12);
            assert!(b[0].contains(x[0]) && b[1].contains(x[1]));
        }
    }

    #[test]
    fn volume_fraction_of_disc() {
        let p = vec![vec![1.0, 0.0], vec![0.0, 1.0]];
        let dom = [Interval::new(-1.0, 1.0), Interval::new(-1.0, 1.0)];
        let f = ellipsoid_volume_fraction(&p, 1.0, &dom);
        assert!((f - std::f64::consts::PI / 4.0).abs() < 1e-12);
        let p3 = vec![
            vec![1.0, 0.0, 0.0],
            vec![0.0, 1.0, 0.0],
            vec![0.0, 0.0, 1.0],
        ];
        let dom3 = [Interval::new(-1.0, 1.0); 3];
        let f = ellipsoid_volume_fraction(&p3, 1.0, &dom3);
        assert!((f - std::f64::consts::PI / 6.0).abs() < 1e-12);
    }
}
