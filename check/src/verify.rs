//! Certificate verification: `check(&Certificate) -> Report` re-verifies every claim of a
//! certificate from its raw data, in a fixed order, and names the first claim that fails.
//! Guarantee: `accepted` is true only if every check below passed in the checker's own
//! outward-rounded arithmetic, so the theorem printed in `facts` holds (see certs/SCHEMA.md).
//!
//! Order: (1) format and schema versions; (2) every number finite; (3) the model hash;
//! (4) the system (parse, boxes); (5) the theorem's requirements and its consistency with the
//! model, `P ≻ 0`, `f(x*,u*) = x*` exactly; (6) network shapes; (7) the four partition trees;
//! (8) region checks; (9) C1's local argument; (10) every leaf of C1, C2, C3, C4 (in tree order;
//! the failing leaf with the smallest index is reported whatever the thread count); (11) the
//! summary. Hints (`m`) never make a check pass: all bounds are always available.

use crate::eval::{eval, Dual, Dynamics, FixedUImage, Scalar, MAXD};
use crate::expr;
use crate::interval::rnd::{add_down, add_up, div_down, div_up, mul_up, sqrt_up, sub_down, sub_up};
use crate::interval::{volume_down, volume_up, I};
use crate::linalg;
use crate::net::{h4_crown, h4_mean_value, H4Scratch, Net};
use crate::schema::{
    Certificate, ConditionSummary, Leaf, Node, Partition, CERT_SCHEMA_VERSION, MODEL_SCHEMA_VERSION,
};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The outcome of a check.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub accepted: bool,
    /// The first failing item, precisely named.
    pub failure: Option<String>,
    /// What was verified, in words with numbers (in check order).
    pub facts: Vec<String>,
    /// The theorem in words (only when accepted).
    pub theorem: Option<String>,
    /// Leaf counts per condition and per bound method that proved them; wall-clock seconds.
    pub stats: BTreeMap<String, f64>,
}

impl Report {
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// Human-readable text: ACCEPTED with the theorem, or REJECTED with the failing item.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        if self.accepted {
            s.push_str("ACCEPTED\n");
            if let Some(t) = &self.theorem {
                s.push_str(t);
                s.push('\n');
            }
            s.push_str("Verified:\n");
        } else {
            s.push_str("REJECTED\n");
            if let Some(f) = &self.failure {
                s.push_str(f);
                s.push('\n');
            }
            if !self.facts.is_empty() {
                s.push_str("Verified before the failure:\n");
            }
        }
        for f in &self.facts {
            s.push_str("  - ");
            s.push_str(f);
            s.push('\n');
        }
        s
    }
}

/// Read and check a certificate file. `Err` means unreadable or not a certificate (exit 2):
/// not JSON, a key twice in one object (`crate::json`), the wrong shape, or dynamics nested
/// beyond the parser's limit. A JSON `null` where a number belongs (how serde_json writes NaN
/// and ±inf) is a rejection.
pub fn check_file(path: &Path) -> Result<Report, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let value: serde_json::Value = crate::json::from_str_strict(&text).map_err(|e| match e {
        crate::json::JsonError::Serde(e) => format!("{}: not JSON: {e}", path.display()),
        dup => format!("{}: {dup}", path.display()),
    })?;
    match serde_json::from_value::<Certificate>(value.clone()) {
        Ok(cert) => {
            if let Some(e) = nesting_limit(&cert) {
                return Err(format!("{}: {e}", path.display()));
            }
            Ok(check(&cert))
        }
        Err(e) => {
            let mut at = None;
            find_null(&value, String::new(), &mut at);
            match at {
                Some(p) => Ok(Report {
                    accepted: false,
                    failure: Some(format!(
                        "non-finite number at {p} (JSON null: NaN and ±inf are written as null)"
                    )),
                    facts: vec![],
                    theorem: None,
                    stats: BTreeMap::new(),
                }),
                None => Err(format!("{}: not a certificate: {e}", path.display())),
            }
        }
    }
}

/// A dynamics expression nested deeper than `expr::MAX_NESTING` makes the file unreadable, like
/// JSON beyond serde_json's recursion limit (other parse errors are rejections at step 4).
fn nesting_limit(cert: &Certificate) -> Option<String> {
    let sys = &cert.model.system;
    let vars: Vec<String> = sys.states.iter().chain(&sys.inputs).cloned().collect();
    sys.dynamics.iter().enumerate().find_map(|(i, src)| {
        match expr::parse(src, &vars, &sys.params) {
            Err(e) if e.is_nesting_limit() => Some(format!(
                "field `model.system.dynamics[{i}]`: {e}\n{}",
                e.caret(src)
            )),
            _ => None,
        }
    })
}

fn find_null(v: &serde_json::Value, path: String, at: &mut Option<String>) {
    if at.is_some() {
        return;
    }
    match v {
        serde_json::Value::Null => {
            *at = Some(if path.is_empty() {
                "(top)".into()
            } else {
                path
            })
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                find_null(x, format!("{path}[{i}]"), at);
            }
        }
        serde_json::Value::Object(o) => {
            for (k, x) in o {
                // Informational free-form sections may hold nulls legitimately.
                let info = matches!(k.as_str(), "training" | "settings" | "certification")
                    || (k == "baseline" && path.ends_with("system"));
                if !info {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    find_null(x, p, at);
                }
            }
        }
        _ => {}
    }
}

/// Check a certificate held in memory.
pub fn check(cert: &Certificate) -> Report {
    let t0 = Instant::now();
    let mut facts = Vec::new();
    let mut stats = BTreeMap::new();
    let res = run(cert, &mut facts, &mut stats);
    stats.insert("seconds".into(), t0.elapsed().as_secs_f64());
    match res {
        Ok(words) => Report {
            accepted: true,
            failure: None,
            facts,
            theorem: Some(words),
            stats,
        },
        Err(msg) => Report {
            accepted: false,
            failure: Some(msg),
            facts,
            theorem: None,
            stats,
        },
    }
}

/// Lower-case hex SHA-256 of the compact serde_json serialization of the model.
pub fn model_sha256(model: &crate::schema::ModelFile) -> String {
    let bytes = serde_json::to_vec(model).unwrap_or_default();
    let d = Sha256::digest(&bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

fn fmt_vec(v: &[f64]) -> String {
    let s: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
    format!("[{}]", s.join(", "))
}

fn fmt_box(b: &[I]) -> String {
    let s: Vec<String> = b.iter().map(|x| format!("[{}, {}]", x.lo, x.hi)).collect();
    s.join(" × ")
}

fn to_box(v: &[[f64; 2]]) -> Vec<I> {
    v.iter().map(|p| I { lo: p[0], hi: p[1] }).collect()
}

fn box_subset(a: &[I], b: &[I]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.subset_of(*y))
}

struct Fin<'a> {
    first: &'a mut Option<String>,
}

impl Fin<'_> {
    fn f(&mut self, path: impl FnOnce() -> String, v: f64) {
        if self.first.is_none() && !v.is_finite() {
            *self.first = Some(format!("non-finite number at {}: {v}", path()));
        }
    }
    fn v(&mut self, path: &str, v: &[f64]) {
        for (i, x) in v.iter().enumerate() {
            self.f(|| format!("{path}[{i}]"), *x);
        }
    }
    fn m(&mut self, path: &str, v: &[Vec<f64>]) {
        for (i, r) in v.iter().enumerate() {
            self.v(&format!("{path}[{i}]"), r);
        }
    }
    fn b(&mut self, path: &str, v: &[[f64; 2]]) {
        for (i, r) in v.iter().enumerate() {
            self.v(&format!("{path}[{i}]"), r);
        }
    }
    fn part(&mut self, path: &str, p: &Partition) {
        self.b(&format!("{path}.region"), &p.region);
        for (i, nd) in p.nodes.iter().enumerate() {
            if let Node::Leaf(l) = nd {
                if let Some(u) = &l.u {
                    self.v(&format!("{path}.nodes[{i}].u"), u);
                }
                if let Some(x) = &l.x {
                    self.v(&format!("{path}.nodes[{i}].x"), x);
                }
            }
        }
    }
}

fn finiteness(c: &Certificate) -> Option<String> {
    let mut first = None;
    let mut f = Fin { first: &mut first };
    let m = &c.model;
    for (k, v) in &m.system.params {
        f.f(|| format!("model.system.params.{k}"), *v);
    }
    f.b("model.system.input_box", &m.system.input_box);
    f.b("model.system.domain", &m.system.domain);
    if let Some(eq) = &m.system.equilibrium {
        f.v("model.system.equilibrium.x", &eq.x);
        f.v("model.system.equilibrium.u", &eq.u);
    }
    f.f(|| "model.alpha.scale".into(), m.alpha.scale);
    let bl = &m.baseline;
    f.m("model.baseline.p", &bl.p);
    f.m("model.baseline.k", &bl.k);
    for (name, v) in [
        ("c1", bl.c1),
        ("kappa", bl.kappa),
        ("c2", bl.c2),
        ("delta_nu", bl.delta_nu),
        ("c2_grid", bl.c2_grid.unwrap_or(0.0)),
    ] {
        f.f(|| format!("model.baseline.{name}"), v);
    }
    for (l, ls) in m.network.layers.iter().enumerate() {
        f.m(&format!("model.network.layers[{l}].weights"), &ls.weights);
        f.v(&format!("model.network.layers[{l}].biases"), &ls.biases);
    }
    let t = &c.theorem;
    f.v("theorem.x_eq", &t.x_eq);
    f.v("theorem.u_eq", &t.u_eq);
    f.m("theorem.p", &t.p);
    f.m("theorem.k", &t.k);
    for (name, v) in [
        ("c1", t.c1),
        ("kappa", t.kappa),
        ("c2", t.c2),
        ("delta_nu", t.delta_nu),
        ("omega1", t.omega1),
        ("omega2", t.omega2),
        ("delta_omega", t.delta_omega),
    ] {
        f.f(|| format!("theorem.{name}"), v);
    }
    f.v("conditions.c1.local_radius", &c.conditions.c1.local_radius);
    f.part("conditions.c1.partition", &c.conditions.c1.partition);
    f.part("conditions.c2", &c.conditions.c2);
    f.part("conditions.c3", &c.conditions.c3);
    f.part("conditions.c4", &c.conditions.c4);
    let s = &c.summary;
    for (name, v) in [
        ("omega1", s.omega1),
        ("omega2", s.omega2),
        ("c1", s.c1),
        ("c2", s.c2),
        ("certified_volume_fraction", s.certified_volume_fraction),
        ("estimated_volume_fraction", s.estimated_volume_fraction),
        ("ellipsoid_volume_fraction", s.ellipsoid_volume_fraction),
    ] {
        f.f(|| format!("summary.{name}"), v);
    }
    for (i, r) in c.unproved.iter().enumerate() {
        f.v(&format!("unproved[{i}].lo"), &r.lo);
        f.v(&format!("unproved[{i}].hi"), &r.hi);
        f.f(|| format!("unproved[{i}].forced_level"), r.forced_level);
    }
    for (k, cs) in &s.conditions {
        f.f(
            || format!("summary.conditions.{k}.target_level"),
            cs.target_level,
        );
        f.f(
            || format!("summary.conditions.{k}.certified_level"),
            cs.certified_level,
        );
    }
    first
}

/// Which condition a partition proves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cond {
    C1,
    C2,
    C3,
    C4,
}

impl Cond {
    fn name(self) -> &'static str {
        match self {
            Cond::C1 => "C1",
            Cond::C2 => "C2",
            Cond::C3 => "C3",
            Cond::C4 => "C4",
        }
    }
    fn key(self) -> &'static str {
        match self {
            Cond::C1 => "c1",
            Cond::C2 => "c2",
            Cond::C3 => "c3",
            Cond::C4 => "c4",
        }
    }
}

/// How a leaf was verified (for statistics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum How {
    Excluded,
    Local,
    Level,
    Natural,
    MeanValue,
    Crown,
}

const HOWS: [How; 6] = [
    How::Excluded,
    How::Local,
    How::Level,
    How::Natural,
    How::MeanValue,
    How::Crown,
];

impl How {
    fn name(self) -> &'static str {
        match self {
            How::Excluded => "excluded",
            How::Local => "local",
            How::Level => "level",
            How::Natural => "natural",
            How::MeanValue => "mean_value",
            How::Crown => "crown",
        }
    }
    fn idx(self) -> usize {
        HOWS.iter().position(|h| *h == self).unwrap_or(0)
    }
}

/// A leaf with its box (from the tree).
struct LeafBox<'a> {
    bx: Vec<I>,
    leaf: &'a Leaf,
}

/// Walk the preorder bisection tree; every split strictly inside, nodes consumed exactly.
fn parse_tree<'a>(name: &str, p: &'a Partition, n: usize) -> Result<Vec<LeafBox<'a>>, String> {
    if p.region.len() != n {
        return Err(format!(
            "{name}: region has {} intervals, expected {n}",
            p.region.len()
        ));
    }
    for (i, r) in p.region.iter().enumerate() {
        if !(r[0] <= r[1]) {
            return Err(format!(
                "{name}: region[{i}] = [{}, {}] is empty",
                r[0], r[1]
            ));
        }
    }
    let mut leaves = Vec::new();
    let mut stack = vec![to_box(&p.region)];
    let mut pos = 0usize;
    while let Some(bx) = stack.pop() {
        let Some(node) = p.nodes.get(pos) else {
            return Err(format!(
                "{name}: the tree needs more nodes than the {} given (a leaf is missing)",
                p.nodes.len()
            ));
        };
        match node {
            Node::Split(d) => {
                let d = *d;
                if d >= n {
                    return Err(format!("{name}: node {pos} splits dimension {d} ≥ n = {n}"));
                }
                let (lo, hi) = (bx[d].lo, bx[d].hi);
                let mid = 0.5 * (lo + hi);
                if !(lo < mid && mid < hi) {
                    return Err(format!(
                        "{name}: node {pos} splits [{lo}, {hi}] (dimension {d}) at {mid}, not strictly inside"
                    ));
                }
                let mut lower = bx.clone();
                lower[d].hi = mid;
                let mut upper = bx;
                upper[d].lo = mid;
                stack.push(upper);
                stack.push(lower);
            }
            Node::Leaf(l) => leaves.push(LeafBox { bx, leaf: l }),
        }
        pos += 1;
    }
    if pos != p.nodes.len() {
        return Err(format!(
            "{name}: the tree ends after {pos} nodes but {} are given (extra nodes)",
            p.nodes.len()
        ));
    }
    Ok(leaves)
}

/// Everything the leaf checks need, prepared once.
struct Ctx {
    n: usize,
    m: usize,
    dynm: Dynamics,
    xs: Vec<f64>,
    us: Vec<f64>,
    /// P, n×n row-major.
    p: Vec<f64>,
    /// K, m×n row-major.
    k: Vec<f64>,
    dom: Vec<I>,
    ubox: Vec<I>,
    net: Net,
    c1: f64,
    c2: f64,
    one_m_kappa: I,
    dnu: f64,
    w1: f64,
    w2: f64,
    dw: f64,
    /// C1's local box (outer enclosure of x* + [−r, r]) on which the local argument holds.
    local: Vec<I>,
}

struct Scratch {
    h4: H4Scratch,
    img: FixedUImage,
}

impl Ctx {
    /// `ν(B) = Σ P_ii sqr(E_i) + Σ_{i<j} (2P_ij)(E_i E_j)`, `E = B − x*`.
    fn nu(&self, b: &[I]) -> I {
        let n = self.n;
        let mut e = [I::ZERO; MAXD];
        for i in 0..n {
            e[i] = b[i] - I::point(self.xs[i]);
        }
        let mut s = I::ZERO;
        for i in 0..n {
            s = s + I::point(self.p[i * n + i]) * e[i].sqr();
            for j in i + 1..n {
                s = s + I::point(2.0 * self.p[i * n + j]) * (e[i] * e[j]);
            }
        }
        s
    }

    /// Slope enclosure of ν over a box `Y`: `ν(y) − ν(y') = S·(y − y')` with `S ∈ 2P(Y − x*)`.
    fn nu_slope(&self, y: &[I], out: &mut [I]) {
        let n = self.n;
        for i in 0..n {
            let mut s = I::ZERO;
            for j in 0..n {
                s = s + I::point(2.0 * self.p[i * n + j]) * (y[j] - I::point(self.xs[j]));
            }
            out[i] = s;
        }
    }

    /// `u* + K(B − x*)`.
    fn u_lin(&self, b: &[I]) -> Vec<I> {
        (0..self.m)
            .map(|j| {
                let mut s = I::point(self.us[j]);
                for k in 0..self.n {
                    s = s + I::point(self.k[j * self.n + k]) * (b[k] - I::point(self.xs[k]));
                }
                s
            })
            .collect()
    }

    /// The closed-loop image `x ↦ f(x, u* + K(x − x*))` over `B`: value, centre, slopes.
    fn closed_loop_image(&self, b: &[I], img: &mut FixedUImage) {
        let (n, m) = (self.n, self.m);
        let mut vars = [Dual::constant(I::ZERO); 2 * MAXD];
        for k in 0..n {
            vars[k] = Dual::var(b[k], k, n);
        }
        for j in 0..m {
            let mut s = Dual::cst(self.us[j]);
            for k in 0..n {
                let e = vars[k].sub(Dual::cst(self.xs[k]));
                s = s.add(Dual::cst(self.k[j * n + k]).mul(e));
            }
            vars[n + j] = s;
        }
        let mut out = [Dual::constant(I::ZERO); MAXD];
        self.dynm.eval_dual(&vars[..n + m], &mut out[..n]);
        let mut pv = [I::ZERO; 2 * MAXD];
        for k in 0..n {
            img.c[k] = b[k].mid();
            pv[k] = I::point(img.c[k]);
        }
        let cb: Vec<I> = img.c.iter().map(|&c| I::point(c)).collect();
        let uc = self.u_lin(&cb);
        pv[n..n + m].copy_from_slice(&uc);
        for i in 0..n {
            let fc = eval(&self.dynm.exprs[i], &pv[..n + m]);
            img.fc[i] = fc;
            let mut mv = fc;
            for k in 0..n {
                let dk = out[i].d[k];
                img.jac[i * n + k] = dk;
                mv = mv + dk * (b[k] - I::point(img.c[k]));
            }
            img.z[i] = out[i].v.meet(mv);
        }
    }

    /// Upper bound on `sup_B ν(f(x)) − s·ν(x)` (`s = 1` for h2, `1−κ` for h1) over `B`, with the
    /// image data in `img`: natural form and mean-value form; returns (best, how).
    fn nu_decrease_upper(&self, b: &[I], img: &FixedUImage, s: I, target: f64) -> (f64, How) {
        let n = self.n;
        let natural = (self.nu(&img.z) - s * self.nu(b)).hi;
        if natural <= target {
            return (natural, How::Natural);
        }
        let mut sz = [I::ZERO; MAXD];
        let mut sb = [I::ZERO; MAXD];
        self.nu_slope(&img.z, &mut sz[..n]);
        self.nu_slope(b, &mut sb[..n]);
        let cb: Vec<I> = img.c.iter().map(|&c| I::point(c)).collect();
        let mut h = self.nu(&img.fc) - s * self.nu(&cb);
        for k in 0..n {
            let mut g = -(s * sb[k]);
            for i in 0..n {
                g = g + sz[i] * img.jac[i * n + k];
            }
            h = h + g * (b[k] - cb[k]);
        }
        if h.hi < natural {
            (h.hi, How::MeanValue)
        } else {
            (natural, How::Natural)
        }
    }

    fn witness<'a>(&self, leaf: &'a Leaf) -> Result<&'a [f64], String> {
        let Some(u) = &leaf.u else {
            return Err("proved leaf without a witness input `u`".into());
        };
        if u.len() != self.m {
            return Err(format!(
                "witness u has {} entries, expected {}",
                u.len(),
                self.m
            ));
        }
        for (j, (v, b)) in u.iter().zip(&self.ubox).enumerate() {
            if !b.contains(*v) {
                return Err(format!(
                    "witness u = {} is outside U (u[{j}] = {v} ∉ [{}, {}])",
                    fmt_vec(u),
                    b.lo,
                    b.hi
                ));
            }
        }
        Ok(u)
    }

    /// Escalating ω bounds over the box in `bd` until `ok` holds: IBP, CROWN, refined CROWN.
    fn omega_until(&self, b: &[I], sc: &mut Scratch, ok: impl Fn(I) -> bool) -> (bool, I) {
        let bd = &mut sc.h4.bb;
        let w = self.net.ibp(b, bd);
        if ok(w) {
            return (true, w);
        }
        let w = self.net.tighten_out(bd);
        if ok(w) {
            return (true, w);
        }
        let w = self.net.tighten_full(bd);
        (ok(w), w)
    }

    fn check_leaf(&self, cond: Cond, lb: &LeafBox, sc: &mut Scratch) -> Result<How, String> {
        let b = &lb.bx;
        let leaf = lb.leaf;
        let t = leaf.t.as_str();
        if let Some(m) = &leaf.m {
            if !matches!(m.as_str(), "ibp" | "mean_value" | "crown") {
                return Err(format!("unknown bound-method hint m = \"{m}\""));
            }
        }
        if leaf.d.is_some() && cond != Cond::C4 {
            return Err("the `d` flag is only allowed on C4 leaves".into());
        }
        if let Some(x) = &leaf.x {
            if t != "refuted" {
                return Err("a point `x` is only allowed on refuted leaves".into());
            }
            if x.len() != self.n || !x.iter().zip(b).all(|(v, i)| i.contains(*v)) {
                return Err(format!(
                    "refuted point x = {} is not in the leaf box",
                    fmt_vec(x)
                ));
            }
        }
        let how = match (cond, t) {
            (_, "excluded" | "unknown" | "refuted") => self.check_excluded(cond, b, sc, t)?,
            (Cond::C1, "local") => {
                if !box_subset(b, &self.local) {
                    return Err(format!(
                        "local leaf is not inside the local box L = {}",
                        fmt_box(&self.local)
                    ));
                }
                How::Local
            }
            (Cond::C1, "proved") => {
                let uk = self.u_lin(b);
                if !box_subset(&uk, &self.ubox) {
                    return Err(format!(
                        "u* + K(B − x*) ⊆ {} is not inside U = {}",
                        fmt_box(&uk),
                        fmt_box(&self.ubox)
                    ));
                }
                self.closed_loop_image(b, &mut sc.img);
                let (ub, how) = self.nu_decrease_upper(b, &sc.img, self.one_m_kappa, 0.0);
                if !(ub <= 0.0) {
                    return Err(format!(
                        "upper bound on sup h1(B) = sup ν(f(x, u*+K(x−x*))) − (1−κ)ν(x) is {ub:e} > 0"
                    ));
                }
                how
            }
            (Cond::C2, "proved") => {
                let u = self.witness(leaf)?;
                self.dynm.image_fixed_u(b, u, &mut sc.img);
                self.image_in_domain(&sc.img)?;
                let target = -self.dnu;
                let (ub, how) = self.nu_decrease_upper(b, &sc.img, I::ONE, target);
                if !(ub <= target) {
                    return Err(format!(
                        "upper bound on sup h2(B) = sup ν(f(x,u)) − ν(x) is {ub:e} > −δν = {target:e}"
                    ));
                }
                how
            }
            (Cond::C3, "proved") => {
                let nu = self.nu(b);
                if !(nu.hi <= self.c2) {
                    return Err(format!(
                        "ν_hi(B) = {:e} > c2 = {:e} (C3 proved needs ν ≤ c2 on the box)",
                        nu.hi, self.c2
                    ));
                }
                How::Level
            }
            (Cond::C4, "proved") => {
                let u = self.witness(leaf)?;
                self.dynm.image_fixed_u(b, u, &mut sc.img);
                self.image_in_domain(&sc.img)?;
                self.h4_proved(b, sc)?
            }
            (c, k) => {
                return Err(format!(
                    "leaf kind \"{k}\" is not allowed in condition {}",
                    c.name()
                ))
            }
        };
        if cond == Cond::C4 && leaf.d == Some(true) {
            // d: the leaf lies in D = {ω ≤ ω2} ∪ E_c2 (inside E_c2 by ν, or below ω2 by ω).
            let nu = self.nu(b);
            if !(nu.hi <= self.c2) {
                let w2 = self.w2;
                let (ok, w) = self.omega_until(b, sc, |w| w.hi <= w2);
                if !ok {
                    return Err(format!(
                        "marked d (inside D) but ω_hi(B) = {:e} > ω2 = {:e} and ν_hi(B) = {:e} > c2 = {:e}",
                        w.hi, w2, nu.hi, self.c2
                    ));
                }
            }
        }
        Ok(how)
    }

    fn image_in_domain(&self, img: &FixedUImage) -> Result<(), String> {
        if !box_subset(&img.z, &self.dom) {
            return Err(format!(
                "f(B, u) ⊆ {} is not provably inside X = {}",
                fmt_box(&img.z),
                fmt_box(&self.dom)
            ));
        }
        Ok(())
    }

    fn check_excluded(
        &self,
        cond: Cond,
        b: &[I],
        sc: &mut Scratch,
        t: &str,
    ) -> Result<How, String> {
        match cond {
            Cond::C1 => {
                let nu = self.nu(b);
                if !(nu.lo > self.c1) {
                    return Err(format!(
                        "{t} leaf needs ν_lo(B) > c1, but ν_lo(B) = {:e} ≤ c1 = {:e}",
                        nu.lo, self.c1
                    ));
                }
            }
            Cond::C2 => {
                let nu = self.nu(b);
                if !(nu.lo > self.c2 || nu.hi < self.c1) {
                    return Err(format!(
                        "{t} leaf needs ν_lo(B) > c2 or ν_hi(B) < c1, but ν(B) ⊆ [{:e}, {:e}], c1 = {:e}, c2 = {:e}",
                        nu.lo, nu.hi, self.c1, self.c2
                    ));
                }
            }
            Cond::C3 => {
                let w1 = self.w1;
                let (ok, w) = self.omega_until(b, sc, |w| w.lo > w1);
                if !ok {
                    return Err(format!(
                        "{t} leaf needs ω_lo(B) > ω1, but ω_lo(B) = {:e} ≤ ω1 = {:e}",
                        w.lo, w1
                    ));
                }
            }
            Cond::C4 => {
                let (w1, w2) = (self.w1, self.w2);
                let (ok, w) = self.omega_until(b, sc, |w| w.lo > w2 || w.hi < w1);
                if !ok {
                    return Err(format!(
                        "{t} leaf needs ω_lo(B) > ω2 or ω_hi(B) < ω1, but ω(B) ⊆ [{:e}, {:e}], ω1 = {:e}, ω2 = {:e}",
                        w.lo, w.hi, w1, w2
                    ));
                }
            }
        }
        Ok(How::Excluded)
    }

    /// `sup h4(B) ≤ −δω` by the tightest of: natural (ω bounds), mean-value form, composed CROWN,
    /// each first with IBP hidden bounds and then with CROWN-refined ones.
    fn h4_proved(&self, b: &[I], sc: &mut Scratch) -> Result<How, String> {
        let target = -self.dw;
        let net = &self.net;
        let s = &mut sc.h4;
        let img = &sc.img;
        let wb = net.ibp(b, &mut s.bb);
        let wz = net.ibp(&img.z, &mut s.bz);
        let mut best = sub_up(wz.hi, wb.lo);
        if best <= target {
            return Ok(How::Natural);
        }
        for round in 0..2 {
            if round == 1 {
                if net.layers.len() < 3 {
                    break;
                }
                net.refine(&mut s.bb);
                net.refine(&mut s.bz);
            }
            let mv = h4_mean_value(net, s, b, img);
            best = best.min(mv);
            if mv <= target {
                return Ok(How::MeanValue);
            }
            let cr = h4_crown(net, s, b, img);
            best = best.min(cr);
            if cr <= target {
                return Ok(How::Crown);
            }
            let wb = net.tighten_out(&mut s.bb);
            let wz = net.tighten_out(&mut s.bz);
            let nat = sub_up(wz.hi, wb.lo);
            best = best.min(nat);
            if nat <= target {
                return Ok(How::Natural);
            }
        }
        Err(format!(
            "upper bound on sup h4(B) = sup ω(f(x,u)) − ω(x) is {best:e} > −δω = {target:e} (best of natural, mean-value and CROWN bounds)"
        ))
    }
}

fn threads() -> usize {
    if let Ok(v) = std::env::var("DOSVERIFY_CHECK_THREADS") {
        if let Ok(t) = v.parse::<usize>() {
            return t.max(1);
        }
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Check all leaves of one condition in parallel; the failure with the smallest leaf index wins.
fn run_leaves(ctx: &Ctx, cond: Cond, leaves: &[LeafBox]) -> Result<[u64; 6], String> {
    const CHUNK: usize = 64;
    let nchunks = leaves.len().div_ceil(CHUNK);
    let next = AtomicUsize::new(0);
    let min_fail = AtomicUsize::new(usize::MAX);
    let fails: Mutex<Vec<(usize, String)>> = Mutex::new(Vec::new());
    let counts: Mutex<[u64; 6]> = Mutex::new([0; 6]);
    let nt = threads().min(nchunks.max(1));
    std::thread::scope(|scope| {
        for _ in 0..nt {
            scope.spawn(|| {
                let mut sc = Scratch {
                    h4: H4Scratch::new(&ctx.net),
                    img: FixedUImage::new(ctx.n),
                };
                let mut local = [0u64; 6];
                loop {
                    let c = next.fetch_add(1, Ordering::Relaxed);
                    if c >= nchunks {
                        break;
                    }
                    let start = c * CHUNK;
                    if start > min_fail.load(Ordering::Relaxed) {
                        break;
                    }
                    for (i, lb) in leaves.iter().enumerate().skip(start).take(CHUNK) {
                        match ctx.check_leaf(cond, lb, &mut sc) {
                            Ok(h) => local[h.idx()] += 1,
                            Err(msg) => {
                                min_fail.fetch_min(i, Ordering::Relaxed);
                                if let Ok(mut f) = fails.lock() {
                                    f.push((i, msg));
                                }
                                break;
                            }
                        }
                    }
                }
                if let Ok(mut c) = counts.lock() {
                    for (a, b) in c.iter_mut().zip(local) {
                        *a += b;
                    }
                }
            });
        }
    });
    let fails = fails.into_inner().unwrap_or_default();
    if let Some((i, msg)) = fails.into_iter().min_by_key(|f| f.0) {
        let lb = &leaves[i];
        return Err(format!(
            "condition {}, leaf {i} (box {}, kind {}): {msg}",
            cond.name(),
            fmt_box(&lb.bx),
            lb.leaf.t
        ));
    }
    Ok(counts.into_inner().unwrap_or([0; 6]))
}

fn sq_mat(name: &str, v: &[Vec<f64>], r: usize, c: usize) -> Result<Vec<f64>, String> {
    if v.len() != r || v.iter().any(|row| row.len() != c) {
        return Err(format!("{name} must be {r}×{c}"));
    }
    Ok(v.iter().flatten().copied().collect())
}

/// The four conditions' leaves, in check order.
type Trees<'a> = Vec<(Cond, Vec<LeafBox<'a>>)>;

/// Steps (1)–(9): everything before the leaves.
fn prepare<'a>(cert: &'a Certificate, facts: &mut Vec<String>) -> Result<(Ctx, Trees<'a>), String> {
    // (1) format
    if cert.format != "dosverify-certificate" {
        return Err(format!(
            "format: \"{}\" is not \"dosverify-certificate\"",
            cert.format
        ));
    }
    if cert.schema_version != CERT_SCHEMA_VERSION {
        return Err(format!(
            "schema_version {} is not supported (this checker reads {CERT_SCHEMA_VERSION})",
            cert.schema_version
        ));
    }
    let model = &cert.model;
    if model.format != "dosverify-model" || model.schema_version != MODEL_SCHEMA_VERSION {
        return Err(format!(
            "model: format \"{}\" version {} is not \"dosverify-model\" version {MODEL_SCHEMA_VERSION}",
            model.format, model.schema_version
        ));
    }
    if model.embedding != "hyper-interval" {
        return Err(format!(
            "model.embedding \"{}\" is not \"hyper-interval\"",
            model.embedding
        ));
    }
    // (2) finiteness
    if let Some(e) = finiteness(cert) {
        return Err(e);
    }
    // (3) hash
    let h = model_sha256(model);
    if h != cert.model_sha256 {
        return Err(format!(
            "model_sha256 {} does not match the embedded model (SHA-256 {h})",
            cert.model_sha256
        ));
    }
    facts.push(format!("model SHA-256 {h} matches"));
    // (4) system
    let sys = &model.system;
    let (n, m) = (sys.states.len(), sys.inputs.len());
    if n == 0 || m == 0 {
        return Err("model.system: needs at least one state and one input".into());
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
    if sys.input_box.len() != m || sys.domain.len() != n {
        return Err("model.system: input_box / domain have the wrong number of intervals".into());
    }
    for (name, bx) in [("input_box", &sys.input_box), ("domain", &sys.domain)] {
        for (i, r) in bx.iter().enumerate() {
            if !(r[0] <= r[1]) {
                return Err(format!(
                    "model.system.{name}[{i}] = [{}, {}] is empty",
                    r[0], r[1]
                ));
            }
        }
    }
    let dom = to_box(&sys.domain);
    let ubox = to_box(&sys.input_box);
    let (mx, mu) = match &sys.equilibrium {
        Some(e) => (e.x.clone(), e.u.clone()),
        None => (vec![0.0; n], vec![0.0; m]),
    };
    let dynm = Dynamics { n, m, exprs };
    // (5) theorem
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
    let p = sq_mat("theorem.p", &t.p, n, n)?;
    let k = sq_mat("theorem.k", &t.k, m, n)?;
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
    let lp = linalg::cholesky(&pi, n)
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
    let mut fe = vec![I::ZERO; n];
    let xe: Vec<I> = t.x_eq.iter().map(|&v| I::point(v)).collect();
    let ue: Vec<I> = t.u_eq.iter().map(|&v| I::point(v)).collect();
    dynm.eval_box(&xe, &ue, &mut fe);
    for i in 0..n {
        if !(fe[i].lo == t.x_eq[i] && fe[i].hi == t.x_eq[i]) {
            return Err(format!(
                "theorem: f(x_eq, u_eq)[{i}] ⊆ [{}, {}] is not exactly x_eq[{i}] = {} in interval arithmetic",
                fe[i].lo, fe[i].hi, t.x_eq[i]
            ));
        }
    }
    facts.push(format!(
        "f(x*, u*) = x* exactly at x* = {}, u* = {}",
        fmt_vec(&t.x_eq),
        fmt_vec(&t.u_eq)
    ));
    // (6) network
    let net = Net::from_spec(&model.network, n)?;
    let widths: Vec<String> = net.layers.iter().map(|l| l.nout.to_string()).collect();
    facts.push(format!(
        "network {} → {} (ReLU MLP, hyper-interval embedding)",
        2 * n,
        widths.join(" → ")
    ));
    // (7) trees
    let trees = vec![
        (
            Cond::C1,
            parse_tree("condition C1", &cert.conditions.c1.partition, n)?,
        ),
        (
            Cond::C2,
            parse_tree("condition C2", &cert.conditions.c2, n)?,
        ),
        (
            Cond::C3,
            parse_tree("condition C3", &cert.conditions.c3, n)?,
        ),
        (
            Cond::C4,
            parse_tree("condition C4", &cert.conditions.c4, n)?,
        ),
    ];
    // (8) regions
    let pinv = linalg::inv_diag_upper(&lp, n);
    for (cond, part, c) in [
        (Cond::C1, &cert.conditions.c1.partition, t.c1),
        (Cond::C2, &cert.conditions.c2, t.c2),
    ] {
        let reg = to_box(&part.region);
        if !box_subset(&reg, &dom) {
            return Err(format!(
                "condition {}: region {} is not inside X = {}",
                cond.name(),
                fmt_box(&reg),
                fmt_box(&dom)
            ));
        }
        for i in 0..n {
            let s = sqrt_up(mul_up(c, pinv[i]));
            let (lo, hi) = (sub_down(t.x_eq[i], s), add_up(t.x_eq[i], s));
            if !(reg[i].lo <= lo && hi <= reg[i].hi) {
                return Err(format!(
                    "condition {}: region[{i}] = [{}, {}] does not contain the ellipsoid's extent [{lo}, {hi}] (x*_i ± sqrt(c·(P⁻¹)_ii))",
                    cond.name(),
                    reg[i].lo,
                    reg[i].hi
                ));
            }
        }
    }
    for (cond, part) in [
        (Cond::C3, &cert.conditions.c3),
        (Cond::C4, &cert.conditions.c4),
    ] {
        if part.region != sys.domain {
            return Err(format!(
                "condition {}: region {} is not X = {}",
                cond.name(),
                fmt_box(&to_box(&part.region)),
                fmt_box(&dom)
            ));
        }
    }
    facts.push(format!(
        "regions: E_c1 (c1 = {:e}) and E_c2 (c2 = {:e}) lie in their partitions' regions ⊆ X; C3 and C4 partition X",
        t.c1, t.c2
    ));
    // (9) C1 local argument
    let one_m_kappa = I::ONE - I::point(t.kappa);
    let r = &cert.conditions.c1.local_radius;
    if r.len() != n || r.iter().any(|v| !(*v > 0.0)) {
        return Err(format!(
            "condition C1: local_radius must have {n} positive entries"
        ));
    }
    let local: Vec<I> = (0..n)
        .map(|i| I::new(sub_down(t.x_eq[i], r[i]), add_up(t.x_eq[i], r[i])))
        .collect();
    let ctx = Ctx {
        n,
        m,
        dynm,
        xs: t.x_eq.clone(),
        us: t.u_eq.clone(),
        p: p.clone(),
        k,
        dom,
        ubox,
        net,
        c1: t.c1,
        c2: t.c2,
        one_m_kappa,
        dnu: t.delta_nu,
        w1: t.omega1,
        w2: t.omega2,
        dw: t.delta_omega,
        local,
    };
    c1_local(&ctx, &pi, facts)?;
    Ok((ctx, trees))
}

/// Check a single leaf (leaf index in tree order) of a certificate whose steps (1)–(9) pass;
/// `Err` if those steps fail or the leaf does not exist. Used by the tampering code.
pub fn check_one_leaf(
    cert: &Certificate,
    cond: Cond,
    leaf: usize,
) -> Result<Result<(), String>, String> {
    let mut facts = Vec::new();
    let (ctx, trees) = prepare(cert, &mut facts)?;
    let (_, leaves) = trees
        .iter()
        .find(|(c, _)| *c == cond)
        .ok_or("no such condition")?;
    let lb = leaves.get(leaf).ok_or("no such leaf")?;
    let mut sc = Scratch {
        h4: H4Scratch::new(&ctx.net),
        img: FixedUImage::new(ctx.n),
    };
    Ok(ctx.check_leaf(cond, lb, &mut sc).map(|_| ()))
}

fn run(
    cert: &Certificate,
    facts: &mut Vec<String>,
    stats: &mut BTreeMap<String, f64>,
) -> Result<String, String> {
    let (ctx, trees) = prepare(cert, facts)?;
    let t = &cert.theorem;
    // (10) leaves
    let mut counts_by_cond = BTreeMap::new();
    let mut dvol = 0.0f64;
    let mut dvol_out = 0.0f64;
    for (cond, leaves) in &trees {
        let c = run_leaves(&ctx, *cond, leaves)?;
        let mut kinds: BTreeMap<&str, u64> = BTreeMap::new();
        for lb in leaves {
            *kinds.entry(lb.leaf.t.as_str()).or_insert(0) += 1;
            if *cond == Cond::C4 && lb.leaf.d == Some(true) {
                let vb = volume_down(&lb.bx);
                dvol = add_down(dvol, vb);
                // Leaves wholly outside E_c2 add to the ellipsoid's own volume.
                if ctx.nu(&lb.bx).lo > t.c2 {
                    dvol_out = add_down(dvol_out, vb);
                }
            }
        }
        let how: Vec<String> = HOWS
            .iter()
            .filter(|h| c[h.idx()] > 0)
            .map(|h| format!("{} {}", c[h.idx()], h.name()))
            .collect();
        for h in HOWS {
            stats.insert(format!("{}.{}", cond.key(), h.name()), c[h.idx()] as f64);
        }
        facts.push(format!(
            "condition {}: all {} leaves verified ({})",
            cond.name(),
            leaves.len(),
            how.join(", ")
        ));
        counts_by_cond.insert(cond.key(), kinds);
    }
    // (11) summary
    let s = &cert.summary;
    let sreq = |ok: bool, what: String| -> Result<(), String> {
        if ok {
            Ok(())
        } else {
            Err(format!("summary: {what}"))
        }
    };
    sreq(
        s.omega1 == t.omega1,
        format!("omega1 {} ≠ theorem's {}", s.omega1, t.omega1),
    )?;
    sreq(
        s.omega2 == t.omega2,
        format!("omega2 {} ≠ theorem's {}", s.omega2, t.omega2),
    )?;
    sreq(s.c1 == t.c1, format!("c1 {} ≠ theorem's {}", s.c1, t.c1))?;
    sreq(s.c2 == t.c2, format!("c2 {} ≠ theorem's {}", s.c2, t.c2))?;
    let keys: Vec<&str> = s.conditions.keys().map(|k| k.as_str()).collect();
    sreq(
        keys == ["c1", "c2", "c3", "c4"],
        format!("conditions must be exactly c1, c2, c3, c4 (got {keys:?})"),
    )?;
    for (key, kinds) in &counts_by_cond {
        let cs: &ConditionSummary = &s.conditions[*key];
        let g = |k: &str| kinds.get(k).copied().unwrap_or(0);
        let want = (
            g("proved") + g("local"),
            g("excluded"),
            g("unknown"),
            g("refuted"),
        );
        let have = (cs.proved, cs.excluded, cs.unknown, cs.refuted);
        sreq(
            want == have,
            format!(
                "{key} counts (proved+local, excluded, unknown, refuted) = {have:?}, the tree has {want:?}"
            ),
        )?;
        let status = if want.3 > 0 {
            "refuted"
        } else if want.2 > 0 {
            "partial"
        } else {
            "proved"
        };
        sreq(
            cs.status == status,
            format!("{key} status \"{}\" should be \"{status}\"", cs.status),
        )?;
    }
    // Unproved regions listed apart from the trees must lie outside the certified set too.
    let mut sc = Scratch {
        h4: H4Scratch::new(&ctx.net),
        img: FixedUImage::new(ctx.n),
    };
    for (i, r) in cert.unproved.iter().enumerate() {
        let cond = match r.condition.as_str() {
            "C1" => Cond::C1,
            "C2" => Cond::C2,
            "C3" => Cond::C3,
            "C4" => Cond::C4,
            c => return Err(format!("unproved[{i}]: unknown condition \"{c}\"")),
        };
        if !matches!(r.kind.as_str(), "unknown" | "refuted") {
            return Err(format!(
                "unproved[{i}]: kind \"{}\" is not unknown/refuted",
                r.kind
            ));
        }
        if r.lo.len() != ctx.n
            || r.hi.len() != ctx.n
            || r.lo.iter().zip(&r.hi).any(|(a, b)| !(a <= b))
        {
            return Err(format!(
                "unproved[{i}]: lo/hi must be {} ordered pairs",
                ctx.n
            ));
        }
        let bx: Vec<I> =
            r.lo.iter()
                .zip(&r.hi)
                .map(|(&a, &b)| I::new(a, b))
                .collect();
        ctx.check_excluded(cond, &bx, &mut sc, "unproved")
            .map_err(|e| {
                format!(
                    "unproved[{i}] (condition {}, box {}): {e}",
                    cond.name(),
                    fmt_box(&bx)
                )
            })?;
    }
    if !cert.unproved.is_empty() {
        facts.push(format!(
            "{} unproved regions listed apart from the trees lie outside the certified set (excluded test at the final levels)",
            cert.unproved.len()
        ));
    }
    // Two sound lower bounds on vol(D): the d-leaves, or E_c2 (E_c2 ⊆ X is checked with C2)
    // plus the d-leaves wholly outside it; the claim may use the larger.
    let p_i: Vec<I> = ctx.p.iter().map(|&v| I::point(v)).collect();
    let e_vol = match linalg::cholesky(&p_i, ctx.n) {
        Some(l) => linalg::ellipsoid_volume_lower(&l, ctx.n, t.c2),
        None => 0.0,
    };
    let vx = volume_up(&ctx.dom);
    let frac = div_down(dvol, vx).max(div_down(add_down(e_vol, dvol_out), vx));
    sreq(
        s.certified_volume_fraction <= frac,
        format!(
            "certified_volume_fraction {} exceeds the verified lower bound {frac} (d-leaves, or E_c2 plus d-leaves outside it)",
            s.certified_volume_fraction
        ),
    )?;
    facts.push(format!(
        "summary: levels and counts match; certified_volume_fraction {} ≤ {frac} (C4 leaves in {{ω ≤ ω2}})",
        s.certified_volume_fraction
    ));
    let unproved: u64 = counts_by_cond
        .values()
        .map(|k| k.get("unknown").copied().unwrap_or(0) + k.get("refuted").copied().unwrap_or(0))
        .sum();
    if unproved > 0 {
        facts.push(format!(
            "{unproved} unknown/refuted leaves are admissible only as excluded at the certified levels (refutation points are not re-verified)"
        ));
    }
    let steps_w = div_up(sub_up(t.omega2, t.omega1), t.delta_omega).ceil();
    let steps_n = div_up(sub_up(t.c2, t.c1), t.delta_nu).ceil();
    let steps = add_up(steps_w.max(0.0), steps_n.max(0.0));
    Ok(format!(
        "Theorem: every x in D = {{x ∈ X : ω(x) ≤ ω2 = {}}} ∪ {{ν(x) ≤ c2 = {}}} is steered to x* = {} by the switching controller \
(u* + K(x−x*) when ν(x) ≤ c1 = {}, else the C2 witness when ν(x) ≤ c2, else the C4 witness), with inputs in U and states in X; \
it enters E_c1 within {} steps (⌈(ω2−ω1)/δω⌉ + ⌈(c2−c1)/δν⌉ with ω1 = {}, δω = {}, δν = {}), after which ν shrinks by the factor 1−κ = {} per step. \
vol(D)/vol(X) ≥ {} (certified lower bound).",
        t.omega2,
        t.c2,
        fmt_vec(&t.x_eq),
        t.c1,
        steps,
        t.omega1,
        t.delta_omega,
        t.delta_nu,
        1.0 - t.kappa,
        s.certified_volume_fraction
    ))
}

/// C1's local argument on the box `L` (see SCHEMA.md): `L ⊆ X`, `u*+K(L−x*) ⊆ U`, and the LMI
/// `(1−κ)P − A_cᵀPA_c − βI ≻ 0` by interval Cholesky.
fn c1_local(ctx: &Ctx, pi: &[I], facts: &mut Vec<String>) -> Result<(), String> {
    let (n, m) = (ctx.n, ctx.m);
    let l = &ctx.local;
    if !box_subset(l, &ctx.dom) {
        return Err(format!(
            "condition C1: local box L = {} is not inside X",
            fmt_box(l)
        ));
    }
    let ul = ctx.u_lin(l);
    if !box_subset(&ul, &ctx.ubox) {
        return Err(format!(
            "condition C1: u* + K(L − x*) ⊆ {} is not inside U = {}",
            fmt_box(&ul),
            fmt_box(&ctx.ubox)
        ));
    }
    // Interval Jacobians J_x, J_u over (L, u*+K(L−x*)).
    let nd = n + m;
    let mut vars = [Dual::constant(I::ZERO); 2 * MAXD];
    for k in 0..n {
        vars[k] = Dual::var(l[k], k, nd);
    }
    for j in 0..m {
        vars[n + j] = Dual::var(ul[j], n + j, nd);
    }
    let mut out = [Dual::constant(I::ZERO); MAXD];
    ctx.dynm.eval_dual(&vars[..nd], &mut out[..n]);
    let mut mm = vec![I::ZERO; n * n];
    for i in 0..n {
        for k in 0..n {
            let mut v = out[i].d[k];
            for j in 0..m {
                v = v + out[i].d[n + j] * I::point(ctx.k[j * n + k]);
            }
            mm[i * n + k] = v;
        }
    }
    if mm.iter().any(|v| !v.is_finite()) {
        return Err("condition C1: the closed-loop Jacobian over L is unbounded".into());
    }
    let ac: Vec<f64> = mm.iter().map(|v| v.mid()).collect();
    let mut d2 = 0.0;
    for (v, a) in mm.iter().zip(&ac) {
        let r = v.rad_about(*a);
        d2 = add_up(d2, mul_up(r, r));
    }
    let delta = sqrt_up(d2);
    let aci: Vec<I> = ac.iter().map(|&v| I::point(v)).collect();
    let pa = linalg::matmul(pi, &aci, n, n, n);
    let atpa = linalg::matmul(&linalg::transpose(&aci, n, n), &pa, n, n, n);
    let fpa = linalg::frobenius_upper(&pa);
    let fp = linalg::frobenius_upper(pi);
    let beta = add_up(
        mul_up(2.0, mul_up(fpa, delta)),
        mul_up(fp, mul_up(delta, delta)),
    );
    let mut sm = vec![I::ZERO; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut v = ctx.one_m_kappa * pi[i * n + j] - atpa[i * n + j];
            if i == j {
                v = v - I::point(beta);
            }
            sm[i * n + j] = v;
        }
    }
    let ch = linalg::cholesky(&sm, n).ok_or_else(|| {
        format!(
            "condition C1: local LMI (1−κ)P − A_cᵀPA_c − βI ≻ 0 fails on L = {} (δ = {delta:e}, β = {beta:e})",
            fmt_box(l)
        )
    })?;
    let minpiv = (0..n)
        .map(|i| ch[i * n + i].lo)
        .fold(f64::INFINITY, f64::min);
    facts.push(format!(
        "C1 local: on L = {} the closed loop satisfies MᵀPM ⪯ (1−κ)P for all M in the interval Jacobian (δ = {delta:e}, β = {beta:e}, smallest Cholesky pivot ≥ {minpiv:e}); u*+K(L−x*) ⊆ U, L ⊆ X",
        fmt_box(l)
    ));
    Ok(())
}
