//! Discrete-time LQR design by Riccati iteration (nalgebra), the alternative to the SDP.
//! Produces hints only: `K` and a Riccati `P`; nothing here is trusted — `prove_for` re-verifies.

use nalgebra::DMatrix;

/// Result of the Riccati iteration.
#[derive(Clone, Debug)]
pub struct LqrDesign {
    /// `u − u* = K (x − x*)`.
    pub k: DMatrix<f64>,
    /// Stabilizing solution of the discrete algebraic Riccati equation.
    pub p: DMatrix<f64>,
    pub iterations: usize,
    /// Spectral radius of `A + BK` (f64 estimate).
    pub rho: f64,
}

/// Iterate `P ← Q + AᵀPA − AᵀPB(R + BᵀPB)⁻¹BᵀPA` from `P = Q` until the relative change is below
/// `1e-12` (at most `max_iter` steps). `Err` names what failed (divergence: the pair is not
/// stabilizable; a closed loop that is not Schur stable).
pub fn design(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q_weight: f64,
    r_weight: f64,
    max_iter: usize,
) -> Result<LqrDesign, String> {
    let n = a.nrows();
    let m = b.ncols();
    let q = DMatrix::<f64>::identity(n, n) * q_weight;
    let r = DMatrix::<f64>::identity(m, m) * r_weight;
    let mut p = q.clone();
    for it in 0..max_iter {
        let btp = b.transpose() * &p;
        let s = &r + &btp * b;
        let Some(s_inv) = s.clone().try_inverse() else {
            return Err("R + BᵀPB is singular".into());
        };
        let k = -(&s_inv * &btp * a);
        let acl = a + b * &k;
        // Joseph-like form keeps P symmetric positive semidefinite.
        let mut pn = &q + k.transpose() * &r * &k + acl.transpose() * &p * &acl;
        pn = (&pn + pn.transpose()) * 0.5;
        if !pn.iter().all(|v| v.is_finite()) || pn.norm() > 1e15 {
            return Err(format!(
                "Riccati iteration diverges after {it} steps: (A, B) is not stabilizable"
            ));
        }
        let change = (&pn - &p).norm() / pn.norm().max(1e-300);
        p = pn;
        if change < 1e-12 {
            let acl = a + b * &k;
            let rho = crate::system::eigenvalues(&acl)
                .iter()
                .map(|c| c.norm())
                .fold(0.0, f64::max);
            if !(rho < 1.0) {
                return Err(format!(
                    "LQR closed loop not stable (spectral radius {rho:.6})"
                ));
            }
            return Ok(LqrDesign {
                k,
                p,
                iterations: it + 1,
                rho,
            });
        }
    }
    Err(format!(
        "Riccati iteration did not converge in {max_iter} steps (the pair may not be stabilizable)"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_riccati_matches_closed_form() {
        // x+ = 2x + u, Q = R = 1: p = 1 + 4p - 4p²/(1+p)  =>  p² - 4p - 1 = 0.
        let a = DMatrix::from_element(1, 1, 2.0);
        let b = DMatrix::from_element(1, 1, 1.0);
        let d = design(&a, &b, 1.0, 1.0, 10_000).unwrap();
        let p = 2.0 + 5f64.sqrt();
        assert!((d.p[(0, 0)] - p).abs() < 1e-9, "{}", d.p[(0, 0)]);
        assert!((d.k[(0, 0)] + 2.0 * p / (1.0 + p)).abs() < 1e-9);
        assert!(d.rho < 1.0);
    }

    #[test]
    fn unstabilizable_pair_is_an_error() {
        // Unstable mode 1.5 not reachable from u.
        let a = DMatrix::from_row_slice(2, 2, &[1.5, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        assert!(design(&a, &b, 1.0, 1.0, 100_000).is_err());
    }
}
