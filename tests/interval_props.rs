//! Sampling soundness tests for the interval arithmetic and the compiled tapes: random
//! expressions, random boxes, random points inside them; the f64 value must lie in the interval
//! enclosure and sampled derivatives in the derivative enclosure.

use dosverify::expr::{BinOp, Expr, Func};
use dosverify::interval::Interval;
use dosverify::tape::{GradScratch, Tape};
use proptest::prelude::*;

const NV: usize = 3;

fn arb_expr() -> impl Strategy<Value = Expr> {
    let leaf = prop_oneof![
        (-3.0f64..3.0).prop_map(Expr::num),
        (0..NV).prop_map(Expr::var),
    ];
    leaf.prop_recursive(4, 24, 2, |inner| {
        prop_oneof![
            inner.clone().prop_map(|a| -a),
            (inner.clone(), inner.clone(), 0..4u8).prop_map(|(a, b, k)| {
                let op = [BinOp::Add, BinOp::Sub, BinOp::Mul, BinOp::Div][k as usize];
                Expr::bin(op, a, b)
            }),
            (inner.clone(), -3i32..6).prop_map(|(a, k)| Expr::powi(a, k)),
            (inner.clone(), 0..8u8).prop_map(|(a, k)| {
                let f = [
                    Func::Sin,
                    Func::Cos,
                    Func::Exp,
                    Func::Tanh,
                    Func::Abs,
                    Func::Sqrt,
                    Func::Log,
                    Func::Tan,
                ][k as usize];
                Expr::call(f, vec![a])
            }),
            (inner.clone(), inner.clone(), any::<bool>()).prop_map(|(a, b, mx)| {
                Expr::call(if mx { Func::Max } else { Func::Min }, vec![a, b])
            }),
            (inner.clone(), 0.2f64..2.5).prop_map(|(a, y)| Expr::pow(a, Expr::num(y))),
        ]
    })
}

fn arb_box() -> impl Strategy<Value = Vec<(f64, f64)>> {
    proptest::collection::vec((-4.0f64..4.0, 0.0f64..2.0), NV).prop_map(|v| {
        v.into_iter()
            .map(|(c, w)| (c - w / 2.0, c + w / 2.0))
            .collect()
    })
}

fn point_in(b: &[(f64, f64)], t: &[f64]) -> Vec<f64> {
    b.iter()
        .zip(t)
        .map(|(&(lo, hi), &s)| (lo + s * (hi - lo)).clamp(lo, hi))
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn value_in_enclosure(e in arb_expr(), b in arb_box(), ts in proptest::collection::vec(proptest::collection::vec(0.0f64..=1.0, NV), 8)) {
        let tape = Tape::compile(std::slice::from_ref(&e), NV);
        let ib: Vec<Interval> = b.iter().map(|&(lo, hi)| Interval::new(lo, hi)).collect();
        let mut is = Vec::new();
        let mut enc = [Interval::ZERO];
        tape.eval(&ib, &mut is, &mut enc);
        let mut fs = Vec::new();
        for t in &ts {
            let x = point_in(&b, t);
            let mut v = [0.0];
            tape.eval(&x, &mut fs, &mut v);
            if v[0].is_finite() {
                prop_assert!(enc[0].contains(v[0]), "{e:?}: f({x:?}) = {} not in {:?}", v[0], enc[0]);
            }
        }
    }

    #[test]
    fn derivative_in_enclosure(e in arb_expr(), b in arb_box(), ts in proptest::collection::vec(proptest::collection::vec(0.0f64..=1.0, NV), 4)) {
        let tape = Tape::compile(std::slice::from_ref(&e), NV);
        let ib: Vec<Interval> = b.iter().map(|&(lo, hi)| Interval::new(lo, hi)).collect();
        let mut gs = GradScratch::new();
        let mut val = [Interval::ZERO];
        let mut jac = [Interval::ZERO; NV];
        tape.eval_grad(&ib, &mut gs, &mut val, &mut jac);
        let mut fgs = GradScratch::new();
        for t in &ts {
            let x = point_in(&b, t);
            let mut v = [0.0];
            let mut j = [0.0; NV];
            tape.eval_grad(&x, &mut fgs, &mut v, &mut j);
            if !v[0].is_finite() {
                // Undefined (or overflowing) at this point: there is no derivative to enclose.
                continue;
            }
            prop_assert!(val[0].contains(v[0]));
            for k in 0..NV {
                if j[k].is_finite() {
                    prop_assert!(jac[k].contains(j[k]), "d/dx{k} at {x:?} = {} not in {:?}", j[k], jac[k]);
                }
            }
        }
    }

    #[test]
    fn basic_ops_contain_exact_results(a in -1e6f64..1e6, b in -1e6f64..1e6, wa in 0.0f64..10.0, wb in 0.0f64..10.0, s in 0.0f64..=1.0, t in 0.0f64..=1.0) {
        let ia = Interval::new(a, a + wa);
        let ib = Interval::new(b, b + wb);
        let x = a + s * wa;
        let y = b + t * wb;
        prop_assert!((ia + ib).contains(x + y));
        prop_assert!((ia - ib).contains(x - y));
        prop_assert!((ia * ib).contains(x * y));
        if !ib.contains_zero() {
            prop_assert!((ia / ib).contains(x / y));
        }
        prop_assert!(ia.sqr().contains(x * x));
        prop_assert!(ia.sqr().lo >= 0.0);
        prop_assert!(ia.powi(3).contains(x * x * x));
        prop_assert!(ia.sin().contains(x.sin()));
        prop_assert!(ia.cos().contains(x.cos()));
    }
}

#[test]
fn x_squared_is_tighter_than_x_times_x() {
    let x = Interval::new(-0.5, 1.0);
    let sq = x.sqr();
    let mm = x * x;
    assert!(sq.lo >= 0.0 && mm.lo < 0.0);
    assert!(sq.width() < mm.width());
}
