//! Tampered certificates for the tests and for `certs/bad/` (the `make_bad` example): each variant
//! changes one thing in a valid certificate and states the rejection it must produce (a substring
//! of the checker's failure message). Variants are made only when the certificate has the
//! feature they tamper with. Uses only the checker's public API (`check`, `check_file`,
//! `model_sha256`): every variant whose reason depends on the data is confirmed by re-checking
//! the whole tampered certificate, and `write_bad_set` re-checks every file it writes.
#![allow(dead_code)]

use dosverify_check::schema::{Certificate, FixedPoint, Leaf, LeafKind, Node, Partition};
use dosverify_check::{check, check_file, model_sha256};
use std::path::Path;

/// One tampered certificate.
#[derive(Clone, Debug)]
pub struct Variant {
    pub name: &'static str,
    pub cert: Certificate,
    /// The failure message must contain this.
    pub reason: String,
}

/// The conditions' partitions by name.
fn part<'a>(c: &'a Certificate, cond: &str) -> Option<&'a Partition> {
    match cond {
        "C1" => Some(&c.conditions.c1.partition),
        "C2" => Some(&c.conditions.c2),
        "C3" => Some(&c.conditions.c3),
        "C4" => Some(&c.conditions.c4),
        "C5" => c.conditions.c5.as_ref(),
        _ => None,
    }
}

fn part_mut<'a>(c: &'a mut Certificate, cond: &str) -> &'a mut Partition {
    match cond {
        "C1" => &mut c.conditions.c1.partition,
        "C2" => &mut c.conditions.c2,
        "C3" => &mut c.conditions.c3,
        "C4" => &mut c.conditions.c4,
        _ => c.conditions.c5.as_mut().expect("C5"),
    }
}

/// Leaves of a kind as (leaf index in tree order, node index, leaf).
fn leaves_of<'a>(c: &'a Certificate, cond: &str, kind: LeafKind) -> Vec<(usize, usize, &'a Leaf)> {
    let Some(p) = part(c, cond) else {
        return vec![];
    };
    p.nodes
        .iter()
        .enumerate()
        .filter_map(|(ni, n)| match n {
            Node::Leaf(l) => Some((ni, &**l)),
            _ => None,
        })
        .enumerate()
        .filter(|(_, (_, l))| l.t == kind)
        .map(|(li, (ni, l))| (li, ni, l))
        .collect()
}

fn leaf_mut<'a>(c: &'a mut Certificate, cond: &str, node: usize) -> &'a mut Leaf {
    match &mut part_mut(c, cond).nodes[node] {
        Node::Leaf(l) => std::sync::Arc::make_mut(l),
        Node::Split(_) => panic!("node {node} of {cond} is not a leaf"),
    }
}

/// `extension_layers` (and `summary.extension.layers`) from the C5 tree.
fn relayer(c: &mut Certificate) {
    let k = leaves_of(c, "C5", LeafKind::Reach)
        .iter()
        .map(|(_, _, l)| l.k.unwrap_or(0))
        .max()
        .unwrap_or(0);
    c.theorem.extension_layers = k;
    if let Some(e) = &mut c.summary.extension {
        e.layers = k;
    }
}

fn rehash(c: &mut Certificate) {
    c.model_sha256 = model_sha256(&c.model);
}

/// The failure of a rejected certificate.
fn failure(c: &Certificate) -> Option<String> {
    let r = check(c);
    (!r.accepted).then(|| r.failure.unwrap_or_default())
}

/// Candidate inputs: `u*`, the corners of `U` and the points halfway to them.
fn input_candidates(c: &Certificate) -> Vec<Vec<f64>> {
    let ub = &c.model.system.input_box;
    let m = ub.len();
    let mut cands: Vec<Vec<f64>> = vec![c.theorem.u_eq.clone()];
    for mask in 0..(1usize << m.min(4)) {
        let corner: Vec<f64> = (0..m)
            .map(|j| {
                if mask >> j & 1 == 1 {
                    ub[j][1]
                } else {
                    ub[j][0]
                }
            })
            .collect();
        for w in [1.0, 0.5] {
            cands.push(
                corner
                    .iter()
                    .zip(&c.theorem.u_eq)
                    .map(|(a, e)| e + w * (a - e))
                    .collect(),
            );
        }
    }
    cands
}

/// A witness of a C4 (else C2) proved leaf that provably fails the decrease test, found by
/// re-checking whole certificates (at most `budget` checks).
fn no_decrease(c: &Certificate, budget: usize) -> Option<(Certificate, &'static str)> {
    let mut left = budget;
    for (cond, what) in [("C4", "sup h4"), ("C2", "sup h2")] {
        for (li, ni, l) in leaves_of(c, cond, LeafKind::Proved).into_iter().take(8) {
            for u in input_candidates(c) {
                if l.u.as_ref() == Some(&u) {
                    continue;
                }
                if left == 0 {
                    return None;
                }
                left -= 1;
                let mut t = c.clone();
                leaf_mut(&mut t, cond, ni).u = Some(u);
                if let Some(f) = failure(&t) {
                    if f.starts_with(&format!("condition {cond}, leaf {li} (")) && f.contains(what)
                    {
                        return Some((t, what));
                    }
                }
            }
        }
    }
    None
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
    let m = c.model.system.inputs.len();

    // A changed weight with the old hash: the hash no longer matches.
    let mut t = c.clone();
    t.model.network.layers[0].weights[0][0] += 0.5;
    push("changed_weight", t, "model_sha256");
    // A changed weight with an updated hash: the output layer's sign flipped, so ω's claims
    // fail somewhere.
    let mut t = c.clone();
    let last = t.model.network.layers.len() - 1;
    for w in t.model.network.layers[last].weights[0].iter_mut() {
        *w = -*w;
    }
    rehash(&mut t);
    if failure(&t).is_some_and(|f| f.starts_with("condition C")) {
        push("changed_weight_rehashed", t, "condition C");
    }
    // A raised ω2: some C4 leaf excluded by ω_lo > ω2 no longer is.
    let mut t = c.clone();
    let raised = c.theorem.omega2 + 1.0 + c.theorem.omega2.abs();
    t.theorem.omega2 = raised;
    t.summary.omega2 = raised;
    if failure(&t).is_some_and(|f| f.starts_with("condition C4")) {
        push("raised_omega2", t, "condition C4");
    }
    // A removed leaf: the last node of C4's tree.
    let mut t = c.clone();
    t.conditions.c4.nodes.pop();
    push("removed_leaf", t, "condition C4: the tree needs more nodes");
    // A witness outside U.
    if m > 0 {
        let target = ["C4", "C2"]
            .into_iter()
            .find_map(|k| leaves_of(c, k, LeafKind::Proved).first().map(|l| (k, l.1)));
        if let Some((cond, ni)) = target {
            let mut t = c.clone();
            let ub = &c.model.system.input_box;
            let mut u = c.theorem.u_eq.clone();
            u[0] = ub[0][1] + (ub[0][1] - ub[0][0]) + 1.0;
            leaf_mut(&mut t, cond, ni).u = Some(u);
            push("witness_outside_u", t, "outside U");
        }
        if let Some((t, what)) = no_decrease(c, 80) {
            push("witness_no_decrease", t, what);
        }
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
    // A version-1 label.
    let mut t = c.clone();
    t.schema_version = 1;
    push("schema_version_1", t, "schema_version 1 is not supported");

    // C5: a witness whose image leaves D⁺ (leaves X, or meets a `none` leaf outside D).
    let reach = leaves_of(c, "C5", LeafKind::Reach);
    if m > 0 {
        'found: for &(li, ni, l) in reach.iter().take(40) {
            for u in input_candidates(c) {
                if l.u.as_ref() == Some(&u) {
                    continue;
                }
                let mut t = c.clone();
                leaf_mut(&mut t, "C5", ni).u = Some(u);
                let Some(f) = failure(&t) else { continue };
                if !f.starts_with(&format!("condition C5, leaf {li} (")) {
                    continue;
                }
                for why in ["is not provably inside X", "of kind none"] {
                    if f.contains(why) {
                        push("c5_witness_leaves_dplus", t, why);
                        break 'found;
                    }
                }
            }
        }
    }
    // C5: a layer lower than the proof allows.
    for &(li, ni, l) in reach.iter().filter(|r| r.2.k.unwrap_or(0) >= 2).take(40) {
        let _ = l;
        let mut t = c.clone();
        leaf_mut(&mut t, "C5", ni).k = Some(1);
        relayer(&mut t);
        if failure(&t).is_some_and(|f| {
            f.starts_with(&format!("condition C5, leaf {li} ("))
                && f.contains("not below this leaf's layer")
        }) {
            push("c5_layer_too_low", t, "not below this leaf's layer");
            break;
        }
    }
    // C5: an image partly in a `none` leaf (a needed reach leaf turned into `none`).
    let top = reach.iter().map(|r| r.2.k.unwrap_or(0)).max().unwrap_or(0);
    let mut needed: Vec<_> = reach.iter().filter(|r| r.2.k.unwrap_or(0) < top).collect();
    needed.sort_by_key(|r| r.2.k);
    for &&(_, ni, _) in needed.iter().take(40) {
        let mut t = c.clone();
        let l = leaf_mut(&mut t, "C5", ni);
        l.t = LeafKind::None;
        l.k = None;
        l.u = None;
        if failure(&t)
            .is_some_and(|f| f.starts_with("condition C5, leaf ") && f.contains("of kind none"))
        {
            push("c5_image_in_none", t, "of kind none");
            break;
        }
    }
    // C5: a reach leaf without a witness.
    if m > 0 {
        if let Some(&(_, ni, _)) = reach.first() {
            let mut t = c.clone();
            leaf_mut(&mut t, "C5", ni).u = None;
            push(
                "c5_reach_without_witness",
                t,
                "reach leaf without a witness",
            );
        }
    }
    out.extend(equilibrium_variants(c));
    out
}

/// The variants of the equilibrium features (cheap: a few checks each), also used by the
/// tool's end-to-end tests on the certificates it generates: for a Krawczyk certificate, a centre
/// box shifted off its fixed point (the box no longer contains its image), one shrunk to the
/// point `x*` and one halved to one side of `x*` in every component (too small to hold the
/// fixed point), a negated preconditioner `Y`, and the claim that the equilibrium is exact; for a
/// certificate without inputs, a witness on a leaf (empty, and with one entry).
pub fn equilibrium_variants(c: &Certificate) -> Vec<Variant> {
    let mut out = Vec::new();
    let mut push = |name: &'static str, cert: Certificate, reason: &str| {
        out.push(Variant {
            name,
            cert,
            reason: reason.to_string(),
        })
    };
    let m = c.model.system.inputs.len();
    let krawczyk = matches!(c.theorem.fixed_point, FixedPoint::Krawczyk { .. });
    // Krawczyk: a centre box shifted off its fixed point, one shrunk to the point x*, and the
    // claim that the equilibrium is exact.
    if krawczyk {
        let mut t = c.clone();
        let dom = &c.model.system.domain;
        for (i, b) in t.theorem.centre.iter_mut().enumerate() {
            let w = (b[1] - b[0]).max(1e-300) * 3.0;
            let mid = 0.5 * (dom[i][0] + dom[i][1]);
            let s = if b[0] > mid { -w } else { w };
            b[0] += s;
            b[1] += s;
        }
        push("krawczyk_shifted_centre", t, "Krawczyk test fails");
        let mut t = c.clone();
        for (b, x) in t.theorem.centre.iter_mut().zip(&c.theorem.x_eq) {
            *b = [*x, *x];
        }
        push("centre_too_small", t.clone(), "Krawczyk test fails");
        t.theorem.fixed_point = FixedPoint::Exact;
        push("exact_claimed", t, "not exactly x_eq");
        // A box too small to hold the fixed point: in every component only the half of B̂ on
        // one side of x* (x* stays in it). The half boxes that miss x̂ cannot pass the test
        // (passing proves a fixed point inside); the first rejected one is kept.
        let n = c.theorem.centre.len();
        for mask in 0..(1usize << n.min(6)) {
            let mut t = c.clone();
            for (i, (b, x)) in t.theorem.centre.iter_mut().zip(&c.theorem.x_eq).enumerate() {
                *b = if mask >> i & 1 == 0 {
                    [b[0], *x]
                } else {
                    [*x, b[1]]
                };
            }
            if failure(&t).is_some_and(|f| f.contains("Krawczyk test fails")) {
                push("centre_misses_fixed_point", t, "Krawczyk test fails");
                break;
            }
        }
        // The preconditioner negated: I − Y·J_F is about 2I, no contraction.
        let mut t = c.clone();
        if let FixedPoint::Krawczyk { y } = &mut t.theorem.fixed_point {
            for v in y.iter_mut().flatten() {
                *v = -*v;
            }
        }
        push("krawczyk_negated_y", t, "Krawczyk test fails");
    }
    // An autonomous certificate with a witness.
    if m == 0 {
        let target = [
            ("C2", LeafKind::Proved),
            ("C4", LeafKind::Proved),
            ("C5", LeafKind::Reach),
        ]
        .into_iter()
        .find_map(|(k, kind)| leaves_of(c, k, kind).first().map(|l| (k, l.1)));
        if let Some((cond, ni)) = target {
            let mut t = c.clone();
            leaf_mut(&mut t, cond, ni).u = Some(vec![]);
            push(
                "autonomous_with_witness",
                t,
                "witness on a system without inputs",
            );
            let mut t = c.clone();
            leaf_mut(&mut t, cond, ni).u = Some(vec![0.0]);
            if let Some(f) = failure(&t) {
                if f.contains("no inputs") || f.contains("without inputs") {
                    let why = if f.contains("witness on a system without inputs") {
                        "witness on a system without inputs"
                    } else {
                        "no inputs"
                    };
                    push("autonomous_with_input_witness", t, why);
                }
            }
        }
    }
    out
}

/// Write every variant of the (accepted) certificate at `cert_path` to `dir` as `NAME.json`
/// with its expected reason in `NAME.reason`; each written file is re-checked.
pub fn write_bad_set(cert_path: &Path, dir: &Path) -> Result<Vec<String>, String> {
    write_bad_set_of(cert_path, dir, variants)
}

/// As `write_bad_set`, with the variants chosen by `which` (e.g. `equilibrium_variants` for a
/// Krawczyk or autonomous certificate, whose generic variants would only repeat the 2-D set).
pub fn write_bad_set_of(
    cert_path: &Path,
    dir: &Path,
    which: fn(&Certificate) -> Vec<Variant>,
) -> Result<Vec<String>, String> {
    let rep = check_file(cert_path)?;
    if !rep.accepted {
        return Err(format!(
            "{} is not accepted ({}); tampered variants of it would prove nothing",
            cert_path.display(),
            rep.failure.unwrap_or_default()
        ));
    }
    let text = std::fs::read_to_string(cert_path).map_err(|e| e.to_string())?;
    let cert: Certificate = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let stem = cert_path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "cert".into());
    let mut names = Vec::new();
    for v in which(&cert) {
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
