//! The certified controller of a (synthetic) certificate: point location in the bisection
//! trees, the switching rule, errors outside D, the greedy rule and the JSON export.

mod use_support;

use dosverify::controller::{ControlError, Controller, Mode};
use dosverify::partition::PartitionIndex;
use dosverify::schema::LeafKind;
use dosverify::schema::{Leaf, Node, Partition};
use use_support::*;

fn ctrl() -> Controller {
    Controller::from_certificate(&synthetic_certificate(8)).expect("controller")
}

#[test]
fn point_location_matches_an_independent_walk() {
    let cert = synthetic_certificate(8);
    let idx = PartitionIndex::new(&cert.conditions.c4, 2, "c", "conditions.c4").unwrap();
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
            Node::Leaf(leaf("excluded")),
            Node::Leaf(Leaf {
                u: Some(vec![0.1]),
                ..leaf("proved")
            }),
        ],
    };
    let idx = PartitionIndex::new(&p, 2, "c", "p").unwrap();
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
        vec![Node::Split(0), Node::Leaf(leaf("excluded"))],
        vec![Node::Leaf(leaf("excluded")), Node::Leaf(leaf("excluded"))],
        vec![
            Node::Split(2),
            Node::Leaf(leaf("excluded")),
            Node::Leaf(leaf("excluded")),
        ],
        vec![],
    ];
    for nodes in bad {
        let p = Partition {
            region: region.clone(),
            nodes,
        };
        let e = PartitionIndex::new(&p, 2, "cert.json", "conditions.c4").unwrap_err();
        assert_eq!(e.file, "cert.json");
        assert!(e.field.starts_with("conditions.c4"), "{e}");
    }
    // Splitting a degenerate interval is rejected.
    let p = Partition {
        region: vec![[0.0, 0.0], [-1.0, 1.0]],
        nodes: vec![
            Node::Split(0),
            Node::Leaf(leaf("excluded")),
            Node::Leaf(leaf("excluded")),
        ],
    };
    assert!(PartitionIndex::new(&p, 2, "c", "p").is_err());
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
    let v = c.to_json();
    let cert = synthetic_certificate(8);
    let proved4 = leaf_boxes(&cert.conditions.c4)
        .iter()
        .filter(|(_, l)| l.t == LeafKind::Proved)
        .count();
    assert_eq!(v["c4_boxes"].as_array().unwrap().len(), proved4);
    assert!(proved4 > 10);
    let b = &v["c4_boxes"][0];
    assert_eq!(b["lo"].as_array().unwrap().len(), 2);
    assert_eq!(b["u"].as_array().unwrap().len(), 1);
    assert_eq!(v["K"][0][1].as_f64(), Some(K[1]));
}

#[test]
fn proved_leaf_without_witness_is_rejected() {
    let mut cert = synthetic_certificate(4);
    for n in cert.conditions.c4.nodes.iter_mut() {
        if let Node::Leaf(l) = n {
            if l.t == LeafKind::Proved {
                l.u = None;
                break;
            }
        }
    }
    let e = Controller::from_certificate_named(&cert, "x.json").unwrap_err();
    assert!(e.field.starts_with("conditions.c4.nodes["), "{e}");
    assert!(e.field.ends_with("].u"), "{e}");
}
