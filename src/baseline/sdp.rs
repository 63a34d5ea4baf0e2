//! LMI synthesis of `K` and `P` (hints only; `prove_for` re-verifies everything).
//! Variables `Q = P⁻¹ ≻ 0`, `Y = KQ`; constraints on the linearization `(A, B)`:
//! decrease `[[(1−κ0)Q, (AQ+BY)ᵀ], [AQ+BY, Q]] ⪰ 0`, inputs `[[ū_i², Y_i], [Y_iᵀ, Q]] ⪰ 0`
//! (`|K_i e| ≤ ū_i` on `{eᵀQ⁻¹e ≤ 1}`), state box `Q_jj ≤ r_j²` (`E_1 ⊆ X`); objective
//! `max log det Q` (the ellipsoid volume).
//!
//! Why not Clarabel: Clarabel's PSD cone is behind its `sdp` feature, which links a system
//! BLAS/LAPACK that this project's machines do not have. The problems here are tiny (a few
//! variables, matrices of size ≤ 2n), so a dense log-barrier interior-point method with exact
//! Newton steps (phase I for a strictly feasible start, then the barrier path) solves them in
//! milliseconds. Its answer is strictly feasible by construction (every iterate passes a
//! Cholesky factorization of each LMI), which is what a hint needs.

use nalgebra::DMatrix;

/// What the SDP returned.
#[derive(Clone, Debug)]
pub struct SdpDesign {
    /// `"Solved"` (barrier path followed to the duality-gap tolerance) or `"AlmostSolved"`
    /// (stopped early: feasible but not optimal).
    pub status: String,
    pub q: DMatrix<f64>,
    pub y: DMatrix<f64>,
    pub iterations: u32,
    pub solve_time: f64,
}

/// An affine matrix function `M(v) = C + Σ_a v_a A_a` (symmetric).
struct Lmi {
    c: DMatrix<f64>,
    a: Vec<DMatrix<f64>>,
}

impl Lmi {
    fn eval(&self, v: &[f64]) -> DMatrix<f64> {
        let mut m = self.c.clone();
        for (ai, &vi) in self.a.iter().zip(v) {
            if vi != 0.0 {
                m += ai * vi;
            }
        }
        m
    }
    /// Gradient and Hessian of `−log det M(v)`; `None` if `M(v)` is not positive definite.
    fn barrier(&self, v: &[f64]) -> Option<(f64, Vec<f64>, DMatrix<f64>)> {
        let m = self.eval(v);
        let ch = m.cholesky()?;
        let logdet: f64 = 2.0 * ch.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
        let minv = ch.inverse();
        let nv = self.a.len();
        let w: Vec<DMatrix<f64>> = self.a.iter().map(|ai| &minv * ai).collect();
        let g: Vec<f64> = w.iter().map(|wi| -wi.trace()).collect();
        let mut h = DMatrix::zeros(nv, nv);
        for i in 0..nv {
            for j in i..nv {
                let t = (&w[i] * &w[j]).trace();
                h[(i, j)] = t;
                h[(j, i)] = t;
            }
        }
        Some((-logdet, g, h))
    }
}

/// Minimize `t·(lin·v + w_obj·(−log det M_obj(v))) + Σ_k −log det M_k(v)` by damped Newton
/// from a strictly feasible `v`; returns the new point and the Newton steps taken.
fn center(
    lmis: &[Lmi],
    obj: Option<&Lmi>,
    lin: &[f64],
    t: f64,
    v: &mut Vec<f64>,
    stop: &dyn Fn(&[f64]) -> bool,
) -> Option<u32> {
    let nv = v.len();
    let value = |v: &[f64]| -> Option<(f64, Vec<f64>, DMatrix<f64>)> {
        let mut f = t * lin.iter().zip(v).map(|(a, b)| a * b).sum::<f64>();
        let mut g: Vec<f64> = lin.iter().map(|a| t * a).collect();
        let mut h = DMatrix::zeros(nv, nv);
        let terms = lmis.iter().map(|l| (l, 1.0)).chain(obj.map(|l| (l, t)));
        for (l, wgt) in terms {
            let (fl, gl, hl) = l.barrier(v)?;
            f += wgt * fl;
            for (gi, gli) in g.iter_mut().zip(&gl) {
                *gi += wgt * gli;
            }
            h += hl * wgt;
        }
        Some((f, g, h))
    };
    let mut steps = 0;
    for _ in 0..100 {
        if stop(v) {
            return Some(steps);
        }
        let (f, g, h) = value(v)?;
        let gv = nalgebra::DVector::from_column_slice(&g);
        let hreg = &h + DMatrix::identity(nv, nv) * (1e-12 * h.diagonal().amax().max(1e-300));
        let dx = hreg.cholesky()?.solve(&(-&gv));
        let dec = -(gv.dot(&dx));
        if dec / 2.0 < 1e-10 {
            return Some(steps);
        }
        let mut s = 1.0;
        loop {
            let cand: Vec<f64> = v.iter().zip(dx.iter()).map(|(a, d)| a + s * d).collect();
            if let Some((fc, _, _)) = value(&cand) {
                if fc <= f - 0.25 * s * dec {
                    *v = cand;
                    break;
                }
            }
            s *= 0.5;
            if s < 1e-14 {
                return Some(steps);
            }
        }
        steps += 1;
    }
    Some(steps)
}

/// Solve the synthesis SDP. `ubar[i]` is the distance from `u*_i` to the nearest bound of
/// `U_i`, `rbox[j]` the distance from `x*_j` to the nearest bound of `X_j`.
pub fn design(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    kappa0: f64,
    ubar: &[f64],
    rbox: &[f64],
) -> Result<SdpDesign, String> {
    let t0 = std::time::Instant::now();
    let n = a.nrows();
    let m = b.ncols();
    let ntri = n * (n + 1) / 2;
    let qv = |i: usize, j: usize| {
        let (r, c) = if i <= j { (i, j) } else { (j, i) };
        c * (c + 1) / 2 + r
    };
    let yv = |i: usize, j: usize| ntri + i * n + j;
    let nv = ntri + m * n;
    // Basis matrices of Q and Y.
    let eq = |i: usize, j: usize| {
        let mut e = DMatrix::zeros(n, n);
        e[(i, j)] = 1.0;
        e[(j, i)] = 1.0;
        e
    };
    let mut qbasis = vec![DMatrix::zeros(n, n); nv];
    for j in 0..n {
        for i in 0..=j {
            qbasis[qv(i, j)] = eq(i, j);
        }
    }
    let mut ybasis = vec![DMatrix::zeros(m, n); nv];
    for i in 0..m {
        for j in 0..n {
            ybasis[yv(i, j)][(i, j)] = 1.0;
        }
    }
    let block = |tl: &DMatrix<f64>, bl: &DMatrix<f64>, br: &DMatrix<f64>| {
        let (p, q) = (tl.nrows(), br.nrows());
        let mut mm = DMatrix::zeros(p + q, p + q);
        mm.view_mut((0, 0), (p, p)).copy_from(tl);
        mm.view_mut((p, 0), (q, p)).copy_from(bl);
        mm.view_mut((0, p), (p, q)).copy_from(&bl.transpose());
        mm.view_mut((p, p), (q, q)).copy_from(br);
        mm
    };
    let mut lmis = Vec::new();
    // Decrease LMI.
    lmis.push(Lmi {
        c: DMatrix::zeros(2 * n, 2 * n),
        a: (0..nv)
            .map(|k| {
                let q = &qbasis[k];
                let y = &ybasis[k];
                block(&(q * (1.0 - kappa0)), &(a * q + b * y), q)
            })
            .collect(),
    });
    // Input LMIs.
    for (i, &ub) in ubar.iter().enumerate() {
        let mut c = DMatrix::zeros(n + 1, n + 1);
        c[(0, 0)] = ub * ub;
        lmis.push(Lmi {
            c,
            a: (0..nv)
                .map(|k| {
                    let yrow = ybasis[k].rows(i, 1).into_owned();
                    block(&DMatrix::zeros(1, 1), &yrow.transpose(), &qbasis[k])
                })
                .collect(),
        });
    }
    // State box: r_j² − Q_jj ≥ 0 (1×1 LMIs).
    for (j, &r) in rbox.iter().enumerate() {
        lmis.push(Lmi {
            c: DMatrix::from_element(1, 1, r * r),
            a: (0..nv)
                .map(|k| DMatrix::from_element(1, 1, -qbasis[k][(j, j)]))
                .collect(),
        });
    }
    let obj = Lmi {
        c: DMatrix::zeros(n, n),
        a: qbasis.clone(),
    };

    // Phase I: variables (v, σ) with M_k(v) + σI ≻ 0 and σ ≥ −1; minimize σ until σ < 0.
    let scale_q = rbox.iter().fold(f64::INFINITY, |a, &r| a.min(r * r)) * 1e-3;
    let mut v0 = vec![0.0; nv + 1];
    for j in 0..n {
        v0[qv(j, j)] = scale_q;
    }
    let sigma0 = lmis
        .iter()
        .map(|l| {
            let mm = l.eval(&v0[..nv]);
            -mm.symmetric_eigenvalues().min()
        })
        .fold(0.0f64, f64::max)
        + 1.0;
    v0[nv] = sigma0;
    let lifted: Vec<Lmi> = lmis
        .iter()
        .map(|l| {
            let d = l.c.nrows();
            let mut aa = l.a.clone();
            aa.push(DMatrix::identity(d, d));
            Lmi {
                c: l.c.clone(),
                a: aa,
            }
        })
        .chain(std::iter::once(Lmi {
            c: DMatrix::from_element(1, 1, 1.0),
            a: (0..=nv)
                .map(|k| DMatrix::from_element(1, 1, if k == nv { 1.0 } else { 0.0 }))
                .collect(),
        }))
        .collect();
    let mut lin1 = vec![0.0; nv + 1];
    lin1[nv] = 1.0;
    let mut iters = 0u32;
    let mut t = 1.0;
    let feasible = |v: &[f64]| v[nv] < -1e-9;
    while !feasible(&v0) && t < 1e10 {
        iters += center(&lifted, None, &lin1, t, &mut v0, &feasible)
            .ok_or("the synthesis SDP's phase I lost feasibility")?;
        t *= 8.0;
    }
    if !feasible(&v0) {
        return Err(format!(
            "the synthesis SDP is infeasible: no linear gain achieves the decay margin \
             kappa_design = {kappa0} with inputs in U (phase I stopped at sigma = {:.3e})",
            v0[nv]
        ));
    }
    let mut v: Vec<f64> = v0[..nv].to_vec();
    // Phase II: barrier path for max log det Q.
    let lin = vec![0.0; nv];
    let mut t = 1.0;
    let total_dim: usize = lmis.iter().map(|l| l.c.nrows()).sum();
    let mut status = "AlmostSolved";
    for _ in 0..40 {
        iters += center(&lmis, Some(&obj), &lin, t, &mut v, &|_| false)
            .ok_or("the synthesis SDP's barrier path lost feasibility")?;
        // Duality gap of the barrier method: total dimension / t (objective log det Q).
        if total_dim as f64 / t < 1e-7 {
            status = "Solved";
            break;
        }
        t *= 10.0;
    }
    let q = DMatrix::from_fn(n, n, |i, j| v[qv(i, j)]);
    let y = DMatrix::from_fn(m, n, |i, j| v[yv(i, j)]);
    Ok(SdpDesign {
        status: status.into(),
        q,
        y,
        iterations: iters,
        solve_time: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_sdp_respects_constraints() {
        // x+ = 1.2x + u, |u| ≤ 0.5, |x| ≤ 1: Q ≤ 1 and the gain keeps |K|·sqrt(Q) ≤ 0.5.
        let a = DMatrix::from_element(1, 1, 1.2);
        let b = DMatrix::from_element(1, 1, 1.0);
        let d = design(&a, &b, 0.05, &[0.5], &[1.0]).unwrap();
        assert_eq!(d.status, "Solved");
        let q = d.q[(0, 0)];
        let k = d.y[(0, 0)] / q;
        assert!(q > 0.0 && q <= 1.0);
        assert!(k.abs() * q.sqrt() <= 0.5);
        // Decrease: (1.2 + k)² ≤ 0.95.
        assert!((1.2 + k).powi(2) <= 0.95);
        // Q reaches its box bound (|K| = 0.5 suffices).
        assert!(q > 0.999, "q = {q}");
    }

    #[test]
    fn two_dim_sdp_is_strictly_feasible() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.1, 1.1]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 0.1]);
        let d = design(&a, &b, 0.02, &[0.5], &[1.0, 1.0]).unwrap();
        let q = &d.q;
        let k = &d.y * q.clone().try_inverse().unwrap();
        let acl = &a + &b * &k;
        let p = q.clone().try_inverse().unwrap();
        let s = &p * 0.98 - acl.transpose() * &p * &acl;
        assert!(s.symmetric_eigenvalues().min() > 0.0);
        assert!(q[(0, 0)] <= 1.0 && q[(1, 1)] <= 1.0);
        let kq = (&k * q * k.transpose())[(0, 0)];
        assert!(kq <= 0.25);
    }

    #[test]
    fn infeasible_margin_is_an_error() {
        // x+ = 3x with no input authority: (1−κ0)Q ≥ 9Q has no positive definite solution.
        let a = DMatrix::from_element(1, 1, 3.0);
        let b = DMatrix::from_element(1, 1, 0.0);
        let e = design(&a, &b, 0.05, &[1.0], &[1.0]).unwrap_err();
        assert!(e.contains("infeasible"), "{e}");
    }
}
