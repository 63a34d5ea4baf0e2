//! The policy mode end to end on the bundled 2-D model with the saturated feedback as its policy
//! (`linear_policy`, exact): the certificate has C5 reach leaves and C4 proved leaves whose
//! witness is the policy (`w`), it is ACCEPTED, and it is REJECTED when the policy is changed so that those leaves no
//! longer hold (the leaves' images are re-computed from the weights in the file). Bad policies —
//! wrong shapes, an unknown centre, non-finite weights — are exit 2 naming the field under
//! `policy`; `"policy": "only"` without a policy is exit 2 naming the setting.

use dosverify::certify::{self, CertifySettings};
use dosverify::schema::{Certificate, ModelFile, Node, Partition, WitnessKind};
use dosverify::settings::PolicyMode;
use dosverify::system::System;
use std::process::Command;

fn model_with_policy() -> ModelFile {
    let text = std::fs::read_to_string("certs/paper_2d.model.json").expect("bundled model");
    let mut m: ModelFile = serde_json::from_str(&text).expect("model parses");
    let sys = System::from_spec(m.system.clone(), "certs/paper_2d.model.json").unwrap();
    m.policy = Some(dosverify::policy::train::linear_policy(
        &sys,
        &m.baseline,
        2,
        7,
    ));
    m
}

fn settings(m: &ModelFile) -> (CertifySettings, dosverify::baseline::BaselineSettings) {
    let (cs, bs) = dosverify::settings::from_model(m, "model.json").expect("settings");
    (
        CertifySettings {
            // The policy as the only witness, so that C4's proved leaves use it too (with the
            // constants as well, none needs it on this system).
            policy: PolicyMode::Only,
            // Short holds keep the test quick; the policy still has to move boxes into D.
            policy_hold: 8,
            // The band the policy proves (found by the level search from the sampled target
            // 0.7234 in a 178 s first pass; pinned to keep the test at seconds).
            omega2: Some(0.42),
            ..cs
        },
        bs,
    )
}

/// Reach leaves of C5 whose witness is the policy.
fn policy_leaves(p: &Partition) -> usize {
    p.nodes
        .iter()
        .filter(|n| matches!(n, Node::Leaf(l) if l.w == Some(WitnessKind::Policy)))
        .count()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("policy_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn policy_leaves_are_accepted_and_a_changed_policy_is_rejected() {
    let m = model_with_policy();
    let (cs, bs) = settings(&m);
    let out = certify::certify(&m, &cs, &bs, true).expect("certify");
    let cert = out.cert;
    // The policy's passes drop its dead neurons and C5 memoizes each box's image hull across
    // layers: the certificate must still not depend on the thread count.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| certify::certify(&m, &cs, &bs, true))
        .expect("certify on one thread");
    assert_eq!(
        serde_json::to_vec(&one.cert).unwrap(),
        serde_json::to_vec(&cert).unwrap(),
        "the policy certificate differs on one thread"
    );
    let c5 = cert.conditions.c5.as_ref().expect("C5 ran");
    let n_policy = policy_leaves(c5);
    assert!(n_policy > 0, "no reach leaf uses the policy");
    // C4's proved leaves may name the policy too (a universal statement over the box).
    let n_policy_c4 = policy_leaves(&cert.conditions.c4);
    assert!(n_policy_c4 > 0, "no proved C4 leaf uses the policy");
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);

    // The feedback's sign reversed: `u = clamp(u* − K(x − x*))` pushes states away, so the
    // policy's reach leaves cannot all hold.
    let mut flipped: Certificate = cert.clone();
    let pol = flipped.model.policy.as_mut().unwrap();
    let last = pol.network.layers.last_mut().unwrap();
    for row in &mut last.weights {
        for v in row.iter_mut() {
            *v = -*v;
        }
    }
    let rep = check_rehashed(flipped);
    assert!(!rep.accepted, "a reversed policy was accepted");
    let why = format!("{:?}", rep.failure);
    assert!(
        why.contains("condition C4") || why.contains("condition C5"),
        "rejected for another reason: {why}"
    );

    // The policy removed: leaves naming it must be refused.
    let mut removed = cert.clone();
    removed.model.policy = None;
    let rep = check_rehashed(removed);
    assert!(
        !rep.accepted,
        "policy leaves without a policy were accepted"
    );
    let why = format!("{:?}", rep.failure);
    assert!(why.contains("policy"), "{why}");

    // A policy leaf given a constant input as well: the witness is ambiguous (C5, then C4).
    for c4 in [false, true] {
        let mut both = cert.clone();
        let u = both.model.system.equilibrium.as_ref().unwrap().u.clone();
        let p = if c4 {
            &mut both.conditions.c4
        } else {
            both.conditions.c5.as_mut().unwrap()
        };
        let leaf = p
            .nodes
            .iter_mut()
            .find_map(|n| match n {
                Node::Leaf(l) if l.w == Some(WitnessKind::Policy) => Some(l),
                _ => None,
            })
            .unwrap();
        std::sync::Arc::make_mut(leaf).u = Some(u);
        let rep = check_rehashed(both);
        assert!(
            !rep.accepted,
            "a policy leaf with a `u` was accepted (C4: {c4})"
        );
    }

    // The controller refuses policy leaves it could not apply, naming the leaf's field.
    let mut no_policy = cert.clone();
    no_policy.model.policy = None;
    no_policy.conditions.c5 = None;
    no_policy.theorem.extension_layers = 0;
    let e = dosverify::controller::Controller::from_certificate(&no_policy)
        .expect_err("a C4 policy leaf without a policy was accepted by the controller");
    let msg = e.to_string();
    assert!(
        msg.contains("conditions.c4.nodes[") && msg.contains("].w"),
        "{msg}"
    );
    eprintln!("{n_policy} C5 and {n_policy_c4} C4 policy leaves; 4 tampered certificates rejected");
}

/// The checker on a tampered certificate whose model hash is made to match again, so that a
/// rejection comes from the mathematics, not from the hash.
fn check_rehashed(mut c: Certificate) -> dosverify_check::verify::Report {
    c.model_sha256 = dosverify_check::model_sha256(&c.model);
    dosverify_check::verify::check(&c)
}

/// `dosverify certify` on `model` (written to a file): exit code and stderr.
fn certify_cli(name: &str, model: &serde_json::Value) -> (Option<i32>, String) {
    let d = tmp(name);
    let f = d.join("model.json");
    std::fs::write(&f, serde_json::to_string(model).unwrap()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_dosverify"))
        .arg("certify")
        .arg(&f)
        .arg("-o")
        .arg(d.join("cert.json"))
        .output()
        .unwrap();
    std::fs::remove_dir_all(&d).ok();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into())
}

#[test]
fn bad_policies_are_input_errors_naming_the_field() {
    let base = serde_json::to_value(model_with_policy()).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "inputs",
            |v| {
                // A first layer reading 3 states of a 2-state system.
                for row in v["policy"]["network"]["layers"][0]["weights"]
                    .as_array_mut()
                    .unwrap()
                {
                    row.as_array_mut().unwrap().push(0.0.into());
                }
            },
            "policy.network",
        ),
        (
            "outputs",
            |v| {
                // Two outputs for a system with one input.
                let layers = v["policy"]["network"]["layers"].as_array_mut().unwrap();
                let last = layers.last_mut().unwrap();
                let row = last["weights"][0].clone();
                last["weights"].as_array_mut().unwrap().push(row);
                last["biases"].as_array_mut().unwrap().push(0.0.into());
            },
            "policy.network",
        ),
        (
            "centre",
            |v| v["policy"]["centre"] = "origin".into(),
            "policy.centre",
        ),
        (
            "biases",
            |v| {
                v["policy"]["network"]["layers"][1]["biases"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            },
            "policy.network",
        ),
        (
            "only_without_policy",
            |v| {
                v.as_object_mut().unwrap().remove("policy");
                v["certification"] = serde_json::json!({"policy": "only"});
            },
            "policy",
        ),
    ];
    let mut checked = 0;
    for (name, edit, field) in cases {
        let mut v = base.clone();
        edit(&mut v);
        let (code, stderr) = certify_cli(name, &v);
        assert_eq!(code, Some(2), "{name}: {stderr}");
        assert!(
            stderr.contains(field),
            "{name}: field {field} not named: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        checked += 1;
    }
    assert_eq!(checked, 5);
}

#[test]
fn the_policy_stays_in_the_input_box_by_construction() {
    // `clamp_U` is part of the policy's definition, so no weights can make it leave `U`: with
    // huge weights every sampled output is still in `U`, and the interval range is inside too.
    let mut m = model_with_policy();
    let sys = System::from_spec(m.system.clone(), "model.json").unwrap();
    for l in &mut m.policy.as_mut().unwrap().network.layers {
        for row in &mut l.weights {
            for v in row.iter_mut() {
                *v *= 1e6;
            }
        }
    }
    let p = dosverify::policy::Policy::from_spec(m.policy.as_ref().unwrap(), &sys).unwrap();
    let mut n = 0;
    for i in 0..=40 {
        for j in 0..=40 {
            let x = [
                sys.domain[0].lo + sys.domain[0].width() * i as f64 / 40.0,
                sys.domain[1].lo + sys.domain[1].width() * j as f64 / 40.0,
            ];
            let u = p.eval(&x);
            for (k, uk) in u.iter().enumerate() {
                assert!(sys.input_box[k].contains(*uk), "π({x:?}) = {u:?} leaves U");
            }
            n += 1;
        }
    }
    let range = p.bound(&sys.domain);
    for (k, r) in range.iter().enumerate() {
        assert!(
            sys.input_box[k].lo <= r.lo && r.hi <= sys.input_box[k].hi,
            "range {r:?} leaves U"
        );
    }
    assert_eq!(n, 41 * 41);
}
