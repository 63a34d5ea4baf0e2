//! Verification of a certificate against `certs/SCHEMA.md`, in a fixed order, stopping at the
//! first claim that does not re-verify. Guarantee: `accepted` only if every item re-verified with
//! the checker's own arithmetic; hints in the certificate (methods, witnesses, flags) are only
//! ever inputs to checks, never reasons to skip one.

use crate::eval;
use crate::expr::{self, Expr};
use crate::iv::{self, I};
use crate::linalg;
use crate::net::{self, Net};
use crate::schema::{Certificate, Leaf, Node, Partition};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;

/// The outcome of checking one certificate.
#[derive(Clone, Debug)]
pub struct Report {
    pub accepted: bool,
    /// The first failing item (when rejected).
    pub failure: Option<String>,
    /// What was proved, in words with numbers (when accepted).
    pub facts: Vec<String>,
    pub leaves_checked: u64,
}

impl Report {
    pub fn to_json(&self) -> String {
        let esc = |s: &str| {
            s.replace('\\', "\\\\")
                .replace('"', "\\\"")
                .replace('\n', "\\n")
        };
        let facts: Vec<String> = self
            .facts
            .iter()
            .map(|f| format!("\"{}\"", esc(f)))
            .collect();
        format!(
            "{{\"accepted\":{},\"failure\":{},\"leaves_checked\":{},\"facts\":[{}]}}",
            self.accepted,
            self.failure
                .as_ref()
                .map_or("null".to_string(), |f| format!("\"{}\"", esc(f))),
            self.leaves_checked,
            facts.join(",")
        )
    }
}

/// Read and check a certificate file. `Err` means unreadable input (exit code 2); a
/// certificate that parses but contains a non-finite number is *rejected*, not unreadable.
pub fn check_file(path: &Path) -> Result<Report, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    match serde_json::from_str::<Certificate>(&text) {
        Ok(cert) => Ok(check(&cert)),
        Err(e) => {
            // JSON has no NaN or infinities: such tokens (or overflowing numbers) mean a
            // certificate with a non-finite number, which is a false claim, not a reading error.
            let msg = e.to_string();
            let nonfinite = ["NaN", "Infinity", "-Infinity"]
                .iter()
                .any(|t| text.contains(t))
                || msg.contains("out of range");
            if nonfinite {
                Ok(Report {
                    accepted: false,
                    failure: Some(format!("non-finite number in the certificate ({msg})")),
                    facts: Vec::new(),
                    leaves_checked: 0,
                })
            } else {
                Err(format!("{}: not a certificate: {msg}", path.display()))
            }
        }
    }
}

/// Check a parsed certificate.
pub fn check(cert: &Certificate) -> Report {
    let mut leaves = 0u64;
    match check_all(cert, &mut leaves) {
        Ok(facts) => Report {
            accepted: true,
            failure: None,
            facts,
            leaves_checked: leaves,
        },
        Err(f) => Report {
            accepted: false,
            failure: Some(f),
            facts: Vec::new(),
            leaves_checked: leaves,
        },
    }
}

struct Ctx {
    n: usize,
    m: usize,
    exprs: Vec<Expr>,
    dom: Vec<I>,
    ubox: Vec<I>,
    x_eq: Vec<f64>,
    u_eq: Vec<f64>,
    p: Vec<Vec<f64>>,
    k: Vec<Vec<f64>>,
    net: Net,
}

fn fmt_box(b: &[I]) -> String {
    let parts: Vec<String> = b
        .iter()
        .map(|x| format!("[{:.6}, {:.6}]", x.lo, x.hi))
        .collect();
    parts.join("×")
}

impl Ctx {
    /// `f` and its Jacobians over boxes: (values, J_x row-major n×n, J_u n×m).
    fn dynamics(&self, x: &[I], u: &[I]) -> (Vec<I>, Vec<I>, Vec<I>) {
        let vars: Vec<I> = x.iter().chain(u).copied().collect();
        let mut fv = Vec::with_capacity(self.n);
        let mut jx = Vec::with_capacity(self.n * self.n);
        let mut ju = Vec::with_capacity(self.n * self.m);
        for e in &self.exprs {
            let (v, g) = eval::with_grad(e, &vars);
            fv.push(v);
            jx.extend_from_slice(&g[..self.n]);
            ju.extend_from_slice(&g[self.n..]);
        }
        (fv, jx, ju)
    }

    fn image(&self, x: &[I], u: &[I]) -> Vec<I> {
        let vars: Vec<I> = x.iter().chain(u).copied().collect();
        self.exprs.iter().map(|e| eval::value(e, &vars)).collect()
    }

    /// `ν` of deviations `e` by the formula of SCHEMA.md.
    fn nu_dev(&self, e: &[I]) -> I {
        let n = self.n;
        let mut s = iv::pt(0.0);
        for i in 0..n {
            s = iv::add(s, iv::mul(iv::sq(e[i]), iv::pt(self.p[i][i])));
        }
        for i in 0..n {
            for j in i + 1..n {
                s = iv::add(
                    s,
                    iv::mul(
                        iv::mul(e[i], e[j]),
                        iv::mul(iv::pt(self.p[i][j]), iv::pt(2.0)),
                    ),
                );
            }
        }
        s
    }

    fn dev(&self, b: &[I]) -> Vec<I> {
        b.iter()
            .zip(&self.x_eq)
            .map(|(x, c)| iv::sub(*x, iv::pt(*c)))
            .collect()
    }

    fn nu(&self, b: &[I]) -> I {
        self.nu_dev(&self.dev(b))
    }

    /// `u* + K(B − x*)`.
    fn feedback(&self, b: &[I]) -> Vec<I> {
        let e = self.dev(b);
        (0..self.m)
            .map(|i| {
                e.iter()
                    .zip(&self.k[i])
                    .fold(iv::pt(self.u_eq[i]), |s, (ej, kij)| {
                        iv::add(s, iv::mul(iv::pt(*kij), *ej))
                    })
            })
            .collect()
    }

    /// `2 P e` for deviations `e`.
    fn two_p(&self, e: &[I]) -> Vec<I> {
        (0..self.n)
            .map(|i| {
                let s = (0..self.n).fold(iv::pt(0.0), |s, j| {
                    iv::add(s, iv::mul(iv::pt(self.p[i][j]), e[j]))
                });
                iv::mul(iv::pt(2.0), s)
            })
            .collect()
    }

    /// Upper bound of `ν(f(x, u(x))) − a·ν(x)` over `b` where `u(x)` is the constant `u` or the
    /// feedback (`u = None`): the tighter of the natural extension and the mean-value form.
    fn nu_change_sup(&self, b: &[I], u: Option<&[f64]>, a: I) -> f64 {
        let n = self.n;
        let ub: Vec<I> = match u {
            Some(u) => u.iter().map(|v| iv::pt(*v)).collect(),
            None => self.feedback(b),
        };
        let (fb, jx, ju) = self.dynamics(b, &ub);
        let natural = iv::sub(self.nu_dev(&self.dev(&fb)), iv::mul(a, self.nu(b))).hi;
        // Closed-loop Jacobian of x ↦ f(x, u(x)).
        let jcl: Vec<I> = match u {
            Some(_) => jx,
            None => {
                let mut j = jx;
                for r in 0..n {
                    for c in 0..n {
                        for q in 0..self.m {
                            j[r * n + c] = iv::add(
                                j[r * n + c],
                                iv::mul(ju[r * self.m + q], iv::pt(self.k[q][c])),
                            );
                        }
                    }
                }
                j
            }
        };
        let c: Vec<f64> = b.iter().map(|x| net::centre(*x)).collect();
        let ci: Vec<I> = c.iter().map(|v| iv::pt(*v)).collect();
        let uc: Vec<I> = match u {
            Some(u) => u.iter().map(|v| iv::pt(*v)).collect(),
            None => self.feedback(&ci),
        };
        let fc = self.image(&ci, &uc);
        let hc = iv::sub(self.nu_dev(&self.dev(&fc)), iv::mul(a, self.nu(&ci)));
        // ∇ = J_clᵀ 2P(f − x*) − a·2P(x − x*), over the box.
        let pf = self.two_p(&self.dev(&fb));
        let px = self.two_p(&self.dev(b));
        let mut mv = hc;
        for j in 0..n {
            let mut g = iv::neg(iv::mul(a, px[j]));
            for r in 0..n {
                g = iv::add(g, iv::mul(jcl[r * n + j], pf[r]));
            }
            mv = iv::add(mv, iv::mul(g, iv::sub(b[j], ci[j])));
        }
        natural.min(mv.hi)
    }
}

fn walk(part: &Partition, name: &str) -> Result<Vec<(Vec<I>, Leaf)>, String> {
    let region: Vec<I> = part.region.iter().map(|r| iv::mk(r[0], r[1])).collect();
    if part
        .region
        .iter()
        .any(|r| !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]))
    {
        return Err(format!(
            "condition {name}: region is not a finite non-empty box"
        ));
    }
    let mut out = Vec::new();
    let mut stack = vec![region];
    let mut i = 0usize;
    while let Some(b) = stack.pop() {
        let node = part
            .nodes
            .get(i)
            .ok_or_else(|| format!("condition {name}: the partition tree ends early (after {i} nodes): a leaf is missing"))?;
        i += 1;
        match node {
            Node::Split(d) => {
                let d = *d;
                if d >= b.len() {
                    return Err(format!(
                        "condition {name}, node {}: split dimension {d} out of range",
                        i - 1
                    ));
                }
                let mid = 0.5 * (b[d].lo + b[d].hi);
                if !(b[d].lo < mid && mid < b[d].hi) {
                    return Err(format!(
                        "condition {name}, node {}: split point not strictly inside",
                        i - 1
                    ));
                }
                let mut lo = b.clone();
                let mut hi = b;
                lo[d].hi = mid;
                hi[d].lo = mid;
                stack.push(hi);
                stack.push(lo);
            }
            Node::Leaf(l) => out.push((b, l.clone())),
        }
    }
    if i != part.nodes.len() {
        return Err(format!(
            "condition {name}: {} nodes after the end of the tree",
            part.nodes.len() - i
        ));
    }
    Ok(out)
}

/// Run `f` on every leaf in parallel; return the first failure in leaf order.
fn par_leaves<F>(leaves: &[(Vec<I>, Leaf)], f: F) -> Result<(), String>
where
    F: Fn(usize, &[I], &Leaf) -> Result<(), String> + Sync,
{
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(16);
    let chunk = leaves.len().div_ceil(threads).max(1);
    let results: Vec<Option<(usize, String)>> = std::thread::scope(|s| {
        let handles: Vec<_> = leaves
            .chunks(chunk)
            .enumerate()
            .map(|(ci, part)| {
                let f = &f;
                s.spawn(move || {
                    for (k, (b, l)) in part.iter().enumerate() {
                        let idx = ci * chunk + k;
                        if let Err(e) = f(idx, b, l) {
                            return Some((idx, e));
                        }
                    }
                    None
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("checker thread"))
            .collect()
    });
    match results.into_iter().flatten().min_by_key(|(i, _)| *i) {
        Some((_, e)) => Err(e),
        None => Ok(()),
    }
}

fn counts(leaves: &[(Vec<I>, Leaf)]) -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for (_, l) in leaves {
        *m.entry(l.t.clone()).or_insert(0) += 1;
    }
    m
}

fn matrix_ok(a: &[Vec<f64>], rows: usize, cols: usize) -> bool {
    a.len() == rows
        && a.iter()
            .all(|r| r.len() == cols && r.iter().all(|v| v.is_finite()))
}

fn check_all(cert: &Certificate, leaves_checked: &mut u64) -> Result<Vec<String>, String> {
    if cert.format != "dosverify-certificate" {
        return Err(format!(
            "format is '{}', expected 'dosverify-certificate'",
            cert.format
        ));
    }
    if cert.schema_version != crate::schema::CERT_SCHEMA_VERSION {
        return Err(format!(
            "schema_version {} is not supported",
            cert.schema_version
        ));
    }
    // Model hash.
    let bytes =
        serde_json::to_vec(&cert.model).map_err(|e| format!("model does not serialize: {e}"))?;
    let hash: String = Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    if hash != cert.model_sha256 {
        return Err(format!(
            "model_sha256 {} does not match the embedded model ({hash})",
            cert.model_sha256
        ));
    }
    // System.
    let sys = &cert.model.system;
    let (n, m) = (sys.states.len(), sys.inputs.len());
    if n == 0
        || m == 0
        || sys.dynamics.len() != n
        || sys.domain.len() != n
        || sys.input_box.len() != m
    {
        return Err("system: inconsistent dimensions".into());
    }
    let vars: Vec<String> = sys.states.iter().chain(&sys.inputs).cloned().collect();
    let mut exprs = Vec::new();
    for (i, src) in sys.dynamics.iter().enumerate() {
        exprs.push(
            expr::parse(src, &vars, &sys.params)
                .map_err(|e| format!("system dynamics[{i}]: {e}"))?,
        );
    }
    let to_box = |v: &[[f64; 2]], what: &str| -> Result<Vec<I>, String> {
        v.iter()
            .map(|[a, b]| {
                if a.is_finite() && b.is_finite() && a <= b {
                    Ok(iv::mk(*a, *b))
                } else {
                    Err(format!("system {what}: not a finite box"))
                }
            })
            .collect()
    };
    let dom = to_box(&sys.domain, "domain")?;
    let ubox = to_box(&sys.input_box, "input_box")?;
    let (x_eq, u_eq) = match &sys.equilibrium {
        Some(e) => (e.x.clone(), e.u.clone()),
        None => (vec![0.0; n], vec![0.0; m]),
    };
    let th = &cert.theorem;
    if th.x_eq != x_eq || th.u_eq != u_eq {
        return Err("theorem: x_eq / u_eq differ from the model's equilibrium".into());
    }
    if !x_eq.iter().zip(&dom).all(|(x, d)| d.lo < *x && *x < d.hi) {
        return Err("theorem: x_eq is not in the interior of X".into());
    }
    if !u_eq.iter().zip(&ubox).all(|(u, b)| b.has(*u)) {
        return Err("theorem: u_eq is not in U".into());
    }
    if !matrix_ok(&th.p, n, n) || !matrix_ok(&th.k, m, n) {
        return Err("theorem: P must be n×n and K m×n, finite".into());
    }
    if th.p != cert.model.baseline.p || th.k != cert.model.baseline.k {
        return Err("theorem: P or K differ from the model's baseline".into());
    }
    for i in 0..n {
        for j in 0..n {
            if th.p[i][j].to_bits() != th.p[j][i].to_bits() {
                return Err(format!("theorem: P is not symmetric (entry {i},{j})"));
            }
        }
    }
    let nums = [
        th.c1,
        th.kappa,
        th.c2,
        th.delta_nu,
        th.omega1,
        th.omega2,
        th.delta_omega,
    ];
    if nums.iter().any(|v| !v.is_finite()) {
        return Err("theorem: non-finite number".into());
    }
    if !(th.kappa > 0.0 && th.kappa < 1.0) {
        return Err(format!("theorem: κ = {} not in (0, 1)", th.kappa));
    }
    if !(th.c1 > 0.0 && th.c1 <= th.c2) {
        return Err(format!(
            "theorem: need 0 < c1 ≤ c2 (c1 = {}, c2 = {})",
            th.c1, th.c2
        ));
    }
    if !(th.delta_nu > 0.0 && th.delta_omega > 0.0) {
        return Err("theorem: δν and δω must be positive".into());
    }
    if !(th.omega1 <= th.omega2) {
        return Err(format!("theorem: ω1 = {} > ω2 = {}", th.omega1, th.omega2));
    }
    let pl = linalg::cholesky(&linalg::to_i(&th.p))
        .ok_or("theorem: P is not positive definite (interval Cholesky fails)")?;
    let net = Net::new(&cert.model.network, n).map_err(|e| format!("model network: {e}"))?;
    let ctx = Ctx {
        n,
        m,
        exprs,
        dom: dom.clone(),
        ubox,
        x_eq: x_eq.clone(),
        u_eq: u_eq.clone(),
        p: th.p.clone(),
        k: th.k.clone(),
        net,
    };
    // Exact equilibrium.
    let xe: Vec<I> = x_eq.iter().map(|v| iv::pt(*v)).collect();
    let ue: Vec<I> = u_eq.iter().map(|v| iv::pt(*v)).collect();
    let fe = ctx.image(&xe, &ue);
    if !fe.iter().zip(&x_eq).all(|(f, x)| f.lo == *x && f.hi == *x) {
        return Err("f(x*, u*) = x* does not hold exactly in interval arithmetic".into());
    }
    let inv_diag = linalg::inverse_diag_upper(&pl);

    // Region checks for C1/C2.
    let region_of =
        |p: &Partition| -> Vec<I> { p.region.iter().map(|r| iv::mk(r[0], r[1])).collect() };
    let covers_ellipsoid = |r: &[I], c: f64, name: &str| -> Result<(), String> {
        for i in 0..n {
            let hw = iv::sqrt(iv::mul(iv::pt(c), iv::pt(inv_diag[i]))).hi;
            let lo = iv::sub(iv::pt(x_eq[i]), iv::pt(hw)).lo;
            let hi = iv::add(iv::pt(x_eq[i]), iv::pt(hw)).hi;
            if !(r[i].lo <= lo && hi <= r[i].hi) {
                return Err(format!("condition {name}: region does not contain the bounding box of the ellipsoid in dimension {i}"));
            }
            if !r[i].within(&dom[i]) {
                return Err(format!(
                    "condition {name}: region is not inside X in dimension {i}"
                ));
            }
        }
        Ok(())
    };

    // C1.
    let c1p = &cert.conditions.c1;
    let r1 = region_of(&c1p.partition);
    if r1.len() != n || c1p.local_radius.len() != n {
        return Err("condition C1: wrong dimensions".into());
    }
    covers_ellipsoid(&r1, th.c1, "C1")?;
    let lbox: Vec<I> = (0..n)
        .map(|i| {
            let r = c1p.local_radius[i];
            iv::mk(
                iv::sub(iv::pt(x_eq[i]), iv::pt(r)).lo,
                iv::add(iv::pt(x_eq[i]), iv::pt(r)).hi,
            )
        })
        .collect();
    if c1p
        .local_radius
        .iter()
        .any(|r| !(r.is_finite() && *r >= 0.0))
    {
        return Err("condition C1: local radius must be finite and non-negative".into());
    }
    check_local(&ctx, &lbox, th.kappa)?;
    let leaves1 = walk(&c1p.partition, "C1")?;
    par_leaves(&leaves1, |idx, b, l| {
        let fail = |msg: String| {
            Err(format!(
                "condition C1, leaf {idx} (box {}): {msg}",
                fmt_box(b)
            ))
        };
        match l.t.as_str() {
            "excluded" | "unknown" | "refuted" => {
                let nu = ctx.nu(b);
                if nu.lo > th.c1 {
                    Ok(())
                } else {
                    fail(format!(
                        "ν lower bound {:.6e} is not above c1 = {:.6e}",
                        nu.lo, th.c1
                    ))
                }
            }
            "local" => {
                if b.iter().zip(&lbox).all(|(x, l)| x.within(l)) {
                    Ok(())
                } else {
                    fail("not inside the local box".into())
                }
            }
            "proved" => {
                let ub = ctx.feedback(b);
                if !ub.iter().zip(&ctx.ubox).all(|(u, bx)| u.within(bx)) {
                    return fail("u* + K(x − x*) leaves U".into());
                }
                let s = ctx.nu_change_sup(b, None, iv::sub(iv::pt(1.0), iv::pt(th.kappa)));
                if s <= 0.0 {
                    Ok(())
                } else {
                    fail(format!("upper bound of ν(f) − (1−κ)ν is {s:.3e} > 0"))
                }
            }
            t => fail(format!("leaf kind '{t}' is not allowed")),
        }
    })?;
    *leaves_checked += leaves1.len() as u64;

    // C2.
    let c2p = &cert.conditions.c2;
    let r2 = region_of(c2p);
    if r2.len() != n {
        return Err("condition C2: wrong dimensions".into());
    }
    covers_ellipsoid(&r2, th.c2, "C2")?;
    let leaves2 = walk(c2p, "C2")?;
    par_leaves(&leaves2, |idx, b, l| {
        let fail = |msg: String| {
            Err(format!(
                "condition C2, leaf {idx} (box {}): {msg}",
                fmt_box(b)
            ))
        };
        match l.t.as_str() {
            "excluded" | "unknown" | "refuted" => {
                let nu = ctx.nu(b);
                if nu.lo > th.c2 || nu.hi < th.c1 {
                    Ok(())
                } else {
                    fail(format!(
                        "ν ∈ [{:.6e}, {:.6e}] meets the annulus [c1, c2]",
                        nu.lo, nu.hi
                    ))
                }
            }
            "proved" => {
                let u = witness(l, &ctx).map_err(|e| format!("condition C2, leaf {idx}: {e}"))?;
                let ui: Vec<I> = u.iter().map(|v| iv::pt(*v)).collect();
                let img = ctx.image(b, &ui);
                if !img.iter().zip(&ctx.dom).all(|(y, d)| y.within(d)) {
                    return fail("f(B, u) is not inside X".into());
                }
                let s = ctx.nu_change_sup(b, Some(&u), iv::pt(1.0));
                if s <= -th.delta_nu {
                    Ok(())
                } else {
                    fail(format!(
                        "upper bound {s:.3e} of ν(f) − ν > −δν = {:.3e}",
                        -th.delta_nu
                    ))
                }
            }
            t => fail(format!("leaf kind '{t}' is not allowed")),
        }
    })?;
    *leaves_checked += leaves2.len() as u64;

    // C3 and C4 regions are X exactly.
    for (name, p) in [("C3", &cert.conditions.c3), ("C4", &cert.conditions.c4)] {
        let r = region_of(p);
        if r.len() != n
            || !r
                .iter()
                .zip(&dom)
                .all(|(a, b)| a.lo == b.lo && a.hi == b.hi)
        {
            return Err(format!("condition {name}: region is not X"));
        }
    }
    let leaves3 = walk(&cert.conditions.c3, "C3")?;
    par_leaves(&leaves3, |idx, b, l| {
        let fail = |msg: String| {
            Err(format!(
                "condition C3, leaf {idx} (box {}): {msg}",
                fmt_box(b)
            ))
        };
        match l.t.as_str() {
            "proved" => {
                let nu = ctx.nu(b);
                if nu.hi <= th.c2 {
                    Ok(())
                } else {
                    fail(format!("ν upper bound {:.6e} > c2 = {:.6e}", nu.hi, th.c2))
                }
            }
            "excluded" | "unknown" | "refuted" => {
                let w = ctx.net.range(b);
                if w.lo > th.omega1 {
                    Ok(())
                } else {
                    fail(format!(
                        "ω lower bound {:.6e} is not above ω1 = {:.6e}",
                        w.lo, th.omega1
                    ))
                }
            }
            t => fail(format!("leaf kind '{t}' is not allowed")),
        }
    })?;
    *leaves_checked += leaves3.len() as u64;

    let leaves4 = walk(&cert.conditions.c4, "C4")?;
    par_leaves(&leaves4, |idx, b, l| {
        let fail = |msg: String| {
            Err(format!(
                "condition C4, leaf {idx} (box {}): {msg}",
                fmt_box(b)
            ))
        };
        let w = ctx.net.range(b);
        if l.d == Some(true) && !(w.hi <= th.omega2) {
            return fail(format!(
                "marked inside {{ω ≤ ω2}} but ω upper bound {:.6e} > ω2 = {:.6e}",
                w.hi, th.omega2
            ));
        }
        match l.t.as_str() {
            "excluded" | "unknown" | "refuted" => {
                if w.lo > th.omega2 || w.hi < th.omega1 {
                    Ok(())
                } else {
                    fail(format!(
                        "ω ∈ [{:.6e}, {:.6e}] meets the band [ω1, ω2] = [{:.6e}, {:.6e}]",
                        w.lo, w.hi, th.omega1, th.omega2
                    ))
                }
            }
            "proved" => {
                let u = witness(l, &ctx).map_err(|e| format!("condition C4, leaf {idx}: {e}"))?;
                let ui: Vec<I> = u.iter().map(|v| iv::pt(*v)).collect();
                let (fb, jx, _) = ctx.dynamics(b, &ui);
                if !fb.iter().zip(&ctx.dom).all(|(y, d)| y.within(d)) {
                    return fail("f(B, u) is not inside X".into());
                }
                let c: Vec<I> = b.iter().map(|x| iv::pt(net::centre(*x))).collect();
                let fc = ctx.image(&c, &ui);
                let s = net::step_sup(&ctx.net, b, &fb, &jx, &fc);
                if s <= -th.delta_omega {
                    Ok(())
                } else {
                    fail(format!(
                        "upper bound {s:.3e} of ω(f) − ω > −δω = {:.3e}",
                        -th.delta_omega
                    ))
                }
            }
            t => fail(format!("leaf kind '{t}' is not allowed")),
        }
    })?;
    *leaves_checked += leaves4.len() as u64;

    // Summary.
    let s = &cert.summary;
    if s.omega1 != th.omega1 || s.omega2 != th.omega2 || s.c1 != th.c1 || s.c2 != th.c2 {
        return Err("summary: levels differ from the theorem's".into());
    }
    let vol_x = iv::volume_lower(&dom);
    let vol_x_up = dom
        .iter()
        .fold(1.0f64, |v, d| (v * (d.hi - d.lo)).next_up());
    let mut vol_d = 0.0f64;
    for (b, l) in &leaves4 {
        if l.d == Some(true) {
            vol_d = (vol_d + iv::volume_lower(b)).next_down().max(0.0);
        }
    }
    let frac = (vol_d / vol_x_up).next_down().max(0.0);
    if !(s.certified_volume_fraction.is_finite() && s.certified_volume_fraction <= frac) {
        return Err(format!(
            "summary: certified_volume_fraction {} exceeds the verified lower bound {frac}",
            s.certified_volume_fraction
        ));
    }
    let _ = vol_x;
    for (name, leaves) in [
        ("c1", &leaves1),
        ("c2", &leaves2),
        ("c3", &leaves3),
        ("c4", &leaves4),
    ] {
        let c = counts(leaves);
        let get = |k: &str| c.get(k).copied().unwrap_or(0);
        let cs = s
            .conditions
            .get(name)
            .ok_or_else(|| format!("summary: condition {name} missing"))?;
        let status = if get("refuted") > 0 {
            "refuted"
        } else if get("unknown") > 0 {
            "partial"
        } else {
            "proved"
        };
        if cs.proved != get("proved") + get("local")
            || cs.excluded != get("excluded")
            || cs.unknown != get("unknown")
            || cs.refuted != get("refuted")
            || cs.status != status
        {
            return Err(format!(
                "summary: counts or status of {name} do not match its leaves"
            ));
        }
    }
    let steps4 = ((th.omega2 - th.omega1) / th.delta_omega).ceil();
    let steps2 = ((th.c2 - th.c1) / th.delta_nu).ceil();
    Ok(vec![
        format!("P ≻ 0 (interval Cholesky); f(x*, u*) = x* exactly; model hash {}", &hash[..16]),
        format!(
            "C1: on E_c1 = {{ν ≤ {:.6}}} ⊆ X the feedback u* + K(x−x*) stays in U and ν(f) ≤ (1−{})·ν ({} leaves; local box radius {:?})",
            th.c1, th.kappa, leaves1.len(), c1p.local_radius
        ),
        format!(
            "C2: on {:.6} ≤ ν ≤ {:.6} a witness in U keeps f in X and decreases ν by {:.1e} ({} leaves)",
            th.c1, th.c2, th.delta_nu, leaves2.len()
        ),
        format!("C3: ω(x) ≤ {:.6} ⇒ ν(x) ≤ {:.6} on X ({} leaves)", th.omega1, th.c2, leaves3.len()),
        format!(
            "C4: on {:.6} ≤ ω ≤ {:.6} a witness in U keeps f in X and decreases ω by {:.1e} ({} leaves)",
            th.omega1, th.omega2, th.delta_omega, leaves4.len()
        ),
        format!(
            "Hence every x in D = {{x ∈ X : ω(x) ≤ {:.6}}} ∪ {{ν ≤ {:.6}}} is steered to x* with inputs in U and states in X, entering E_c1 within {} steps; vol(D) ≥ {:.4} · vol(X)",
            th.omega2,
            th.c2,
            steps4 + steps2,
            frac
        ),
    ])
}

fn witness(l: &Leaf, ctx: &Ctx) -> Result<Vec<f64>, String> {
    let u = l.u.as_ref().ok_or("proved leaf without a witness")?;
    if u.len() != ctx.m || u.iter().any(|v| !v.is_finite()) {
        return Err("witness has the wrong dimension or is not finite".into());
    }
    if !u.iter().zip(&ctx.ubox).all(|(v, b)| b.has(*v)) {
        return Err(format!("witness {u:?} is outside U"));
    }
    Ok(u.clone())
}

/// C1's local argument on the box `L` (SCHEMA.md).
fn check_local(ctx: &Ctx, lbox: &[I], kappa: f64) -> Result<(), String> {
    let n = ctx.n;
    if !lbox.iter().zip(&ctx.dom).all(|(l, d)| l.within(d)) {
        return Err("condition C1: local box is not inside X".into());
    }
    let ul = ctx.feedback(lbox);
    if !ul.iter().zip(&ctx.ubox).all(|(u, b)| u.within(b)) {
        return Err("condition C1: u* + K(L − x*) is not inside U on the local box".into());
    }
    let (_, jx, ju) = ctx.dynamics(lbox, &ul);
    let mut mm = vec![vec![iv::pt(0.0); n]; n];
    for r in 0..n {
        for c in 0..n {
            let mut v = jx[r * n + c];
            for q in 0..ctx.m {
                v = iv::add(v, iv::mul(ju[r * ctx.m + q], iv::pt(ctx.k[q][c])));
            }
            mm[r][c] = v;
        }
    }
    let ac: Vec<Vec<f64>> = mm
        .iter()
        .map(|r| r.iter().map(|x| net::centre(*x)).collect())
        .collect();
    let rad: Vec<Vec<I>> = mm
        .iter()
        .zip(&ac)
        .map(|(r, a)| {
            r.iter()
                .zip(a)
                .map(|(x, c)| {
                    let d = iv::sub(iv::pt(x.hi), iv::pt(*c))
                        .hi
                        .max(iv::sub(iv::pt(*c), iv::pt(x.lo)).hi);
                    iv::pt(d)
                })
                .collect()
        })
        .collect();
    let delta = linalg::frobenius_upper(&rad);
    let p = linalg::to_i(&ctx.p);
    let aci = linalg::to_i(&ac);
    let pa = linalg::matmul(&p, &aci);
    let beta = iv::add(
        iv::mul(
            iv::mul(iv::pt(2.0), iv::pt(linalg::frobenius_upper(&pa))),
            iv::pt(delta),
        ),
        iv::mul(iv::pt(linalg::frobenius_upper(&p)), iv::sq(iv::pt(delta))),
    )
    .hi;
    let apa = linalg::matmul(&linalg::transpose(&aci), &pa);
    let s: Vec<Vec<I>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let mut v = iv::sub(
                        iv::mul(iv::sub(iv::pt(1.0), iv::pt(kappa)), p[i][j]),
                        apa[i][j],
                    );
                    if i == j {
                        v = iv::sub(v, iv::pt(beta));
                    }
                    v
                })
                .collect()
        })
        .collect();
    let sym: Vec<Vec<I>> = (0..n)
        .map(|i| (0..n).map(|j| iv::hull(s[i][j], s[j][i])).collect())
        .collect();
    if linalg::cholesky(&sym).is_none() {
        return Err(format!(
            "condition C1: local argument fails: (1−κ)P − A_cᵀPA_c − βI is not positive definite (β = {beta:.3e}, δ = {delta:.3e})"
        ));
    }
    Ok(())
}
