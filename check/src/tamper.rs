//! Tampered certificates for tests and `certs/bad/`: each variant changes one thing in a valid
//! certificate and states the rejection it must produce (a substring of the checker's failure
//! message). Guarantee: `variants` only returns variants whose stated reason is the first
//! failure by construction (e.g. the "no decrease" witness is chosen so that exactly that leaf's
//! decrease test fails); `write_bad_set` re-checks every written file and refuses to write a set
//! whose rejections differ from the stated reasons.

use crate::schema::{Certificate, Node};
use crate::verify::{check, check_file, check_one_leaf, model_sha256, Cond};
use std::path::Path;

/// One tampered certificate.
#[derive(Clone, Debug)]
pub struct Variant {
    pub name: &'static str,
    pub cert: Certificate,
    /// The failure message must contain this.
    pub reason: String,
}

fn leaf_nodes(nodes: &[Node]) -> Vec<usize> {
    nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| matches!(n, Node::Leaf(_)))
        .map(|(i, _)| i)
        .collect()
}

/// C4 `proved` leaves as (leaf index, node index).
fn c4_proved(c: &Certificate) -> Vec<(usize, usize)> {
    let nodes = &c.conditions.c4.nodes;
    leaf_nodes(nodes)
        .into_iter()
        .enumerate()
        .filter(|(_, ni)| matches!(&nodes[*ni], Node::Leaf(l) if l.t == "proved"))
        .collect()
}

fn set_u(c: &mut Certificate, node: usize, u: Vec<f64>) {
    if let Node::Leaf(l) = &mut c.conditions.c4.nodes[node] {
        l.u = Some(u);
    }
}

/// A witness for one C4 leaf that provably fails the decrease test (but stays in U and keeps
/// `f(B,u) ⊆ X`), searched among `u*`, the corners of `U` and points in between.
fn no_decrease(c: &Certificate) -> Option<Certificate> {
    let ub = &c.model.system.input_box;
    let m = ub.len();
    let mut cands: Vec<Vec<f64>> = vec![c.theorem.u_eq.clone()];
    let corners = 1usize << m.min(4);
    for mask in 0..corners {
        let corner: Vec<f64> = (0..m)
            .map(|j| {
                if mask >> j & 1 == 1 {
                    ub[j][1]
                } else {
                    ub[j][0]
                }
            })
            .collect();
        for w in [1.0, 0.5, 0.25] {
            cands.push(
                corner
                    .iter()
                    .zip(&c.theorem.u_eq)
                    .map(|(a, e)| e + w * (a - e))
                    .collect(),
            );
        }
    }
    for (li, ni) in c4_proved(c).into_iter().take(200) {
        for u in &cands {
            let mut t = c.clone();
            set_u(&mut t, ni, u.clone());
            if let Ok(Err(msg)) = check_one_leaf(&t, Cond::C4, li) {
                if msg.contains("sup h4") {
                    return Some(t);
                }
            }
        }
    }
    None
}

fn rehash(c: &mut Certificate) {
    c.model_sha256 = model_sha256(&c.model);
}

/// All applicable variants of a valid certificate.
pub fn variants(c: &Certificate) -> Vec<Variant> {
    let mut out = Vec::new();
    let mut push = |name: &'static str, cert: Certificate, reason: &str| {
        out.push(Variant {
            name,
            cert,
            reason: reason.to_string(),
        })
    };
    // A changed weight with the old hash: the hash no longer matches.
    let mut t = c.clone();
    t.model.network.layers[0].weights[0][0] += 0.5;
    push("changed_weight", t, "model_sha256");
    // A changed weight with an updated hash: the output layer's sign flipped, so ω's decrease
    // claims become increases; some condition's leaf must fail.
    let mut t = c.clone();
    let last = t.model.network.layers.len() - 1;
    for w in t.model.network.layers[last].weights[0].iter_mut() {
        *w = -*w;
    }
    rehash(&mut t);
    if !check(&t).accepted {
        push("changed_weight_rehashed", t, "condition C");
    }
    // A raised ω2: some C4 leaf excluded by ω_lo > ω2 no longer is.
    let mut t = c.clone();
    let raised = c.theorem.omega2 + 1.0 + c.theorem.omega2.abs();
    t.theorem.omega2 = raised;
    t.summary.omega2 = raised;
    if !check(&t).accepted {
        push("raised_omega2", t, "condition C4");
    }
    // A removed leaf: the last node of C4's tree.
    let mut t = c.clone();
    if let Some(&ni) = leaf_nodes(&t.conditions.c4.nodes).last() {
        t.conditions.c4.nodes.remove(ni);
        push("removed_leaf", t, "condition C4: the tree needs more nodes");
    }
    // A witness outside U.
    if let Some(&(_, ni)) = c4_proved(c).first() {
        let mut t = c.clone();
        let ub = &c.model.system.input_box;
        let mut u = c.theorem.u_eq.clone();
        u[0] = ub[0][1] + (ub[0][1] - ub[0][0]) + 1.0;
        set_u(&mut t, ni, u);
        push("witness_outside_u", t, "outside U");
    }
    // A witness that does not decrease ω.
    if let Some(t) = no_decrease(c) {
        push("witness_no_decrease", t, "sup h4");
    }
    // A changed P (theorem only; the model keeps its P).
    let mut t = c.clone();
    t.theorem.p[0][0] *= 1.5;
    push("changed_p", t, "theorem.p differs");
    // A wrong hash.
    let mut t = c.clone();
    let mut h: Vec<char> = t.model_sha256.chars().collect();
    if let Some(ch) = h.last_mut() {
        *ch = if *ch == '0' { '1' } else { '0' };
    }
    t.model_sha256 = h.into_iter().collect();
    push("wrong_hash", t, "model_sha256");
    // A NaN in a network weight (written to JSON as null).
    let mut t = c.clone();
    t.model.network.layers[0].weights[0][0] = f64::NAN;
    push(
        "nan",
        t,
        "non-finite number at model.network.layers[0].weights[0][0]",
    );
    out
}

/// Write every variant of the (accepted) certificate at `cert_path` to `dir` as `NAME.json`
/// with its expected reason in `NAME.reason`; each written file is re-checked.
pub fn write_bad_set(cert_path: &Path, dir: &Path) -> Result<Vec<String>, String> {
    let rep = check_file(cert_path)?;
    if !rep.accepted {
        return Err(format!(
            "{} is not accepted ({}); tampered variants of it would prove nothing",
            cert_path.display(),
            rep.failure.unwrap_or_default()
        ));
    }
    let text = std::fs::read_to_string(cert_path).map_err(|e| e.to_string())?;
    let cert: Certificate = crate::json::from_str_strict(&text).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let stem = cert_path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "cert".into());
    let mut names = Vec::new();
    for v in variants(&cert) {
        let base = format!("{stem}.{}", v.name);
        let jp = dir.join(format!("{base}.json"));
        let json = serde_json::to_string(&v.cert).map_err(|e| e.to_string())?;
        std::fs::write(&jp, json).map_err(|e| format!("{}: {e}", jp.display()))?;
        let rp = dir.join(format!("{base}.reason"));
        std::fs::write(&rp, format!("{}\n", v.reason))
            .map_err(|e| format!("{}: {e}", rp.display()))?;
        let r = check_file(&jp)?;
        let f = r.failure.unwrap_or_default();
        if r.accepted || !f.contains(&v.reason) {
            return Err(format!(
                "{}: expected a rejection containing \"{}\", got accepted = {}, failure \"{f}\"",
                jp.display(),
                v.reason,
                r.accepted
            ));
        }
        names.push(jp.display().to_string());
    }
    Ok(names)
}
