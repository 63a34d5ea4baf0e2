//! End-to-end checks on the tiny hand-built certificate: accepted as is; every tampered variant
//! rejected for its stated reason, in memory and through a file; the CLI's exit codes.
#![allow(clippy::needless_range_loop)]

mod common;

use common::tiny_cert;
use dosverify_check::schema::Node;
use dosverify_check::{check, check_file, tamper};

#[test]
fn tiny_certificate_is_accepted() {
    let rep = check(&tiny_cert());
    assert!(
        rep.accepted,
        "rejected: {:?}\nfacts: {:#?}",
        rep.failure, rep.facts
    );
    let t = rep.theorem.unwrap();
    assert!(t.contains("ω2 = 0.95"), "{t}");
    assert!(rep
        .facts
        .iter()
        .any(|f| f.contains("condition C4: all 12 leaves")));
}

#[test]
fn every_tampered_variant_is_rejected_for_its_reason() {
    let vs = tamper::variants(&tiny_cert());
    let names: Vec<&str> = vs.iter().map(|v| v.name).collect();
    for want in [
        "changed_weight",
        "changed_weight_rehashed",
        "raised_omega2",
        "removed_leaf",
        "witness_outside_u",
        "witness_no_decrease",
        "changed_p",
        "wrong_hash",
        "nan",
    ] {
        assert!(names.contains(&want), "variant {want} missing: {names:?}");
    }
    for v in &vs {
        let rep = check(&v.cert);
        assert!(!rep.accepted, "{} accepted", v.name);
        let f = rep.failure.unwrap();
        assert!(
            f.contains(&v.reason),
            "{}: failure \"{f}\" lacks \"{}\"",
            v.name,
            v.reason
        );
    }
}

#[test]
fn tampered_files_are_rejected_and_written_sets_verify() {
    let dir = std::env::temp_dir().join(format!("dosverify-check-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cp = dir.join("tiny.json");
    std::fs::write(&cp, serde_json::to_string(&tiny_cert()).unwrap()).unwrap();
    assert!(check_file(&cp).unwrap().accepted);
    let out = dir.join("bad");
    let names = tamper::write_bad_set(&cp, &out).unwrap();
    assert!(names.len() >= 9);
    // The NaN became a JSON null and is still rejected (not an unreadable file).
    let nan = out.join("tiny.nan.json");
    let rep = check_file(&nan).unwrap();
    assert!(!rep.accepted);
    assert!(rep
        .failure
        .unwrap()
        .contains("non-finite number at model.network.layers[0].weights[0][0]"));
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

#[test]
fn specific_rejections() {
    // A C1 local leaf outside the local box.
    let mut c = tiny_cert();
    c.conditions.c1.local_radius = vec![0.2];
    let f = check(&c).failure.unwrap();
    assert!(
        f.contains("condition C1, leaf 1") && f.contains("local box"),
        "{f}"
    );
    // A C2 excluded leaf that is not excluded.
    let mut c = tiny_cert();
    c.theorem.c1 = 0.2;
    c.summary.c1 = 0.2;
    let f = check(&c).failure.unwrap();
    assert!(f.contains("condition C"), "{f}");
    // Summary counts.
    let mut c = tiny_cert();
    c.summary.conditions.get_mut("c3").unwrap().proved = 5;
    let f = check(&c).failure.unwrap();
    assert!(f.contains("summary: c3 counts"), "{f}");
    // Volume claim too large.
    let mut c = tiny_cert();
    c.summary.certified_volume_fraction = 0.94;
    let f = check(&c).failure.unwrap();
    assert!(f.contains("certified_volume_fraction"), "{f}");
    // A d flag on a leaf above ω2.
    let mut c = tiny_cert();
    if let Node::Leaf(l) = &mut c.conditions.c4.nodes[7] {
        l.d = Some(true);
    }
    let f = check(&c).failure.unwrap();
    assert!(
        f.contains("condition C4, leaf 1") && f.contains("marked d"),
        "{f}"
    );
    // Split node out of range and extra nodes.
    let mut c = tiny_cert();
    c.conditions.c3.nodes[0] = Node::Split(1);
    assert!(check(&c).failure.unwrap().contains("splits dimension 1"));
    let mut c = tiny_cert();
    c.conditions.c2.nodes.push(c.conditions.c2.nodes[5].clone());
    assert!(check(&c).failure.unwrap().contains("extra nodes"));
    // Equilibrium not exact.
    let mut c = tiny_cert();
    c.model.system.dynamics = vec!["x + 0.5*u + 1e-300".into()];
    c.model_sha256 = dosverify_check::model_sha256(&c.model);
    assert!(check(&c).failure.unwrap().contains("not exactly x_eq"));
    // Unproved regions listed apart from the tree must be excluded at the final levels.
    let mut c = tiny_cert();
    c.unproved.push(dosverify_check::schema::UnprovedRegion {
        condition: "C4".into(),
        lo: vec![0.9],
        hi: vec![1.0],
        kind: "unknown".into(),
        why: "test".into(),
        forced_level: 0.9,
    });
    let f = check(&c).failure.unwrap();
    assert!(f.starts_with("unproved[0] (condition C4"), "{f}");
    c.unproved[0].lo = vec![0.97];
    assert!(check(&c).accepted);
    // Unknown leaves must still satisfy the excluded test.
    let mut c = tiny_cert();
    if let Node::Leaf(l) = &mut c.conditions.c3.nodes[5] {
        l.t = "unknown".into();
    }
    c.summary.conditions.get_mut("c3").unwrap().proved = 5;
    c.summary.conditions.get_mut("c3").unwrap().unknown = 1;
    c.summary.conditions.get_mut("c3").unwrap().status = "partial".into();
    let f = check(&c).failure.unwrap();
    assert!(
        f.contains("condition C3, leaf 1") && f.contains("unknown leaf needs"),
        "{f}"
    );
}
