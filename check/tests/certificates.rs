//! End-to-end checks on hand-built certificates: the tiny one and one per version-2 feature (the
//! vertex form, the ellipsoidal input bound at its edge, a Krawczyk centre box, an autonomous
//! system, a C5 extension with two or more layers) are ACCEPTED; every tampered variant of each
//! is REJECTED for its stated reason, in memory and through files; specific rejections; the CLI's
//! exit codes.
#![allow(clippy::needless_range_loop)]

mod common;

use common::certs::{
    autonomous_cert, c5_cert, edge_cert, krawczyk_cert, skeleton, sv, vertices_cert, Spec,
};
use common::{abs_net, leaf, tamper, tiny_cert, walk};
use dosverify_check::schema::*;
use dosverify_check::{check, check_file, model_sha256};

fn accepted(c: &Certificate) -> dosverify_check::Report {
    let rep = check(c);
    assert!(
        rep.accepted,
        "rejected: {:?}\nfacts: {:#?}",
        rep.failure, rep.facts
    );
    rep
}

fn rejected(c: &Certificate) -> String {
    let rep = check(c);
    assert!(!rep.accepted, "accepted: {:#?}", rep.facts);
    rep.failure.unwrap()
}

fn rehash(c: &mut Certificate) {
    c.model_sha256 = model_sha256(&c.model);
}

#[test]
fn tiny_certificate_is_accepted() {
    let rep = accepted(&tiny_cert());
    let t = rep.theorem.unwrap();
    assert!(t.contains("ω2 = 0.95"), "{t}");
    assert!(t.contains("x̂ = x* = [0]"), "{t}");
    assert!(t.contains("D⁺ = D (no extension)"), "{t}");
    assert!(rep
        .facts
        .iter()
        .any(|f| f.contains("condition C4: all 12 leaves")));
    assert!(rep.facts.iter().any(|f| f.contains("C1 input bound")));
}

#[test]
fn feature_certificates_are_accepted() {
    // Vertex form: 4 vertices.
    let rep = accepted(&vertices_cert());
    assert!(
        rep.facts
            .iter()
            .any(|f| f.contains("vertex form: 4 vertices")),
        "{:#?}",
        rep.facts
    );
    // Krawczyk: the centre box and its width are named.
    let c = krawczyk_cert();
    let rep = accepted(&c);
    let t = rep.theorem.unwrap();
    assert!(
        t.contains("the unique equilibrium x̂ of the closed loop in B̂ = "),
        "{t}"
    );
    assert!(t.contains("(width 2.0e-14"), "{t}");
    // Autonomous: a domain of attraction, no inputs mentioned.
    let c = autonomous_cert();
    let rep = accepted(&c);
    let t = rep.theorem.unwrap();
    assert!(t.contains("converges to the equilibrium"), "{t}");
    assert!(t.contains("domain of attraction"), "{t}");
    assert!(!t.contains("input") && !t.contains("witness"), "{t}");
    assert!(c.theorem.extension_layers >= 1);
    // C5: at least two layers, reach and in_d leaves counted.
    let c = c5_cert();
    assert!(
        c.theorem.extension_layers >= 2,
        "layers {}",
        c.theorem.extension_layers
    );
    let rep = accepted(&c);
    assert!(rep.stats["c5.reach"] > 0.0 && rep.stats["c5.in_d"] > 0.0);
    let t = rep.theorem.unwrap();
    assert!(
        t.contains(&format!("layers 1..{}", c.theorem.extension_layers)),
        "{t}"
    );
    // The C5 bound is the larger one here (D = E_c2 only).
    assert!(c.summary.certified_volume_fraction > 1.5 * c.summary.omega_volume_fraction);
}

fn all_certs() -> Vec<(&'static str, Certificate)> {
    vec![
        ("tiny", tiny_cert()),
        ("edge", edge_cert()),
        ("vertices", vertices_cert()),
        ("krawczyk", krawczyk_cert()),
        ("autonomous", autonomous_cert()),
        ("c5", c5_cert()),
    ]
}

#[test]
fn every_tampered_variant_is_rejected_for_its_reason() {
    let common = [
        "changed_weight",
        "changed_weight_rehashed",
        "raised_omega2",
        "removed_leaf",
        "changed_p",
        "wrong_hash",
        "nan",
        "schema_version_1",
    ];
    let expect: &[(&str, &[&str])] = &[
        ("tiny", &["witness_outside_u", "witness_no_decrease"]),
        ("edge", &["witness_outside_u", "witness_no_decrease"]),
        ("vertices", &["witness_outside_u", "witness_no_decrease"]),
        (
            "krawczyk",
            &[
                "witness_outside_u",
                "krawczyk_shifted_centre",
                "centre_too_small",
                "exact_claimed",
                "krawczyk_negated_y",
                "centre_misses_fixed_point",
            ],
        ),
        (
            "autonomous",
            &[
                "autonomous_with_witness",
                "autonomous_with_input_witness",
                "c5_image_in_none",
            ],
        ),
        (
            "c5",
            &[
                "witness_outside_u",
                "c5_witness_leaves_dplus",
                "c5_layer_too_low",
                "c5_image_in_none",
                "c5_reach_without_witness",
            ],
        ),
    ];
    let mut total = 0;
    for (name, c) in all_certs() {
        accepted(&c);
        let vs = tamper::variants(&c);
        let names: Vec<&str> = vs.iter().map(|v| v.name).collect();
        let extra = expect.iter().find(|e| e.0 == name).unwrap().1;
        for want in common.iter().chain(extra) {
            assert!(
                names.contains(want),
                "{name}: variant {want} missing: {names:?}"
            );
        }
        for v in &vs {
            let f = rejected(&v.cert);
            assert!(
                f.contains(&v.reason),
                "{name}/{}: failure \"{f}\" lacks \"{}\"",
                v.name,
                v.reason
            );
            total += 1;
        }
    }
    println!("{total} tampered variants rejected for their reasons");
    assert!(total >= 60, "only {total} variants");
}

#[test]
fn tampered_files_are_rejected_and_written_sets_verify() {
    let dir = std::env::temp_dir().join(format!("dosverify-check-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, c) in [("tiny", tiny_cert()), ("c5", c5_cert())] {
        let cp = dir.join(format!("{name}.json"));
        std::fs::write(&cp, serde_json::to_string(&c).unwrap()).unwrap();
        assert!(check_file(&cp).unwrap().accepted);
        let out = dir.join("bad");
        let names = tamper::write_bad_set(&cp, &out).unwrap();
        assert!(names.len() >= 10, "{names:?}");
        // The NaN became a JSON null and is still rejected (not an unreadable file).
        let rep = check_file(&out.join(format!("{name}.nan.json"))).unwrap();
        assert!(!rep.accepted);
        assert!(rep
            .failure
            .unwrap()
            .contains("non-finite number at model.network.layers[0].weights[0][0]"));
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn version_1_is_refused_with_a_clear_message() {
    let want = "schema_version 1 is not supported by this checker (it reads 2 and 3): re-certify the model with the current dosverify";
    let mut c = tiny_cert();
    c.schema_version = 1;
    assert_eq!(rejected(&c), want);
    // A version-1 file does not even parse as version 2: the refusal comes before parsing.
    let dir = std::env::temp_dir().join(format!("dosverify-check-v1-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut v: serde_json::Value = serde_json::to_value(tiny_cert()).unwrap();
    v["schema_version"] = 1.into();
    v["theorem"].as_object_mut().unwrap().remove("centre");
    let p = dir.join("v1.json");
    std::fs::write(&p, v.to_string()).unwrap();
    let rep = check_file(&p).unwrap();
    assert_eq!(rep.failure.as_deref(), Some(want));
    assert_eq!(dosverify_check::run_cli(&[p.display().to_string()]), 1);
    // A schema this checker does not know is unreadable (exit 2), not a rejection
    // (tests/version_pinning.rs).
    v["schema_version"] = 4.into();
    std::fs::write(&p, v.to_string()).unwrap();
    let f = check_file(&p).unwrap_err();
    assert!(
        f.contains("schema_version 4 is unknown to this checker"),
        "{f}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn cli_exit_codes() {
    let dir = std::env::temp_dir().join(format!("dosverify-check-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.json");
    std::fs::write(&good, serde_json::to_string(&tiny_cert()).unwrap()).unwrap();
    let mut bad = tiny_cert();
    bad.theorem.delta_omega = 0.6;
    let badp = dir.join("bad.json");
    std::fs::write(&badp, serde_json::to_string(&bad).unwrap()).unwrap();
    let junk = dir.join("junk.json");
    std::fs::write(&junk, "{\"format\": 3").unwrap();
    let arg = |p: &std::path::Path| vec![p.display().to_string()];
    assert_eq!(dosverify_check::run_cli(&arg(&good)), 0);
    assert_eq!(
        dosverify_check::run_cli(&[good.display().to_string(), "--json".into()]),
        0
    );
    assert_eq!(dosverify_check::run_cli(&arg(&badp)), 1);
    assert_eq!(dosverify_check::run_cli(&arg(&junk)), 2);
    assert_eq!(dosverify_check::run_cli(&arg(&dir.join("missing.json"))), 2);
    assert_eq!(dosverify_check::run_cli(&[]), 2);
    // --make-bad left the checker.
    assert_eq!(
        dosverify_check::run_cli(&[
            "--make-bad".into(),
            good.display().to_string(),
            dir.display().to_string()
        ]),
        2
    );
    // The stand-alone binary behaves the same.
    let bin = env!("CARGO_BIN_EXE_dosverify-check");
    let st = std::process::Command::new(bin).arg(&good).output().unwrap();
    assert_eq!(st.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&st.stdout).starts_with("ACCEPTED"));
    let st = std::process::Command::new(bin).arg(&badp).output().unwrap();
    assert_eq!(st.status.code(), Some(1));
    let out = String::from_utf8_lossy(&st.stdout);
    assert!(out.starts_with("REJECTED"), "{out}");
    assert!(out.contains("condition C4, leaf"), "{out}");
    std::fs::remove_dir_all(&dir).ok();
}

fn leaf_node(p: &mut Partition, li: usize) -> &mut Leaf {
    let ni = walk(p)[li].node;
    match &mut p.nodes[ni] {
        Node::Leaf(l) => std::sync::Arc::make_mut(l),
        _ => unreachable!(),
    }
}

#[test]
fn specific_rejections() {
    // A C1 local leaf outside the local box.
    let mut c = tiny_cert();
    c.conditions.c1.local_radius = vec![0.2];
    let f = rejected(&c);
    assert!(
        f.contains("condition C1, leaf 1") && f.contains("local box"),
        "{f}"
    );
    // A C2 excluded leaf that is not excluded.
    let mut c = tiny_cert();
    c.theorem.c1 = 0.2;
    c.summary.c1 = 0.2;
    assert!(rejected(&c).contains("condition C"));
    // Summary counts, keys, extension layers.
    let mut c = tiny_cert();
    c.summary.conditions.get_mut("c3").unwrap().proved = 5;
    assert!(rejected(&c).contains("summary: c3 counts"));
    let mut c = tiny_cert();
    let c1 = c.summary.conditions["c1"].clone();
    c.summary.conditions.insert("c5".into(), c1);
    assert!(rejected(&c).contains("summary: conditions must have exactly the keys"));
    let mut c = c5_cert();
    c.summary.conditions.remove("c5");
    assert!(rejected(&c).contains("summary: conditions must have exactly the keys"));
    let mut c = c5_cert();
    c.summary.extension.as_mut().unwrap().layers += 1;
    assert!(rejected(&c).contains("extension.layers"));
    let mut c = c5_cert();
    c.summary.conditions.get_mut("c5").unwrap().excluded += 1;
    assert!(rejected(&c).contains("summary: c5 counts (in_d+reach, none"));
    // Volume claims too large (the tiny claims are exactly the bound 0.9375).
    let mut c = tiny_cert();
    c.summary.certified_volume_fraction = 0.94;
    assert!(rejected(&c).contains("certified_volume_fraction"));
    let mut c = tiny_cert();
    c.summary.omega_volume_fraction = 0.94;
    assert!(rejected(&c).contains("omega_volume_fraction"));
    let mut c = c5_cert();
    c.summary.certified_volume_fraction = c.summary.certified_volume_fraction.next_up();
    assert!(rejected(&c).contains("certified_volume_fraction"));
    // A d flag on a leaf above ω2.
    let mut c = tiny_cert();
    if let Node::Leaf(l) = &mut c.conditions.c4.nodes[7] {
        std::sync::Arc::make_mut(l).d = Some(true);
    }
    let f = rejected(&c);
    assert!(
        f.contains("condition C4, leaf 1") && f.contains("marked d"),
        "{f}"
    );
    // Split node out of range and extra nodes.
    let mut c = tiny_cert();
    c.conditions.c3.nodes[0] = Node::Split(1);
    assert!(rejected(&c).contains("splits dimension 1"));
    let mut c = tiny_cert();
    c.conditions.c2.nodes.push(c.conditions.c2.nodes[5].clone());
    assert!(rejected(&c).contains("extra nodes"));
    // Equilibrium not exact.
    let mut c = tiny_cert();
    c.model.system.dynamics = vec!["x + 0.5*u + 1e-300".into()];
    rehash(&mut c);
    assert!(rejected(&c).contains("not exactly x_eq"));
    // "exact" with a centre box that is not the point x*.
    let mut c = tiny_cert();
    c.theorem.centre = vec![[-1e-9, 1e-9]];
    assert!(rejected(&c).contains("needs the point centre box"));
    // A centre box outside X, and not inside L.
    let mut c = krawczyk_cert();
    c.theorem.centre = vec![[0.5, 1.5]];
    assert!(rejected(&c).contains("is not inside X"));
    let mut c = krawczyk_cert();
    c.conditions.c1.local_radius = vec![1e-15];
    let f = rejected(&c);
    assert!(
        f.contains("not inside the local box") || f.contains("region"),
        "{f}"
    );
    // Krawczyk with x* outside B̂ (B̂ still passes the test: it holds x̂, not x*).
    let mut c = krawczyk_cert();
    c.theorem.x_eq = vec![0.2 + 5e-14];
    c.model.system.equilibrium.as_mut().unwrap().x = vec![0.2 + 5e-14];
    rehash(&mut c);
    assert!(rejected(&c).contains("is not in the centre box"));
    // Unproved regions listed apart from the tree must be excluded at the final levels.
    let mut c = tiny_cert();
    c.unproved.push(UnprovedRegion {
        condition: "C4".into(),
        lo: vec![0.9],
        hi: vec![1.0],
        kind: LeafKind::Unknown,
        why: "test".into(),
        forced_level: 0.9,
    });
    let f = rejected(&c);
    assert!(f.starts_with("unproved[0] (condition C4"), "{f}");
    c.unproved[0].lo = vec![0.97];
    accepted(&c);
    c.unproved[0].kind = LeafKind::Proved;
    assert!(rejected(&c).contains("is not unknown/refuted"));
    // Unknown leaves must still satisfy the excluded test.
    let mut c = tiny_cert();
    if let Node::Leaf(l) = &mut c.conditions.c3.nodes[5] {
        std::sync::Arc::make_mut(l).t = LeafKind::Unknown;
    }
    let s = c.summary.conditions.get_mut("c3").unwrap();
    s.proved = 5;
    s.unknown = 1;
    s.status = "partial".into();
    let f = rejected(&c);
    assert!(
        f.contains("condition C3, leaf 1") && f.contains("unknown leaf needs"),
        "{f}"
    );
    // Attributes: u on an excluded leaf, k outside C5, a C5 kind in C1, a C1 kind in C5.
    let mut c = tiny_cert();
    leaf_node(&mut c.conditions.c2, 2).u = Some(vec![0.0]);
    assert!(rejected(&c).contains("a witness `u` is only allowed"));
    let mut c = tiny_cert();
    leaf_node(&mut c.conditions.c4, 0).k = Some(1);
    assert!(rejected(&c).contains("a layer `k` is only allowed on C5 reach leaves"));
    let mut c = tiny_cert();
    leaf_node(&mut c.conditions.c1.partition, 0).t = LeafKind::InD;
    assert!(rejected(&c).contains("leaf kind \"in_d\" is not allowed in condition C1"));
    let mut c = c5_cert();
    *leaf_node(c.conditions.c5.as_mut().unwrap(), 0) = leaf(LeafKind::Excluded);
    assert!(rejected(&c).contains("is not allowed in condition C5"));
    // C5: a reach leaf without k, with k = 0; extension_layers off by one; region not X.
    let mut c = c5_cert();
    let li = walk(c.conditions.c5.as_ref().unwrap())
        .iter()
        .position(|l| l.leaf.t == LeafKind::Reach && l.leaf.k == Some(1))
        .unwrap();
    leaf_node(c.conditions.c5.as_mut().unwrap(), li).k = Some(0);
    assert!(rejected(&c).contains("layers start at 1"));
    leaf_node(c.conditions.c5.as_mut().unwrap(), li).k = None;
    let f = rejected(&c);
    assert!(f.contains("without a layer"), "{f}");
    let mut c = c5_cert();
    c.theorem.extension_layers += 1;
    assert!(rejected(&c).contains("theorem: extension_layers"));
    let mut c = c5_cert();
    c.conditions.c5.as_mut().unwrap().region[0][0] = -0.99;
    assert!(rejected(&c).contains("condition C5: region"));
    // An in_d leaf outside D.
    let mut c = c5_cert();
    let li = walk(c.conditions.c5.as_ref().unwrap())
        .iter()
        .position(|l| l.leaf.t == LeafKind::None || l.leaf.t == LeafKind::Reach)
        .unwrap();
    let l = leaf_node(c.conditions.c5.as_mut().unwrap(), li);
    l.t = LeafKind::InD;
    l.k = None;
    l.u = None;
    common::fill_summary(&mut c);
    let f = rejected(&c);
    assert!(
        f.contains(&format!("condition C5, leaf {li} ")) && f.contains("in_d leaf needs"),
        "{f}"
    );
}

#[test]
fn ellipsoidal_input_bound_at_its_edge() {
    // ρ = sqrt(c1·K²) = 1 exactly: u* + K(x − x*) reaches ±1 on E_c1 = [−0.5, 0.5].
    let c = edge_cert();
    let rep = accepted(&c);
    assert!(
        rep.facts.iter().any(|f| f.contains("ρ = [1e0]")),
        "{:#?}",
        rep.facts
    );
    // Just past it: c1 one ulp larger ...
    let mut t = c.clone();
    t.theorem.c1 = t.theorem.c1.next_up();
    t.summary.c1 = t.theorem.c1;
    let f = rejected(&t);
    assert!(
        f.contains("ellipsoidal input bound fails for input 0"),
        "{f}"
    );
    // ... or U one ulp smaller.
    let mut t = c.clone();
    t.model.system.input_box[0][1] = 1.0f64.next_down();
    rehash(&mut t);
    let f = rejected(&t);
    assert!(
        f.contains("ellipsoidal input bound fails for input 0"),
        "{f}"
    );
    // The old v1 test u* + K(L − x*) ⊆ U is gone: L = [−0.45, 0.45] maps to [−0.9, 0.9] here,
    // and C1 proved leaves outside L carry no input test (their inputs are covered on E_c1).
    let mut t = c.clone();
    t.conditions.c1.local_radius = vec![0.6];
    accepted(&t);
}

#[test]
fn vertex_form_limit_and_failure() {
    // 4 states, every Jacobian entry of nonzero width: 2^16 vertices exceed 2^12.
    let mut c = skeleton(Spec {
        states: vec!["x1", "x2", "x3", "x4"],
        inputs: vec![],
        dynamics: sv(&[
            "0.5*x1 + 0.001*(x1 + x2 + x3 + x4)^2",
            "0.5*x2 + 0.001*(x1 + x2 + x3 + x4)^2",
            "0.5*x3 + 0.001*(x1 + x2 + x3 + x4)^2",
            "0.5*x4 + 0.001*(x1 + x2 + x3 + x4)^2",
        ]),
        input_box: vec![],
        domain: vec![[-1.0, 1.0]; 4],
        x_eq: vec![0.0; 4],
        u_eq: vec![],
        p: (0..4)
            .map(|i| (0..4).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
            .collect(),
        k: vec![],
        c1: 0.1,
        kappa: 0.5,
        c2: 0.2,
        delta_nu: 0.01,
        omega: (-1.0, -1.0, 0.1),
        network: abs_net(4, 0),
        centre: vec![[0.0, 0.0]; 4],
        fixed_point: FixedPoint::Exact,
        local_radius: vec![0.4; 4],
        local_method: LocalMethod::Vertices,
        c1_region: vec![[-0.4, 0.4]; 4],
        c2_region: vec![[-0.5, 0.5]; 4],
    });
    let f = rejected(&c);
    assert!(f.contains("2^16 vertices exceed the limit 2^12"), "{f}");
    // The margin form handles it.
    c.conditions.c1.local_method = LocalMethod::Margin;
    let f = rejected(&c);
    assert!(!f.contains("condition C1: local"), "{f}");
    // A vertex that fails: κ so large that (1−κ)P − A_vᵀPA_v is indefinite at some vertex.
    let mut c = vertices_cert();
    c.theorem.kappa = 0.68;
    let f = rejected(&c);
    assert!(f.contains("fails at vertex"), "{f}");
}

#[test]
fn witnesses_without_inputs_and_with() {
    // Autonomous: a reach leaf with a witness is rejected too.
    let c = autonomous_cert();
    let li = walk(c.conditions.c5.as_ref().unwrap())
        .iter()
        .position(|l| l.leaf.t == LeafKind::Reach)
        .unwrap();
    let mut t = c.clone();
    leaf_node(t.conditions.c5.as_mut().unwrap(), li).u = Some(vec![]);
    assert!(rejected(&t).contains("witness on a system without inputs"));
    // With inputs, a C2 proved leaf needs one.
    let mut t = tiny_cert();
    leaf_node(&mut t.conditions.c2, 0).u = None;
    assert!(rejected(&t).contains("proved leaf without a witness input"));
    // An autonomous system's K must have no rows and u_eq no entries.
    let mut t = c.clone();
    t.theorem.u_eq = vec![0.0];
    assert!(rejected(&t).contains("x_eq / u_eq must have 2 / 0 entries"));
    let _ = leaf(LeafKind::None);
}

#[test]
fn which_equilibria_are_exact() {
    // x+ = 0.5x + 0.1 at x* = 0.2 is exact in floating point (0.5·0.2 = 0.1 and 0.1 + 0.1 = 0.2
    // exactly), so "exact" is right there; 0.3x + 0.14 at 0.2 is not, and needs Krawczyk.
    let mut c = krawczyk_cert();
    c.model.system.dynamics = sv(&["0.5*x + 0.1 + 0.5*u"]);
    c.theorem.centre = vec![[0.2, 0.2]];
    c.theorem.fixed_point = FixedPoint::Exact;
    rehash(&mut c);
    let rep = check(&c);
    assert!(
        rep.facts
            .iter()
            .any(|f| f.starts_with("fixed point: f(x*, u*) = x* exactly")),
        "{:?}",
        rep.failure
    );
    let mut c = krawczyk_cert();
    c.theorem.centre = vec![[0.2, 0.2]];
    c.theorem.fixed_point = FixedPoint::Exact;
    assert!(rejected(&c).contains("is not exactly x_eq[0] = 0.2"));
}

/// C4 boxes inside `E_c2` are exempt (the ν-controller drives there): with `ω1` lowered to 0.5
/// the tiny certificate's four excluded C4 leaves of `[−0.75, 0.75]` meet the band (`ω = |x|`)
/// and are admissible only because `ν_hi ≤ c2`; a band box that reaches outside
/// `E_c2` may not be excluded.
#[test]
fn c4_boxes_inside_e_c2_are_exempt_and_only_those() {
    let lowered = || {
        let mut c = tiny_cert();
        c.theorem.omega1 = 0.5;
        c.summary.omega1 = 0.5;
        c
    };
    let c = lowered();
    let ls: Vec<([f64; 2], LeafKind)> = walk(&c.conditions.c4)
        .iter()
        .map(|l| (l.bx[0], l.leaf.t))
        .collect();
    let (w1, w2, c2) = (c.theorem.omega1, c.theorem.omega2, c.theorem.c2);
    let mut exempt = 0;
    for &([lo, hi], kind) in &ls {
        let (wlo, whi) = if lo < 0.0 && hi > 0.0 {
            (0.0, lo.abs().max(hi.abs()))
        } else {
            (lo.abs().min(hi.abs()), lo.abs().max(hi.abs()))
        };
        let in_band = !(wlo > w2 || whi < w1);
        if kind == LeafKind::Excluded && in_band {
            assert!(lo * lo <= c2 && hi * hi <= c2, "{lo} {hi}");
            exempt += 1;
        }
    }
    assert_eq!(exempt, 4, "leaves excluded only by ν_hi ≤ c2");
    accepted(&c);
    // [0.875, 0.9375]: in the band, ν_hi = 0.879 > c2 = 0.81.
    let mut c = lowered();
    let li = ls.iter().position(|(b, _)| *b == [0.875, 0.9375]).unwrap();
    *leaf_node(&mut c.conditions.c4, li) = leaf(LeafKind::Excluded);
    let s = c.summary.conditions.get_mut("c4").unwrap();
    s.proved -= 1;
    s.excluded += 1;
    let f = rejected(&c);
    assert!(
        f.contains("condition C4") && f.contains("ν_hi(B) ≤ c2"),
        "{f}"
    );
}

/// Held C5 witnesses (`s`): the top layer of the C5 certificate moved one layer down with its
/// witness held for two steps (`0.6²·B` lands where `0.6·B` of the layer below did) is
/// ACCEPTED and the theorem counts the held steps; without the hold, with a hold of 1 or 65, on
/// an `in_d` leaf, or with a witness whose second step leaves X it is REJECTED.
#[test]
fn held_witnesses_are_checked_step_by_step() {
    let mut c = c5_cert();
    let top = c.theorem.extension_layers;
    assert!(top >= 2, "{top} layers");
    let part = c.conditions.c5.as_mut().unwrap();
    let held: Vec<usize> = walk(part)
        .iter()
        .enumerate()
        .filter(|(_, l)| l.leaf.t == LeafKind::Reach && l.leaf.k == Some(top))
        .map(|(i, _)| i)
        .collect();
    assert!(!held.is_empty());
    for &li in &held {
        let l = leaf_node(part, li);
        l.k = Some(top - 1);
        l.s = Some(2);
    }
    c.theorem.extension_layers = top - 1;
    common::fill_summary(&mut c);
    let rep = accepted(&c);
    let t = rep.theorem.unwrap();
    assert!(t.contains("held for that leaf's s steps"), "{t}");
    // Layers 1..top−1, the last one's longest hold 2: `top` steps in the extension.
    assert!(t.contains(&format!("for at most {top} steps until")), "{t}");

    fn c5(c: &mut Certificate) -> &mut Partition {
        c.conditions.c5.as_mut().unwrap()
    }
    let mut bad = c.clone();
    leaf_node(c5(&mut bad), held[0]).s = None;
    let f = rejected(&bad);
    assert!(f.contains("is not provably in D"), "{f}");
    for (s, why) in [(1, "must be at least 2"), (65, "must be at most 64")] {
        let mut bad = c.clone();
        leaf_node(c5(&mut bad), held[0]).s = Some(s);
        let f = rejected(&bad);
        assert!(f.contains(why), "{f}");
    }
    let mut bad = c.clone();
    let li = walk(c5(&mut bad))
        .iter()
        .position(|l| l.leaf.t == LeafKind::InD)
        .unwrap();
    leaf_node(c5(&mut bad), li).s = Some(2);
    let f = rejected(&bad);
    assert!(
        f.contains("a hold `s` is only allowed on C5 reach leaves"),
        "{f}"
    );
    // u = 1 held twice on a leaf with x1 ≤ 0.75 (and x1_hi > 5/9): 0.6·x1 + 0.5 ≤ 0.95 stays in
    // X, the second step reaches above 1.
    let mut bad = c.clone();
    let li = walk(c5(&mut bad))
        .iter()
        .position(|l| {
            l.leaf.t == LeafKind::Reach && l.bx[0][1] <= 0.75 && l.bx[0][1] > 5.0 / 9.0 + 1e-3
        })
        .expect("a reach leaf with x1_hi in (5/9, 0.75]");
    let l = leaf_node(c5(&mut bad), li);
    l.u = Some(vec![1.0]);
    l.s = Some(2);
    let f = rejected(&bad);
    assert!(f.contains("step 2 of the hold"), "{f}");
}
