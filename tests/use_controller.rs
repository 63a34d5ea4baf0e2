//! The certified controller of a (synthetic) certificate: point location in the bisection
//! trees, the switching rule, errors outside D, the greedy rule and the JSON export.

mod use_support;

use dosverify::controller::{ControlError, Controller, Mode};
use dosverify::export;
use dosverify::partition::AsIndex;
use dosverify::schema::LeafKind;
use dosverify::schema::{Leaf, Node, Partition};
use use_support::*;

/// The controller's tables as `export-controller --format json` writes them.
fn tables_json(c: &Controller, cert: &dosverify::schema::Certificate) -> serde_json::Value {
    let mut out = Vec::new();
    export::write_json(&export::tables(cert, c, String::new()), &mut out).unwrap();
    serde_json::from_slice(&out).unwrap()
}

/// The usable leaves of a tree of the tables: (flags, witness row, layer, hold) per leaf node.
fn usable_rows(v: &serde_json::Value, tree: &str) -> Vec<[u64; 4]> {
    use dosverify_check::nodes::{decode_tree, Token};
    let rows: Vec<[u64; 4]> = serde_json::from_value(v["leaves"].clone()).unwrap();
    let mut out = Vec::new();
    decode_tree(v["trees"][tree]["tree"].as_str().unwrap(), |t| {
        if let Token::Leaf(i) = t {
            if rows[i][0] & u64::from(export::USABLE) != 0 {
                out.push(rows[i]);
            }
        }
        Ok(())
    })
    .unwrap();
    out
}

fn ctrl() -> Controller {
    Controller::from_certificate(&synthetic_certificate(8)).expect("controller")
}

#[test]
fn point_location_matches_an_independent_walk() {
    let cert = synthetic_certificate(8);
    let idx = AsIndex::index(&cert.conditions.c4, 2, "c", "conditions.c4").unwrap();
    let reference = leaf_boxes(&cert.conditions.c4);
    assert_eq!(idx.leaves().len(), reference.len());
    // Interior points of every leaf must find exactly that leaf.
    for (b, l) in &reference {
        let x = [0.3 * b[0][0] + 0.7 * b[0][1], 0.6 * b[1][0] + 0.4 * b[1][1]];
        let (_, found, fb) = idx.find(&x, |_| true).expect("found");
        assert_eq!(&fb, b);
        assert_eq!(found, l);
    }
    // A point outside the region is in no leaf.
    assert!(idx.find(&[1.5, 0.0], |_| true).is_none());
}

#[test]
fn boundary_points_may_use_either_neighbour() {
    // Two leaves split at x1 = 0: lower excluded, upper proved. The shared face x1 = 0 must find
    // the proved one when asked for a proved leaf, and the lower one first otherwise.
    let p = Partition {
        region: vec![[-1.0, 1.0], [-1.0, 1.0]],
        nodes: vec![
            Node::Split(0),
            Node::leaf(leaf("excluded")),
            Node::leaf(Leaf {
                u: Some(vec![0.1]),
                ..leaf("proved")
            }),
        ],
    };
    let idx = AsIndex::index(&p, 2, "c", "p").unwrap();
    let (i, _, b) = idx.find(&[0.0, 0.5], |_| true).unwrap();
    assert_eq!((i, b[0]), (1, [-1.0, 0.0]));
    let (i, l, b) = idx.find(&[0.0, 0.5], |l| l.t == LeafKind::Proved).unwrap();
    assert_eq!((i, b[0], l.u.clone()), (2, [0.0, 1.0], Some(vec![0.1])));
    assert!(idx
        .find(&[-0.5, 0.5], |l| l.t == LeafKind::Proved)
        .is_none());
}

#[test]
fn malformed_trees_are_input_errors() {
    let region = vec![[-1.0, 1.0], [-1.0, 1.0]];
    let bad = [
        vec![Node::Split(0), Node::leaf(leaf("excluded"))],
        vec![Node::leaf(leaf("excluded")), Node::leaf(leaf("excluded"))],
        vec![
            Node::Split(2),
            Node::leaf(leaf("excluded")),
            Node::leaf(leaf("excluded")),
        ],
        vec![],
    ];
    for nodes in bad {
        let p = Partition {
            region: region.clone(),
            nodes,
        };
        let e = AsIndex::index(&p, 2, "cert.json", "conditions.c4").unwrap_err();
        assert_eq!(e.file, "cert.json");
        assert!(e.field.starts_with("conditions.c4"), "{e}");
    }
    // Splitting a degenerate interval is rejected.
    let p = Partition {
        region: vec![[0.0, 0.0], [-1.0, 1.0]],
        nodes: vec![
            Node::Split(0),
            Node::leaf(leaf("excluded")),
            Node::leaf(leaf("excluded")),
        ],
    };
    assert!(AsIndex::index(&p, 2, "c", "p").is_err());
}

#[test]
fn switching_rule_follows_the_levels() {
    let c = ctrl();
    // ν ≤ c1: linear feedback.
    let x = [0.05, -0.02];
    let (u, mode) = c.input(&x).unwrap();
    assert_eq!(mode, Mode::Linear);
    assert!((u[0] - (K[0] * x[0] + K[1] * x[1])).abs() < 1e-15);
    // c1 < ν ≤ c2: C2 witness of the containing leaf.
    let x = [0.15, 0.05];
    let (u, mode) = c.input(&x).unwrap();
    assert_eq!(mode, Mode::EllipsoidWitness);
    let cert = synthetic_certificate(8);
    let (b, l) = leaf_boxes(&cert.conditions.c2)
        .into_iter()
        .find(|(b, _)| b.iter().zip(&x).all(|([lo, hi], v)| lo <= v && v <= hi))
        .unwrap();
    assert_eq!(l.t, LeafKind::Proved);
    assert_eq!(Some(u), l.u, "box {b:?}");
    // ν > c2, ω ≤ ω2: C4 witness.
    let x = [-0.4, 0.3];
    let (u, mode) = c.input(&x).unwrap();
    assert_eq!(mode, Mode::ValueWitness);
    assert!(u[0].abs() <= 0.5);
    // ω > ω2: outside D.
    match c.input(&[0.6, 0.5]) {
        Err(ControlError::OutsideD { omega: Some(w), .. }) => assert!(w > OMEGA2),
        other => panic!("expected OutsideD, got {other:?}"),
    }
    // In the unknown patch (ω ≤ ω2 but not proved): outside D, never an invented input.
    assert!(is_unknown_patch(&[[0.3, 0.3], [-0.3, -0.3]]));
    assert!(omega_of(&[0.3, -0.3]) < OMEGA2);
    assert!(matches!(
        c.input(&[0.3, -0.3]),
        Err(ControlError::OutsideD { .. })
    ));
    // Outside X and wrong dimension.
    assert!(matches!(
        c.input(&[1.2, 0.0]),
        Err(ControlError::OutsideD { .. })
    ));
    assert!(matches!(
        c.input(&[0.0]),
        Err(ControlError::BadState { .. })
    ));
    assert!(matches!(
        c.input(&[f64::NAN, 0.0]),
        Err(ControlError::BadState { .. })
    ));
}

#[test]
fn omega_and_nu_evaluate_the_certificate_data() {
    let c = ctrl();
    for x in [[0.3, -0.4], [-0.9, 0.1], [0.0, 0.0]] {
        assert!((c.omega(&x) - omega_of(&x)).abs() < 1e-15);
        assert!((c.nu(&x) - (x[0] * x[0] + x[1] * x[1])).abs() < 1e-15);
    }
}

#[test]
fn greedy_picks_the_best_grid_input() {
    let c = ctrl();
    let x = [0.5, 0.5];
    let u = c.greedy_input(&x, 11);
    assert!(u[0] >= -0.5 && u[0] <= 0.5);
    // Brute force over the same grid.
    let mut best = (f64::INFINITY, 0.0);
    for i in 0..11 {
        let v = -0.5 + i as f64 * 0.1;
        let mut y = [0.0; 2];
        c.system.step(&x, &[v], &mut y);
        let w = c.omega(&y);
        if w < best.0 - 1e-12 {
            best = (w, v);
        }
    }
    assert!((u[0] - best.1).abs() < 1e-9, "{u:?} vs {best:?}");
    assert_eq!(u[0], -0.5);
}

#[test]
fn json_export_lists_proved_boxes() {
    let c = ctrl();
    let cert = synthetic_certificate(8);
    let v = tables_json(&c, &cert);
    let proved4 = leaf_boxes(&cert.conditions.c4)
        .iter()
        .filter(|(_, l)| l.t == LeafKind::Proved)
        .count();
    let rows = usable_rows(&v, "c4");
    assert_eq!(rows.len(), proved4);
    assert!(proved4 > 10);
    let witnesses = v["witnesses"].as_array().unwrap();
    assert!(rows
        .iter()
        .all(|r| witnesses[r[1] as usize].as_array().unwrap().len() == 1));
    assert_eq!(v["k"][1].as_f64(), Some(K[1]));
}

#[test]
fn proved_leaf_without_witness_is_rejected() {
    let mut cert = synthetic_certificate(4);
    for n in cert.conditions.c4.nodes.iter_mut() {
        if let Node::Leaf(l) = n {
            if l.t == LeafKind::Proved {
                std::sync::Arc::make_mut(l).u = None;
                break;
            }
        }
    }
    let e = Controller::from_certificate_named(&cert, "x.json").unwrap_err();
    assert!(e.field.starts_with("conditions.c4.nodes["), "{e}");
    assert!(e.field.ends_with("].u"), "{e}");
}

/// A hand-made C5 tree over X: `x1 ≤ 0` is split at `x2 = 0` into a `none` leaf (below) and a
/// layer-2 leaf (above, witness 0.1); `x1 ≥ 0` is one layer-1 leaf (witness 0.2).
fn hand_made_extension() -> dosverify::schema::Certificate {
    let mut cert = synthetic_certificate(8);
    cert.conditions.c5 = Some(Partition {
        region: cert.model.system.domain.clone(),
        nodes: vec![
            Node::Split(0),
            Node::Split(1),
            Node::leaf(leaf("none")),
            Node::leaf(Leaf {
                k: Some(2),
                u: Some(vec![0.1]),
                ..leaf("reach")
            }),
            Node::leaf(Leaf {
                k: Some(1),
                u: Some(vec![0.2]),
                ..leaf("reach")
            }),
        ],
    });
    cert.theorem.extension_layers = 2;
    cert
}

#[test]
fn extension_uses_the_lowest_layer_and_d_first() {
    let c = Controller::from_certificate(&hand_made_extension()).unwrap();
    assert_eq!(c.extension_layers, 2);
    assert_eq!(c.set_name(), "D⁺");
    // On the face x1 = 0 both reach leaves contain the state: the lower layer wins although the
    // layer-2 leaf comes first in tree order.
    let x = [0.0, 0.9];
    assert!(omega_of(&x) > OMEGA2);
    assert_eq!(
        c.input(&x).unwrap(),
        (vec![0.2], Mode::Extension { layer: 1, hold: 1 })
    );
    let (layer, _, l, b) = c.extension_leaf(&x).unwrap();
    assert_eq!((layer, l.u.clone(), b[0]), (1, Some(vec![0.2]), [0.0, 1.0]));
    // Only in the layer-2 leaf.
    let x = [-0.5, 0.9];
    assert!(omega_of(&x) > OMEGA2);
    assert_eq!(
        c.input(&x).unwrap(),
        (vec![0.1], Mode::Extension { layer: 2, hold: 1 })
    );
    // The unknown C4 patch (outside D) is covered by the layer-1 leaf.
    assert_eq!(
        c.input(&[0.3, -0.3]).unwrap(),
        (vec![0.2], Mode::Extension { layer: 1, hold: 1 })
    );
    assert!(c.in_certified_set(&[0.3, -0.3]) && !c.in_d(&[0.3, -0.3]));
    // Inside D, D's controller is used even where a reach leaf contains the state.
    let (_, mode) = c.input(&[0.15, 0.05]).unwrap();
    assert_eq!(mode, Mode::EllipsoidWitness);
    let (_, mode) = c.input(&[-0.4, 0.3]).unwrap();
    assert_eq!(mode, Mode::ValueWitness);
    assert!(c.in_d(&[-0.4, 0.3]));
    // Outside D⁺: an error naming D⁺ and the extension.
    let x = [-0.6, -0.6];
    match c.input(&x) {
        Err(e @ ControlError::OutsideD { set: "D⁺", .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("outside the certified set D⁺") && msg.contains("no C5 reach leaf"),
                "{msg}"
            );
        }
        other => panic!("expected OutsideD, got {other:?}"),
    }
    // Outside X stays outside.
    assert!(matches!(
        c.input(&[1.5, 0.9]),
        Err(ControlError::OutsideD { omega: None, .. })
    ));
    assert_eq!(
        Mode::Extension { layer: 3, hold: 1 }.label(),
        "c5_witness_layer_3".to_string()
    );
}

#[test]
fn synthetic_extension_has_two_layers_and_exports_them() {
    let cert = synthetic_certificate_c5(8);
    let c = Controller::from_certificate(&cert).unwrap();
    assert_eq!(c.extension_layers, 2);
    let reach: Vec<_> = leaf_boxes(cert.conditions.c5.as_ref().unwrap())
        .into_iter()
        .filter(|(_, l)| l.t == LeafKind::Reach)
        .collect();
    for k in [1, 2] {
        assert!(
            reach.iter().filter(|(_, l)| l.k == Some(k)).count() >= 5,
            "layer {k}"
        );
    }
    // The centre of every reach leaf that is outside D gets that leaf's layer or a lower one,
    // and the witness of the leaf of lowest layer containing it.
    let mut outside = 0;
    for (b, l) in &reach {
        let x: Vec<f64> = b.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
        let (u, mode) = c.input(&x).unwrap();
        if let Mode::Extension { layer, .. } = mode {
            outside += 1;
            assert_eq!(Some(layer), l.k);
            assert_eq!(Some(u), l.u.clone());
        }
    }
    assert!(outside >= 5, "{outside}");
    let v = tables_json(&c, &cert);
    let rows = usable_rows(&v, "c5");
    assert_eq!(rows.len(), reach.len());
    let witnesses = v["witnesses"].as_array().unwrap();
    for r in &rows {
        assert!((1..=2).contains(&r[2]), "{r:?}");
        assert_eq!(witnesses[r[1] as usize].as_array().unwrap().len(), 1);
    }
    assert_eq!(rows.iter().map(|r| r[2]).max(), Some(2));
}

#[test]
fn malformed_extensions_are_input_errors() {
    let set = |f: &dyn Fn(&mut Leaf)| {
        let mut cert = hand_made_extension();
        if let Node::Leaf(l) = &mut cert.conditions.c5.as_mut().unwrap().nodes[3] {
            f(std::sync::Arc::make_mut(l));
        }
        Controller::from_certificate_named(&cert, "x.json").unwrap_err()
    };
    let e = set(&|l| l.k = None);
    assert_eq!(e.field, "conditions.c5.nodes[3].k", "{e}");
    let e = set(&|l| l.k = Some(0));
    assert_eq!(e.field, "conditions.c5.nodes[3].k", "{e}");
    let e = set(&|l| l.u = Some(vec![0.1, 0.2]));
    assert_eq!(e.field, "conditions.c5.nodes[3].u", "{e}");
    let e = set(&|l| l.u = Some(vec![f64::NAN]));
    assert_eq!(e.field, "conditions.c5.nodes[3].u", "{e}");
    let e = set(&|l| l.u = None);
    assert_eq!(e.field, "conditions.c5.nodes[3].u", "{e}");
    let e = set(&|l| l.t = LeafKind::Proved);
    assert_eq!(e.field, "conditions.c5.nodes[3].t", "{e}");
    for s in [0, 1, 65] {
        let e = set(&|l| l.s = Some(s));
        assert_eq!(e.field, "conditions.c5.nodes[3].s", "{e}");
    }
    // The theorem's layer count must match the tree.
    let mut cert = hand_made_extension();
    cert.theorem.extension_layers = 3;
    let e = Controller::from_certificate(&cert).unwrap_err();
    assert_eq!(e.field, "theorem.extension_layers", "{e}");
    let mut cert = synthetic_certificate(4);
    cert.theorem.extension_layers = 1;
    assert!(Controller::from_certificate(&cert).is_err());
    // A malformed tree.
    let mut cert = hand_made_extension();
    cert.conditions.c5.as_mut().unwrap().nodes.pop();
    let e = Controller::from_certificate(&cert).unwrap_err();
    assert!(e.field.starts_with("conditions.c5"), "{e}");
}

#[test]
fn systems_without_inputs_use_empty_inputs_in_every_mode() {
    let cert = autonomous_certificate_c5(8);
    let c = Controller::from_certificate(&cert).unwrap();
    assert_eq!((c.m, c.n), (0, 2));
    assert!(c.system.input_box.is_empty());
    assert_eq!(c.linear_input(&[0.05, 0.0]), Vec::<f64>::new());
    let mut seen = std::collections::BTreeSet::new();
    for x in [[0.05, -0.02], [0.15, 0.05], [-0.4, 0.3]] {
        let (u, mode) = c.input(&x).unwrap();
        assert!(u.is_empty());
        seen.insert(mode.name());
    }
    assert_eq!(
        seen.into_iter().collect::<Vec<_>>(),
        ["c2_witness", "c4_witness", "linear"]
    );
    // The extension works without witnesses.
    let mut ext = 0;
    for (b, l) in leaf_boxes(cert.conditions.c5.as_ref().unwrap()) {
        if l.t != LeafKind::Reach {
            continue;
        }
        assert!(l.u.is_none());
        let x: Vec<f64> = b.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
        if let Ok((u, Mode::Extension { layer, .. })) = c.input(&x) {
            assert!(u.is_empty() && Some(layer) == l.k);
            ext += 1;
        }
    }
    assert!(ext > 0);
    assert!(c.greedy_input(&[0.3, -0.2], 11).is_empty());
    let v = tables_json(&c, &cert);
    assert_eq!(v["k"].as_array().unwrap().len(), 0);
    assert_eq!(v["u_eq"].as_array().unwrap().len(), 0);
    assert_eq!(v["witnesses"].as_array().unwrap().len(), 0);
    for key in ["c2", "c4", "c5"] {
        assert!(!usable_rows(&v, key).is_empty(), "{key}");
    }
    // A witness on a proved leaf of a system without inputs is refused.
    let mut bad = autonomous_certificate(4);
    for n in bad.conditions.c4.nodes.iter_mut() {
        if let Node::Leaf(l) = n {
            if l.t == LeafKind::Proved {
                std::sync::Arc::make_mut(l).u = Some(vec![]);
                break;
            }
        }
    }
    let e = Controller::from_certificate(&bad).unwrap_err();
    assert!(
        e.field.starts_with("conditions.c4.nodes[") && e.field.ends_with("].u"),
        "{e}"
    );
    // The pipeline's own reader accepts it too (every stage handles m = 0).
    let sys = dosverify::system::System::from_spec(cert.model.system.clone(), "s").unwrap();
    assert_eq!(sys.m, 0);
}
