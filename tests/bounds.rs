//! The refined and slope-optimized bounds end to end on the bundled 2-D model: its certificate
//! has excluded leaves that only the CROWN slopes `α` they carry (`al` / `au`) show, it is
//! ACCEPTED, and it is REJECTED when a leaf's slopes are changed to ones whose bound no longer
//! shows the exclusion (found with the tool's own bound, so the test knows it must fail), when
//! the slopes do not fit the network, and when a leaf of another kind carries them; and its
//! C4 leaves proved by the difference bound or by slopes of the composed bound.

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

/// The checker rejects `t` (whose `what` got failing slopes) for a reason naming `why`.
fn assert_rejected_for(t: &Certificate, what: &str, why: &str) {
    let rep = dosverify_check::verify::check(t);
    assert!(!rep.accepted, "{what} with failing slopes was accepted");
    let failure = format!("{:?}", rep.failure);
    assert!(
        failure.contains(why),
        "rejected for another reason: {failure}"
    );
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
        assert_rejected_for(&t, &format!("C3 leaf {i}"), "ω_lo(B)");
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
    leaf_mut(c4, proved).au = None;
    let rep = dosverify_check::verify::check(&t);
    assert!(!rep.accepted);
    let why = format!("{:?}", rep.failure);
    assert!(why.contains("for both ends"), "{why}");
    let mut t = cert.clone();
    let c3 = &mut t.conditions.c3;
    let proved = (0..c3.nodes.len())
        .find(|&j| matches!(&c3.nodes[j], Node::Leaf(l) if l.t == LeafKind::Proved))
        .expect("a proved C3 leaf");
    leaf_mut(c3, proved).al = Some("00".repeat(net.hidden_width()));
    let rep = dosverify_check::verify::check(&t);
    assert!(!rep.accepted);
    let why = format!("{:?}", rep.failure);
    assert!(why.contains("only allowed on excluded leaves"), "{why}");
}

/// C4 leaves proved by the composed bound with optimized slopes (`al` over the box, `au` over
/// the image) and by the difference bound: both occur in the 2-D certificate (counted), and a
/// slope leaf is REJECTED when its slopes are replaced by ones whose bound, by the tool's own
/// arithmetic, misses `−δω` while every bound without slopes misses too (so the checker has
/// nothing else to prove it with).
#[test]
fn c4_slope_leaves_are_checked_with_their_slopes() {
    use dosverify::certify::net::{crown_step_sup_given, difference_sup, step_bound_with, BoxSide};
    let cert = certified();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let sys = System::from_spec(cert.model.system.clone(), "model.json").unwrap();
    let net = StateNet::new(&cert.model.network, sys.n).unwrap();
    let target = -cert.theorem.delta_omega;
    let c4 = &cert.conditions.c4;
    let is = |i: usize, f: &dyn Fn(&Leaf) -> bool| matches!(&c4.nodes[i], Node::Leaf(l) if f(l));
    let all = leaves(c4);
    let differences = all
        .iter()
        .filter(|(i, _)| is(*i, &|l| l.m == Some(dosverify::bnb::Method::Difference)))
        .count();
    assert!(
        differences >= 10,
        "only {differences} C4 leaves proved by the difference bound"
    );
    let with_slopes: Vec<&(usize, Vec<Interval>)> = all
        .iter()
        .filter(|(i, _)| is(*i, &|l| l.t == LeafKind::Proved && l.au.is_some()))
        .collect();
    assert!(
        with_slopes.len() >= 10,
        "only {} C4 slope leaves",
        with_slopes.len()
    );
    let mut rejected = 0;
    for (i, b) in with_slopes {
        let Node::Leaf(l) = &c4.nodes[*i] else {
            unreachable!()
        };
        let u: Vec<Interval> =
            l.u.as_ref()
                .unwrap()
                .iter()
                .map(|&v| Interval::point(v))
                .collect();
        let uf: Vec<f64> = l.u.clone().unwrap();
        let (fx, jx, _) = sys.jacobian_interval(b, &u);
        let ci: Vec<Interval> = b.iter().map(|x| Interval::point(x.mid())).collect();
        let mut fc = vec![Interval::ZERO; sys.n];
        sys.step_interval(&ci, &u, &mut fc);
        let (rx, ry) = (net.refine(b, &net.ibp(b)), net.refine(&fx, &net.ibp(&fx)));
        // Leaves where nothing but the slopes proves (with a margin for the two arithmetics).
        let margin = 1e-3 * target.abs() + 1e-9;
        let others = step_bound_with(&net, &sys, b, &BoxSide::refined(&net, b), &uf)
            .sup
            .min(step_bound_with(&net, &sys, b, &BoxSide::new(&net, b), &uf).sup)
            .min(difference_sup(&net, b, &rx, &ry, &jx, &fc));
        if others <= target + margin {
            continue;
        }
        let w = net.hidden_width();
        let bad = ["00".repeat(w), "ff".repeat(w)].into_iter().find(|hex| {
            let a = net.alphas_from_hex(hex).unwrap();
            crown_step_sup_given(&net, b, &rx, &ry, &fx, &jx, &fc, &a, &a) > target + margin
        });
        let Some(bad) = bad else { continue };
        let mut t = cert.clone();
        let leaf = leaf_mut(&mut t.conditions.c4, *i);
        leaf.al = Some(bad.clone());
        leaf.au = Some(bad);
        assert_rejected_for(&t, &format!("C4 leaf {i}"), "sup h4(B)");
        rejected += 1;
    }
    assert!(
        rejected >= 1,
        "no tampered C4 slopes found that fail: nothing was checked"
    );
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
