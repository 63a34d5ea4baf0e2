//! Step 2, the theorem: the system parses (names unique, dynamics, boxes; systems without inputs
//! allowed), the theorem's requirements and its consistency with the model, `P ≻ 0` (interval
//! Cholesky), the centre box `B̂ ⊆ X` with its fixed-point proof (`exact`: `B̂ = [x*, x*]` and
//! `f(x*, u*) = x*` exactly; `krawczyk`: `K(B̂) ⊆ interior(B̂)` for `F(x) = g(x) − x`, and
//! `x* ∈ B̂`), `extension_layers` equal to the largest C5 layer, and the network's shapes.
//! Guarantee: on success, `B̂` holds an equilibrium `x̂` of the closed loop
//! `g(x) = f(x, u* + K(x − x*))` (the unique one in `B̂` for Krawczyk), and the returned context
//! holds the validated data.

use super::ctx::Ctx;
use super::{box_subset, fmt_box, fmt_vec, to_box};
use crate::eval::{Dynamics, MAXD};
use crate::expr;
use crate::interval::I;
use crate::linalg;
use crate::net::Net;
use crate::schema::{Certificate, FixedPoint, LeafKind, Node};

fn mat(name: &str, v: &[Vec<f64>], r: usize, c: usize) -> Result<Vec<f64>, String> {
    if v.len() != r || v.iter().any(|row| row.len() != c) {
        return Err(format!("{name} must be {r}×{c}"));
    }
    Ok(v.iter().flatten().copied().collect())
}

fn boxes_ordered(name: &str, bx: &[[f64; 2]]) -> Result<(), String> {
    for (i, r) in bx.iter().enumerate() {
        if !(r[0] <= r[1]) {
            return Err(format!("{name}[{i}] = [{}, {}] is empty", r[0], r[1]));
        }
    }
    Ok(())
}

/// Step 2; returns the context for the later steps.
pub(super) fn check(cert: &Certificate, facts: &mut Vec<String>) -> Result<Ctx, String> {
    let model = &cert.model;
    // The system.
    let sys = &model.system;
    let (n, m) = (sys.states.len(), sys.inputs.len());
    if n == 0 {
        return Err("model.system: needs at least one state".into());
    }
    if n + m > MAXD {
        return Err(format!(
            "model.system: n + m = {} exceeds this checker's limit of {MAXD}",
            n + m
        ));
    }
    let vars: Vec<String> = sys.states.iter().chain(&sys.inputs).cloned().collect();
    for (i, v) in vars.iter().enumerate() {
        if vars[..i].contains(v) {
            return Err(format!("model.system: name '{v}' is used twice"));
        }
        if sys.params.contains_key(v) {
            return Err(format!("model.system.params.{v} shadows a state or input"));
        }
    }
    if sys.dynamics.len() != n {
        return Err(format!(
            "model.system.dynamics has {} expressions for {n} states",
            sys.dynamics.len()
        ));
    }
    let mut exprs = Vec::new();
    for (i, src) in sys.dynamics.iter().enumerate() {
        exprs.push(
            expr::parse(src, &vars, &sys.params)
                .map_err(|e| format!("model.system.dynamics[{i}]: {e}"))?,
        );
    }
    if sys.input_box.len() != m {
        return Err(format!(
            "model.system.input_box has {} intervals for {m} inputs",
            sys.input_box.len()
        ));
    }
    if sys.domain.len() != n {
        return Err(format!(
            "model.system.domain has {} intervals for {n} states",
            sys.domain.len()
        ));
    }
    boxes_ordered("model.system.input_box", &sys.input_box)?;
    boxes_ordered("model.system.domain", &sys.domain)?;
    let dom = to_box(&sys.domain);
    let ubox = to_box(&sys.input_box);
    let (mx, mu) = match &sys.equilibrium {
        Some(e) => (e.x.clone(), e.u.clone()),
        None => (vec![0.0; n], vec![0.0; m]),
    };
    let dynm = Dynamics { n, m, exprs };
    facts.push(format!(
        "system: {n} state{}, {} ({}), dynamics parsed, X = {}{}",
        if n == 1 { "" } else { "s" },
        match m {
            0 => "no inputs".to_string(),
            1 => "1 input".to_string(),
            _ => format!("{m} inputs"),
        },
        if m == 0 {
            "autonomous: x+ = f(x)"
        } else {
            "x+ = f(x, u)"
        },
        fmt_box(&dom),
        if m == 0 {
            String::new()
        } else {
            format!(", U = {}", fmt_box(&ubox))
        }
    ));

    // The theorem's numbers and their consistency with the model.
    let t = &cert.theorem;
    if t.x_eq.len() != n || t.u_eq.len() != m {
        return Err(format!("theorem: x_eq / u_eq must have {n} / {m} entries"));
    }
    if t.x_eq != mx || t.u_eq != mu {
        return Err(format!(
            "theorem: equilibrium x_eq = {}, u_eq = {} differs from the model's x = {}, u = {}",
            fmt_vec(&t.x_eq),
            fmt_vec(&t.u_eq),
            fmt_vec(&mx),
            fmt_vec(&mu)
        ));
    }
    let p = mat("theorem.p", &t.p, n, n)?;
    let k = mat("theorem.k", &t.k, m, n)?;
    if t.p != model.baseline.p {
        return Err("theorem.p differs from the model's baseline P".into());
    }
    if t.k != model.baseline.k {
        return Err("theorem.k differs from the model's baseline K".into());
    }
    for i in 0..n {
        for j in 0..i {
            if p[i * n + j].to_bits() != p[j * n + i].to_bits() {
                return Err(format!("theorem.p is not symmetric at ({i}, {j})"));
            }
        }
    }
    let pi: Vec<I> = p.iter().map(|&v| I::point(v)).collect();
    let chol = linalg::cholesky(&pi, n)
        .ok_or("theorem.p is not provably positive definite (interval Cholesky fails)")?;
    facts.push("P is symmetric and positive definite (interval Cholesky)".into());
    let req = |ok: bool, what: &str| -> Result<(), String> {
        if ok {
            Ok(())
        } else {
            Err(format!("theorem: requirement {what} fails"))
        }
    };
    req(t.kappa > 0.0 && t.kappa < 1.0, "0 < kappa < 1")?;
    req(t.c1 > 0.0 && t.c1 <= t.c2, "0 < c1 ≤ c2")?;
    req(t.delta_nu > 0.0, "delta_nu > 0")?;
    req(t.delta_omega > 0.0, "delta_omega > 0")?;
    req(t.omega1 <= t.omega2, "omega1 ≤ omega2")?;
    req(
        t.x_eq.iter().zip(&dom).all(|(x, d)| d.contains(*x)),
        "x_eq ∈ X",
    )?;
    req(
        t.u_eq.iter().zip(&ubox).all(|(u, d)| d.contains(*u)),
        "u_eq ∈ U",
    )?;
    // extension_layers: the largest layer of a C5 reach leaf.
    let layers = cert
        .conditions
        .c5
        .iter()
        .flat_map(|p| p.nodes.iter())
        .filter_map(|nd| match nd {
            Node::Leaf(l) if l.t == LeafKind::Reach => Some(l.k.unwrap_or(0)),
            _ => None,
        })
        .max()
        .unwrap_or(0);
    if t.extension_layers != layers {
        return Err(format!(
            "theorem: extension_layers = {} but the largest layer k of a C5 reach leaf is {layers}",
            t.extension_layers
        ));
    }

    // The centre box.
    if t.centre.len() != n {
        return Err(format!(
            "theorem.centre has {} intervals, expected {n}",
            t.centre.len()
        ));
    }
    boxes_ordered("theorem.centre", &t.centre)?;
    let centre = to_box(&t.centre);
    if !box_subset(&centre, &dom) {
        return Err(format!(
            "theorem: the centre box B̂ = {} is not inside X = {}",
            fmt_box(&centre),
            fmt_box(&dom)
        ));
    }
    let exact = matches!(t.fixed_point, FixedPoint::Exact);
    // The network's shapes are checked here but reported after the fixed-point proof (the order
    // of SCHEMA.md); the empty placeholder is never used.
    let (net, net_err) = match Net::from_spec(&model.network, n) {
        Ok(net) => (net, None),
        Err(e) => (
            Net {
                n,
                layers: vec![],
                w0f: vec![],
            },
            Some(e),
        ),
    };
    let ctx = Ctx {
        n,
        m,
        dynm,
        xs: t.x_eq.clone(),
        us: t.u_eq.clone(),
        p,
        pi,
        chol,
        k,
        centre,
        exact,
        dom,
        ubox,
        net,
        c1: t.c1,
        c2: t.c2,
        cm: t.c1,
        matrix: false,
        one_m_kappa: I::ONE - I::point(t.kappa),
        dnu: t.delta_nu,
        w1: t.omega1,
        w2: t.omega2,
        dw: t.delta_omega,
        local: Vec::new(),
    };

    // The fixed-point proof.
    match &t.fixed_point {
        FixedPoint::Exact => exact_fixed_point(&ctx, facts)?,
        FixedPoint::Krawczyk { y } => {
            let y = mat("theorem.fixed_point.y", y, n, n)?;
            krawczyk(&ctx, &y, facts)?;
            if !ctx.xs.iter().zip(&ctx.centre).all(|(x, b)| b.contains(*x)) {
                return Err(format!(
                    "theorem: x* = {} is not in the centre box B̂ = {}",
                    fmt_vec(&ctx.xs),
                    fmt_box(&ctx.centre)
                ));
            }
        }
    }

    // The network.
    if let Some(e) = net_err {
        return Err(e);
    }
    let widths: Vec<String> = ctx.net.layers.iter().map(|l| l.nout.to_string()).collect();
    facts.push(format!(
        "network {} → {} (ReLU MLP, hyper-interval embedding)",
        2 * n,
        widths.join(" → ")
    ));
    Ok(ctx)
}

/// `exact`: `B̂ = [x*, x*]` and `f(x*, u*) = x*` exactly in interval arithmetic.
fn exact_fixed_point(ctx: &Ctx, facts: &mut Vec<String>) -> Result<(), String> {
    let n = ctx.n;
    for i in 0..n {
        let b = ctx.centre[i];
        if !(b.lo == ctx.xs[i] && b.hi == ctx.xs[i]) {
            return Err(format!(
                "theorem: fixed_point \"exact\" needs the point centre box [x*, x*], but centre[{i}] = [{}, {}] and x*[{i}] = {}",
                b.lo, b.hi, ctx.xs[i]
            ));
        }
    }
    let xe: Vec<I> = ctx.xs.iter().map(|&v| I::point(v)).collect();
    let ue: Vec<I> = ctx.us.iter().map(|&v| I::point(v)).collect();
    let mut fe = vec![I::ZERO; n];
    ctx.dynm.eval_box(&xe, &ue, &mut fe);
    for i in 0..n {
        if !(fe[i].lo == ctx.xs[i] && fe[i].hi == ctx.xs[i]) {
            return Err(format!(
                "theorem: f(x_eq, u_eq)[{i}] ⊆ [{}, {}] is not exactly x_eq[{i}] = {} in interval arithmetic (fixed_point \"exact\")",
                fe[i].lo, fe[i].hi, ctx.xs[i]
            ));
        }
    }
    facts.push(format!(
        "fixed point: f(x*, u*) = x* exactly at x* = {}, u* = {}; x̂ = x*",
        fmt_vec(&ctx.xs),
        fmt_vec(&ctx.us)
    ));
    Ok(())
}

/// `krawczyk`: with `x̃` the checker's midpoint of `B̂` and `F(x) = g(x) − x`,
/// `K(B̂) = x̃ − Y·F([x̃]) + (I − Y·J_F(B̂))·(B̂ − x̃) ⊆ interior(B̂)` componentwise.
fn krawczyk(ctx: &Ctx, y: &[f64], facts: &mut Vec<String>) -> Result<(), String> {
    let n = ctx.n;
    let b = &ctx.centre;
    let xt: Vec<f64> = b.iter().map(|v| v.mid()).collect();
    let xti: Vec<I> = xt.iter().map(|&v| I::point(v)).collect();
    // F([x̃]) = g([x̃]) − [x̃].
    let ut = ctx.u_lin(&xti);
    let mut gx = vec![I::ZERO; n];
    ctx.dynm.eval_box(&xti, &ut, &mut gx);
    let fx: Vec<I> = (0..n).map(|i| gx[i] - xti[i]).collect();
    // J_F(B̂) = J_g(B̂) − I.
    let mut value = vec![I::ZERO; n];
    let mut jf = vec![I::ZERO; n * n];
    ctx.closed_loop_jacobian(b, &mut value, &mut jf);
    for i in 0..n {
        jf[i * n + i] = jf[i * n + i] - I::ONE;
    }
    if fx.iter().chain(&value).chain(&jf).any(|v| !v.is_finite()) {
        return Err(format!(
            "theorem: Krawczyk test fails: the closed loop or its Jacobian is not provably defined and bounded on B̂ = {}",
            fmt_box(b)
        ));
    }
    let mut kb = vec![I::ZERO; n];
    for i in 0..n {
        let mut s = xti[i];
        for j in 0..n {
            s = s - I::point(y[i * n + j]) * fx[j];
        }
        for k in 0..n {
            let mut c = if i == k { I::ONE } else { I::ZERO };
            for j in 0..n {
                c = c - I::point(y[i * n + j]) * jf[j * n + k];
            }
            s = s + c * (b[k] - xti[k]);
        }
        kb[i] = s;
    }
    for i in 0..n {
        if !(kb[i].lo > b[i].lo && kb[i].hi < b[i].hi) {
            return Err(format!(
                "theorem: Krawczyk test fails: K(B̂)[{i}] ⊆ [{:e}, {:e}] is not inside the interior of B̂[{i}] = [{:e}, {:e}] (K(B̂) = {})",
                kb[i].lo,
                kb[i].hi,
                b[i].lo,
                b[i].hi,
                fmt_box(&kb)
            ));
        }
    }
    let width = b.iter().map(|v| v.width_up()).fold(0.0, f64::max);
    facts.push(format!(
        "fixed point: Krawczyk K(B̂) = {} ⊆ interior(B̂), B̂ = {} (width {width:.1e}) ∋ x* = {}: B̂ holds exactly one equilibrium x̂ of the closed loop",
        fmt_box(&kb),
        fmt_box(b),
        fmt_vec(&ctx.xs)
    ));
    Ok(())
}
