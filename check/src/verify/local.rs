//! Step 4, C1's local argument and input bound: the local box `L = x* + [−r, r]` (outward
//! enclosure) lies in `X` and contains the centre box `B̂`; with `𝐌` the interval closed-loop
//! Jacobian `J_x + J_u·K` of `g` over `(L, u* + K(L − x*))`, `MᵀPM ⪯ (1−κ)P` for every `M ∈ 𝐌`,
//! shown by the margin form (`(1−κ)P − A_cᵀPA_c − βI ≻ 0`) or the vertex form (every vertex
//! `A_v`, at most 2^12: `(1−κ)P − A_vᵀPA_v ≻ 0`), each by interval Cholesky; and the ellipsoidal
//! input bound `[a_i − ρ_i, b_i + ρ_i] ⊆ U_i` with `[a_i, b_i] ⊇ u*_i + K_i(B̂ − x*)`,
//! `ρ_i ≥ sqrt(c1·K_iP⁻¹K_iᵀ)`. Guarantees: `ν(g(x)) ≤ (1−κ)ν(x)` for every `x ∈ L` (because
//! `x̂ ∈ B̂ ⊆ L` and `g(x) − x̂ = M(x − x̂)` for some `M ∈ 𝐌`), and `u* + K(x − x*) ∈ U` for every
//! `x ∈ E_c1` (Cauchy–Schwarz in the P-norm).

use super::ctx::Ctx;
use super::{box_subset, fmt_box};
use crate::interval::rnd::{add_up, mul_up, sqrt_up, sub_down};
use crate::interval::I;
use crate::linalg;
use crate::schema::{Certificate, LocalMethod};

/// The largest number of vertices the vertex form enumerates.
pub(crate) const MAX_VERTEX_BITS: usize = 12;

/// Step 4; sets `ctx.local`.
pub(super) fn check(
    cert: &Certificate,
    ctx: &mut Ctx,
    facts: &mut Vec<String>,
) -> Result<(), String> {
    let n = ctx.n;
    let c1p = &cert.conditions.c1;
    let r = &c1p.local_radius;
    if r.len() != n || r.iter().any(|v| !(*v > 0.0)) {
        return Err(format!(
            "condition C1: local_radius must have {n} positive entries"
        ));
    }
    let l: Vec<I> = (0..n)
        .map(|i| I::new(sub_down(ctx.xs[i], r[i]), add_up(ctx.xs[i], r[i])))
        .collect();
    if !box_subset(&l, &ctx.dom) {
        return Err(format!(
            "condition C1: local box L = {} is not inside X = {}",
            fmt_box(&l),
            fmt_box(&ctx.dom)
        ));
    }
    if !box_subset(&ctx.centre, &l) {
        return Err(format!(
            "condition C1: the centre box B̂ = {} is not inside the local box L = {}",
            fmt_box(&ctx.centre),
            fmt_box(&l)
        ));
    }
    let mut value = vec![I::ZERO; n];
    let mut mm = vec![I::ZERO; n * n];
    ctx.closed_loop_jacobian(&l, &mut value, &mut mm);
    if mm.iter().any(|v| !v.is_finite()) {
        return Err(format!(
            "condition C1: the closed-loop Jacobian over L = {} is unbounded or not provably defined",
            fmt_box(&l)
        ));
    }
    let how = match c1p.local_method {
        LocalMethod::Margin => margin(ctx, ctx.one_m_kappa, &mm)
            .map_err(|e| format!("condition C1: local LMI {e} on L = {}", fmt_box(&l)))?,
        LocalMethod::Vertices => vertices(ctx, ctx.one_m_kappa, &mm)
            .map_err(|e| format!("condition C1: local LMI {e} on L = {}", fmt_box(&l)))?,
        LocalMethod::Scaled => scaled(ctx, ctx.one_m_kappa, &mm)
            .map_err(|e| format!("condition C1: local LMI {e} on L = {}", fmt_box(&l)))?,
    };
    facts.push(format!(
        "C1 local: on L = {} ⊇ B̂, L ⊆ X, the closed loop satisfies MᵀPM ⪯ (1−κ)P for all M in its interval Jacobian ({how})",
        fmt_box(&l)
    ));
    facts.push(input_bound(ctx)?);
    ctx.local = l;
    Ok(())
}

/// `(1−κ)P − S` for an interval matrix `S` (`ctx.pi` is P, `omk` is `1 − κ`).
fn less(ctx: &Ctx, omk: I, s: &[I]) -> Vec<I> {
    ctx.pi.iter().zip(s).map(|(p, v)| omk * *p - *v).collect()
}

fn min_pivot(ch: &[I], n: usize) -> f64 {
    (0..n)
        .map(|i| ch[i * n + i].lo)
        .fold(f64::INFINITY, f64::min)
}

/// The margin form: `A_c = mid(𝐌)`, `δ ≥ ‖rad(𝐌)‖_F`, `β = 2‖PA_c‖_F·δ + ‖P‖_F·δ²`;
/// `(1−κ)P − A_cᵀPA_c − βI ≻ 0` (`omk = 1 − κ`). The error reads after "local LMI".
pub(super) fn margin(ctx: &Ctx, omk: I, mm: &[I]) -> Result<String, String> {
    let n = ctx.n;
    let ac: Vec<f64> = mm.iter().map(|v| v.mid()).collect();
    let mut d2 = 0.0;
    for (v, a) in mm.iter().zip(&ac) {
        let r = v.rad_about(*a);
        d2 = add_up(d2, mul_up(r, r));
    }
    let delta = sqrt_up(d2);
    let aci: Vec<I> = ac.iter().map(|&v| I::point(v)).collect();
    let pa = linalg::matmul(&ctx.pi, &aci, n, n, n);
    let atpa = linalg::matmul(&linalg::transpose(&aci, n, n), &pa, n, n, n);
    let beta = add_up(
        mul_up(2.0, mul_up(linalg::frobenius_upper(&pa), delta)),
        mul_up(linalg::frobenius_upper(&ctx.pi), mul_up(delta, delta)),
    );
    let mut sm = less(ctx, omk, &atpa);
    for i in 0..n {
        sm[i * n + i] = sm[i * n + i] - I::point(beta);
    }
    let ch = linalg::cholesky(&sm, n).ok_or_else(|| {
        format!("(1−κ)P − A_cᵀPA_c − βI ≻ 0 fails (margin form, δ = {delta:e}, β = {beta:e})")
    })?;
    Ok(format!(
        "margin form: δ = {delta:e}, β = {beta:e}, smallest Cholesky pivot ≥ {:e}",
        min_pivot(&ch, n)
    ))
}

/// The scaled margin form, the margin measured in the coordinates `z = Lᵀe` of `ν = |z|²`
/// (`P = LLᵀ`, `ctx.chol`), so that it does not depend on the units of the states:
/// `R̃ = |Lᵀ|·rad(𝐌)·|L⁻ᵀ|` (entrywise magnitudes, rounded up), `δ̃ ≥ ‖R̃‖_F`,
/// `β = 2δ̃ + δ̃²`, and `(1 − κ − β)P − A_cᵀPA_c ≻ 0` with `A_c = mid(𝐌)`. Why it suffices: that
/// test gives `‖LᵀA_cL⁻ᵀ‖ < 1`, so for `M = A_c + Δ ∈ 𝐌` the scaled `M̃ᵀM̃ ⪯ Ã_cᵀÃ_c + βI`,
/// i.e. `MᵀPM ⪯ A_cᵀPA_c + βP ≺ (1−κ)P`. The error reads after "local LMI".
pub(super) fn scaled(ctx: &Ctx, omk: I, mm: &[I]) -> Result<String, String> {
    let n = ctx.n;
    let ac: Vec<f64> = mm.iter().map(|v| v.mid()).collect();
    let rad: Vec<f64> = mm.iter().zip(&ac).map(|(v, a)| v.rad_about(*a)).collect();
    let lmag: Vec<f64> = ctx.chol.iter().map(|v| v.mag()).collect();
    let linv = linalg::inv_lower_mag(&ctx.chol, n);
    // T = |Lᵀ|·R (|Lᵀ|_ik = |L_ki|), then R̃ = T·|L⁻ᵀ| (|L⁻ᵀ|_kj = |L⁻¹_jk|).
    let mut t = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut s = 0.0;
            for k in 0..n {
                s = add_up(s, mul_up(lmag[k * n + i], rad[k * n + j]));
            }
            t[i * n + j] = s;
        }
    }
    let mut d2 = 0.0;
    for i in 0..n {
        for j in 0..n {
            let mut s = 0.0;
            for k in 0..n {
                s = add_up(s, mul_up(t[i * n + k], linv[j * n + k]));
            }
            d2 = add_up(d2, mul_up(s, s));
        }
    }
    let delta = sqrt_up(d2);
    let beta = add_up(mul_up(2.0, delta), mul_up(delta, delta));
    if !beta.is_finite() {
        return Err(format!(
            "(scaled margin form) has a non-finite margin β = {beta}"
        ));
    }
    let aci: Vec<I> = ac.iter().map(|&v| I::point(v)).collect();
    let pa = linalg::matmul(&ctx.pi, &aci, n, n, n);
    let atpa = linalg::matmul(&linalg::transpose(&aci, n, n), &pa, n, n, n);
    let f = omk - I::point(beta);
    let sm: Vec<I> = ctx.pi.iter().zip(&atpa).map(|(p, v)| f * *p - *v).collect();
    let ch = linalg::cholesky(&sm, n).ok_or_else(|| {
        format!("(1−κ−β)P − A_cᵀPA_c ≻ 0 fails (scaled margin form, δ̃ = {delta:e}, β = {beta:e})")
    })?;
    Ok(format!(
        "scaled margin form: δ̃ = {delta:e}, β = {beta:e}, smallest Cholesky pivot ≥ {:e}",
        min_pivot(&ch, n)
    ))
}

/// The vertex form: `(1−κ)P − A_vᵀPA_v ≻ 0` at every vertex of `𝐌` (matrix convexity of
/// `M ↦ MᵀPM` extends it to the whole interval matrix; `omk = 1 − κ`). The error reads after
/// "local LMI".
pub(super) fn vertices(ctx: &Ctx, omk: I, mm: &[I]) -> Result<String, String> {
    let n = ctx.n;
    let wide: Vec<usize> = (0..n * n).filter(|&e| mm[e].lo < mm[e].hi).collect();
    if wide.len() > MAX_VERTEX_BITS {
        return Err(format!(
            "(vertex form): the interval Jacobian has {} entries of nonzero width: 2^{} vertices exceed the limit 2^{MAX_VERTEX_BITS}",
            wide.len(),
            wide.len()
        ));
    }
    let count = 1usize << wide.len();
    let mut worst = f64::INFINITY;
    let mut av = vec![I::ZERO; n * n];
    for mask in 0..count {
        for e in 0..n * n {
            av[e] = I::point(mm[e].lo);
        }
        for (b, &e) in wide.iter().enumerate() {
            if mask >> b & 1 == 1 {
                av[e] = I::point(mm[e].hi);
            }
        }
        let pa = linalg::matmul(&ctx.pi, &av, n, n, n);
        let atpa = linalg::matmul(&linalg::transpose(&av, n, n), &pa, n, n, n);
        let sm = less(ctx, omk, &atpa);
        let ch = linalg::cholesky(&sm, n).ok_or_else(|| {
            let a: Vec<f64> = av.iter().map(|v| v.lo).collect();
            format!(
                "(1−κ)P − A_vᵀPA_v ≻ 0 fails at vertex {mask} of {count} of the interval Jacobian (vertex form, A_v = {a:?})"
            )
        })?;
        worst = worst.min(min_pivot(&ch, n));
    }
    Ok(format!(
        "vertex form: {count} vertices, smallest Cholesky pivot ≥ {worst:e}"
    ))
}

/// The ellipsoidal input bound of C1: `[a_i − ρ_i, b_i + ρ_i] ⊆ U_i` for every input `i`.
fn input_bound(ctx: &Ctx) -> Result<String, String> {
    if ctx.m == 0 {
        return Ok("C1 input bound: the system has no inputs".into());
    }
    let rhos = gain_input_bound(ctx, &ctx.k, ctx.c1)
        .map_err(|e| format!("condition C1: ellipsoidal input bound fails for {e} over E_c1"))?;
    Ok(format!(
        "C1 input bound: u* + K(x − x*) ∈ U on all of E_c1 (ρ = [{}], u* + K(B̂ − x*) ⊆ {})",
        rhos.join(", "),
        fmt_box(&ctx.u_lin(&ctx.centre))
    ))
}

/// The ellipsoidal bound of a gain `G` (m×n row-major) at level `c`: for every input `i`,
/// `[a_i − ρ_i, b_i + ρ_i] ⊆ U_i` with `[a_i, b_i] ⊇ u*_i + K_i(B̂ − x*)` and
/// `ρ_i ≥ sqrt(c·G_iP⁻¹G_iᵀ)`, so `u* + K(x̂ − x*) + G(x − x̂) ∈ U` on all of `E_c`
/// (Cauchy–Schwarz in the P-norm). Returns the `ρ_i` in words, or which input fails.
pub(super) fn gain_input_bound(ctx: &Ctx, g: &[f64], c: f64) -> Result<Vec<String>, String> {
    let (n, m) = (ctx.n, ctx.m);
    let ab = ctx.u_lin(&ctx.centre);
    let mut rhos = Vec::new();
    for i in 0..m {
        // G_i P⁻¹ G_iᵀ = ‖L⁻¹ G_iᵀ‖² with P = L Lᵀ (forward substitution).
        let mut y = vec![I::ZERO; n];
        for r in 0..n {
            let mut t = I::point(g[i * n + r]);
            for j in 0..r {
                t = t - ctx.chol[r * n + j] * y[j];
            }
            y[r] = t / ctx.chol[r * n + r];
        }
        let mut q = 0.0;
        for v in &y {
            let a = v.mag();
            q = add_up(q, mul_up(a, a));
        }
        let rho = sqrt_up(mul_up(c, q));
        let (lo, hi) = (sub_down(ab[i].lo, rho), add_up(ab[i].hi, rho));
        let u = ctx.ubox[i];
        if !(u.lo <= lo && hi <= u.hi) {
            return Err(format!(
                "input {i}: the input lies in [{lo}, {hi}] = [a − ρ, b + ρ] ([a, b] = [{}, {}], ρ = {rho:e}), not inside U_{i} = [{}, {}]",
                ab[i].lo, ab[i].hi, u.lo, u.hi
            ));
        }
        rhos.push(format!("{rho:e}"));
    }
    Ok(rhos)
}
