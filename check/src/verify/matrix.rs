//! Step 4b, C2's matrix argument (SCHEMA.md, "C2: the matrix argument"): with `cm` its level,
//! `κ2` its margin and `H` its auxiliary gain, `c1 ≤ cm ≤ c2`, `δν ≤ κ2·c1`, `0 < κ2 < 1`; its
//! partition covers a region `L2 ⊆ X` that contains the bounding box of `E_cm`, and every leaf is
//! `local`; `û + H(x − x̂) ∈ U` on `E_cm` by the ellipsoidal bound of `H` at `cm`; with
//! `V = U ∩ hull(u* + K(L2 − x*), u* + K(B̂ − x*) + H(L2 − B̂))` and, per piece `B`,
//! `V(B) = V ∩ hull(u* + K(B − x*), u* + K(B̂ − x*) + H(B − B̂))` (`V` where that is empty), for
//! every piece `B` and every `Λ ∈ {0, 1}^m` the interval matrix
//! `J_x(B, V(B)) + J_u(B, V(B))·(ΛK + (I − Λ)H)` satisfies
//! `MᵀPM ⪯ (1 − κ2)P` (margin, scaled or vertex form). Guarantee: then for every `x ∈ E_cm` the
//! saturated feedback `u = clamp_U(u* + K(x − x*))` gives `ν(f(x, u)) ≤ (1 − κ2)·ν(x)`, hence
//! `f(x, u) ∈ E_cm ⊆ X` and, on `c1 ≤ ν ≤ cm`, a decrease of at least `κ2·c1 ≥ δν`: C2 holds on
//! `E_cm` without boxes. (Why: `clamp(û + Ke) − û = ΛKe + (I − Λ)He` for some diagonal
//! `Λ ∈ [0, 1]^m` because `û + He ∈ U`; each point of the segment from `(x̂, û)` to `(x, u)`
//! lies in `B × V(B)` for a piece `B`, so `f(x, u) − x̂` is the integral of the Jacobian along
//! it times `e`, a convex combination of the checked matrices, and `{M : MᵀPM ⪯ (1 − κ2)P}` is
//! convex.)

use super::ctx::{Cond, Ctx};
use super::trees;
use super::{box_subset, fmt_box};
use crate::eval::{Dual, MAXD};
use crate::interval::rnd::{add_up, mul_down, mul_up, sqrt_up, sub_down};
use crate::interval::I;
use crate::linalg;
use crate::schema::{Certificate, LeafKind};

/// Per input `j`, `W_j ∩ hull(u* + K(B − x*), u* + K(B̂ − x*) + H(B − B̂))` as `(lo, hi)`
/// (empty when `lo > hi`): with `W = U` and `B = L2` this is `V`, with `W = V` and a piece `B`
/// it is `V(B)`.
fn input_hull(ctx: &Ctx, h: &[f64], b: &[I], w: &[I]) -> Vec<(f64, f64)> {
    let n = ctx.n;
    let kb = ctx.u_lin(b);
    let kc = ctx.u_lin(&ctx.centre);
    w.iter()
        .enumerate()
        .map(|(j, wj)| {
            let mut hr = kc[j];
            for i in 0..n {
                hr = hr + I::point(h[j * n + i]) * (b[i] - ctx.centre[i]);
            }
            (
                kb[j].lo.min(hr.lo).max(wj.lo),
                kb[j].hi.max(hr.hi).min(wj.hi),
            )
        })
        .collect()
}

/// The input range `V(B)` of one piece, or `V` where it is empty for some input. A point `x(t)`
/// of the segment from `x̂` to `x` lies in some piece, and its input `û + t·(clamp(û + Ke) − û)`
/// is per input a convex combination of `u* + K(x(t) − x*)` and `û + H(x(t) − x̂)`, so it lies
/// in this range (and in `V`).
fn piece_inputs(ctx: &Ctx, h: &[f64], b: &[I], v: &[I]) -> Vec<I> {
    let r = input_hull(ctx, h, b, v);
    if r.iter().all(|(lo, hi)| lo <= hi) {
        r.into_iter().map(|(lo, hi)| I::new(lo, hi)).collect()
    } else {
        v.to_vec()
    }
}

/// The most inputs whose `2^m` saturation vertices are enumerated.
pub(crate) const MAX_SATURATION_INPUTS: usize = 6;

/// Step 4b; sets `ctx.cm` (C1's `c1` when the certificate has no matrix argument).
pub(super) fn check(
    cert: &Certificate,
    ctx: &mut Ctx,
    facts: &mut Vec<String>,
) -> Result<(), String> {
    ctx.cm = ctx.c1;
    ctx.matrix = false;
    let Some(mat) = &cert.conditions.c2_matrix else {
        return Ok(());
    };
    let (n, m) = (ctx.n, ctx.m);
    let name = "condition C2 (matrix argument)";
    let (cm, k2) = (mat.level, mat.kappa);
    if m > MAX_SATURATION_INPUTS {
        return Err(format!(
            "{name}: {m} inputs exceed the limit {MAX_SATURATION_INPUTS} of the saturation vertices"
        ));
    }
    if !(k2 > 0.0 && k2 < 1.0) {
        return Err(format!("{name}: kappa = {k2} must lie in (0, 1)"));
    }
    if !(ctx.c1 <= cm && cm <= ctx.c2) {
        return Err(format!(
            "{name}: level = {cm} must lie in [c1, c2] = [{}, {}]",
            ctx.c1, ctx.c2
        ));
    }
    let room = mul_down(k2, ctx.c1);
    if !(ctx.dnu <= room) {
        return Err(format!(
            "{name}: delta_nu = {} exceeds κ2·c1 ≥ {room:e}, the decrease the contraction gives on c1 ≤ ν ≤ cm",
            ctx.dnu
        ));
    }
    if mat.h.len() != m || mat.h.iter().any(|r| r.len() != n) {
        return Err(format!("{name}: h must be {m}×{n}"));
    }
    let h: Vec<f64> = mat.h.iter().flatten().copied().collect();
    let tree =
        trees::parse(Cond::C2, &mat.partition, n).map_err(|e| format!("{name}: partition: {e}"))?;
    let l2 = tree.region.clone();
    if !box_subset(&l2, &ctx.dom) {
        return Err(format!(
            "{name}: region L2 = {} is not inside X = {}",
            fmt_box(&l2),
            fmt_box(&ctx.dom)
        ));
    }
    let pinv = linalg::inv_diag_upper(&ctx.chol, n);
    for i in 0..n {
        let r = sqrt_up(mul_up(cm, pinv[i]));
        let (lo, hi) = (sub_down(ctx.centre[i].lo, r), add_up(ctx.centre[i].hi, r));
        if !(l2[i].lo <= lo && hi <= l2[i].hi) {
            return Err(format!(
                "{name}: region[{i}] = [{}, {}] does not contain the extent [{lo}, {hi}] of E_cm (B̂_i ± sqrt(cm·(P⁻¹)_ii))",
                l2[i].lo, l2[i].hi
            ));
        }
    }
    for (i, lb) in tree.leaves().enumerate() {
        let l = lb.leaf;
        if l.t != LeafKind::Local
            || l.u.is_some()
            || l.d.is_some()
            || l.m.is_some()
            || l.k.is_some()
            || l.s.is_some()
            || l.why.is_some()
            || l.x.is_some()
        {
            return Err(format!(
                "{name}: piece {i} must be a bare `local` leaf (got `{}`)",
                l.t
            ));
        }
    }
    let rhos = super::local::gain_input_bound(ctx, &h, cm)
        .map_err(|e| format!("{name}: the ellipsoidal bound of H fails for {e} over E_cm"))?;
    // V = U ∩ hull(u* + K(L2 − x*), u* + K(B̂ − x*) + H(L2 − B̂)).
    let mut v = Vec::with_capacity(m);
    for (j, (lo, hi)) in input_hull(ctx, &h, &l2, &ctx.ubox).into_iter().enumerate() {
        if !(lo <= hi) {
            return Err(format!(
                "{name}: the input range V_{j} = U_{j} ∩ hull(u* + K(L2 − x*), u* + K(B̂ − x*) + H(L2 − B̂)) is empty"
            ));
        }
        v.push(I::new(lo, hi));
    }
    let omk = I::ONE - I::point(k2);
    let mut jx = vec![I::ZERO; n * n];
    let mut ju = vec![I::ZERO; n * m];
    let mut mm = vec![I::ZERO; n * n];
    let mut vertex_pieces = 0usize;
    for (i, lb) in tree.leaves().enumerate() {
        let vb = piece_inputs(ctx, &h, lb.bx, &v);
        jacobians(ctx, lb.bx, &vb, &mut jx, &mut ju);
        if jx.iter().chain(&ju).any(|e| !e.is_finite()) {
            return Err(format!(
                "{name}: the Jacobian over piece {i} = {} × V(B) is unbounded or not provably defined",
                fmt_box(lb.bx)
            ));
        }
        let mut used_vertices = false;
        for mask in 0..(1usize << m) {
            for r in 0..n {
                for c in 0..n {
                    let mut s = jx[r * n + c];
                    for l in 0..m {
                        let g = if mask >> l & 1 == 1 {
                            ctx.k[l * n + c]
                        } else {
                            h[l * n + c]
                        };
                        s = s + ju[r * m + l] * I::point(g);
                    }
                    mm[r * n + c] = s;
                }
            }
            if super::local::margin(ctx, omk, &mm).is_ok()
                || super::local::scaled(ctx, omk, &mm).is_ok()
            {
                continue;
            }
            super::local::vertices(ctx, omk, &mm).map_err(|e| {
                format!(
                    "{name}: the LMI {e} on piece {i} = {} for the saturation vertex Λ = {mask:0w$b} (the margin and scaled forms failed too)",
                    fmt_box(lb.bx),
                    w = m.max(1)
                )
            })?;
            used_vertices = true;
        }
        vertex_pieces += used_vertices as usize;
    }
    facts.push(format!(
        "C2 matrix argument: on E_cm (cm = {cm:e}) the saturated feedback clamp_U(u* + K(x − x*)) contracts ν by 1 − κ2 = 1 − {k2:e}: {} pieces of L2 = {} × {} saturation vertices ({vertex_pieces} pieces needed the vertex form), ρ(H) = [{}]; δν ≤ κ2·c1",
        tree.len(),
        fmt_box(&l2),
        1usize << m,
        rhos.join(", ")
    ));
    ctx.cm = cm;
    ctx.matrix = true;
    Ok(())
}

/// `J_x` (n×n) and `J_u` (n×m), row-major, enclosing the Jacobians of `f` over `B × V`.
fn jacobians(ctx: &Ctx, b: &[I], v: &[I], jx: &mut [I], ju: &mut [I]) {
    let (n, m) = (ctx.n, ctx.m);
    let nd = n + m;
    let mut vars = [Dual::constant(I::ZERO); 2 * MAXD];
    for k in 0..n {
        vars[k] = Dual::var(b[k], k, nd);
    }
    for j in 0..m {
        vars[n + j] = Dual::var(v[j], n + j, nd);
    }
    let mut out = [Dual::constant(I::ZERO); MAXD];
    ctx.dynm.eval_dual(&vars[..nd], &mut out[..n]);
    for i in 0..n {
        for k in 0..n {
            jx[i * n + k] = out[i].d[k];
        }
        for j in 0..m {
            ju[i * m + j] = out[i].d[n + j];
        }
    }
}
