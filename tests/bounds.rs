//! The refined and slope-optimized bounds end to end on the bundled 2-D model: its certificate
//! has excluded leaves that only the CROWN slopes `α` they carry (`al` / `au`) show, it is
//! ACCEPTED, and it is REJECTED when a leaf's slopes are changed to ones whose bound no longer
//! shows the exclusion (found with the tool's own bound, so the test knows it must fail), when
//! the slopes do not fit the network, and when a leaf of another kind carries them.

use dosverify::certify::net::StateNet;
use dosverify::certify::{self, CertifySettings};
use dosverify::interval::Interval;
use dosverify::schema::{Certificate, Leaf, LeafKind, ModelFile, Node, Partition};
use dosverify::system::System;

fn certified() -> Certificate {
    let text = std::fs::read_to_string("certs/paper_2d.model.json").expect("bundled model");
    let m: ModelFile = serde_json::from_str(&text).expect("model parses");
    let (cs, bs) = dosverify::settings::from_model(&m, "model.json").expect("settings");
    let cs = CertifySettings {
        extension: false,
        ..cs
    };
    certify::certify(&m, &cs, &bs, true).expect("certify").cert
}

/// Every leaf of `p` with its box, as (node index, box), in preorder.
fn leaves(p: &Partition) -> Vec<(usize, Vec<Interval>)> {
    let mut out = Vec::new();
    let mut stack: Vec<Vec<Interval>> =
        vec![p.region.iter().map(|r| Interval::new(r[0], r[1])).collect()];
    for (i, node) in p.nodes.iter().enumerate() {
        let b = stack.pop().expect("a well-formed tree");
        match node {
            Node::Split(d) => {
                let m = 0.5 * (b[*d].lo + b[*d].hi);
                let (mut lo, mut hi) = (b.clone(), b);
                lo[*d].hi = m;
                hi[*d].lo = m;
                stack.push(hi);
                stack.push(lo);
            }
            Node::Leaf(_) => out.push((i, b)),
        }
    }
    out
}

fn leaf_mut(p: &mut Partition, i: usize) -> &mut Leaf {
    match &mut p.nodes[i] {
        Node::Leaf(l) => std::sync::Arc::make_mut(l),
        Node::Split(_) => unreachable!(),
    }
}

#[test]
fn slope_leaves_are_accepted_and_tampered_slopes_rejected() {
    let cert = certified();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let sys = System::from_spec(cert.model.system.clone(), "model.json").unwrap();
    let net = StateNet::new(&cert.model.network, sys.n).unwrap();
    let th = &cert.theorem;
    let c3 = &cert.conditions.c3;
    let with_slopes: Vec<(usize, Vec<Interval>)> = leaves(c3)
        .into_iter()
        .filter(|(i, _)| matches!(&c3.nodes[*i], Node::Leaf(l) if l.al.is_some()))
        .collect();
    assert!(
        !with_slopes.is_empty(),
        "no C3 leaf needed slopes: the test would check nothing"
    );
    let mut rejected = 0;
    for (i, b) in &with_slopes {
        // Slopes whose bound misses ω1 by a margin the checker's rounding cannot bridge.
        let w = net.hidden_width();
        let given = net
            .alphas_from_hex(
                leaf_mut(&mut cert.conditions.c3.clone(), *i)
                    .al
                    .as_ref()
                    .unwrap(),
            )
            .unwrap();
        assert!(net.end_with_alphas(b, true, &given) > th.omega1);
        let flipped: String = given
            .to_hex()
            .as_bytes()
            .chunks(2)
            .map(|h| {
                let k = u8::from_str_radix(std::str::from_utf8(h).unwrap(), 16).unwrap();
                format!("{:02x}", 255 - k)
            })
            .collect();
        let bad = ["00".repeat(w), "ff".repeat(w), flipped]
            .into_iter()
            .find(|hex| {
                let a = net.alphas_from_hex(hex).unwrap();
                net.end_with_alphas(b, true, &a) < th.omega1 - 1e-9 * (1.0 + th.omega1.abs())
            });
        let Some(bad) = bad else { continue };
        let mut t = cert.clone();
        leaf_mut(&mut t.conditions.c3, *i).al = Some(bad);
        let rep = dosverify_check::verify::check(&t);
        assert!(
            !rep.accepted,
            "C3 leaf {i} with failing slopes was accepted"
        );
        let why = format!("{:?}", rep.failure);
        assert!(
            why.contains("ω_lo(B)"),
            "rejected for another reason: {why}"
        );
        rejected += 1;
    }
    assert!(
        rejected >= 1,
        "no tampered slopes found that fail: nothing was checked"
    );

    // Slopes that do not fit the network, and slopes on a leaf that may not carry them.
    let (i, _) = &with_slopes[0];
    let mut t = cert.clone();
    leaf_mut(&mut t.conditions.c3, *i).al = Some("7f".into());
    let why = format!("{:?}", dosverify_check::verify::check(&t).failure);
    assert!(why.contains("`al`") && why.contains("hex digits"), "{why}");
    let mut t = cert.clone();
    let c4 = &mut t.conditions.c4;
    let proved = (0..c4.nodes.len())
        .find(|&j| matches!(&c4.nodes[j], Node::Leaf(l) if l.t == LeafKind::Proved))
        .expect("a proved C4 leaf");
    leaf_mut(c4, proved).al = Some("00".repeat(net.hidden_width()));
    let rep = dosverify_check::verify::check(&t);
    assert!(!rep.accepted);
    let why = format!("{:?}", rep.failure);
    assert!(why.contains("only allowed on excluded leaves"), "{why}");
}

/// A certificate file with slopes reads back through the checker's streaming reader, and a
/// mistyped `al` is a clear error naming the field.
#[test]
fn slopes_read_back_from_the_file() {
    let cert = certified();
    let text = serde_json::to_string(&cert).unwrap();
    assert!(text.contains("\"al\":\""), "no slopes in the file");
    let back: Certificate = dosverify_check::json::from_str_strict(&text).expect("reads back");
    assert_eq!(back.conditions.c3, cert.conditions.c3);
    let bad = text.replacen("\"al\":\"", "\"al\":7,\"x\":\"", 1);
    let err = dosverify_check::json::from_str_strict::<Certificate>(&bad)
        .unwrap_err()
        .to_string();
    assert!(err.contains("`al`"), "{err}");
}
