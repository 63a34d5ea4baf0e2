//! Sampling soundness of the baseline's bound rules: `ν(B)`, `sup h1(B)` and `sup h2(B)`
//! (natural and mean-value forms) enclose every sampled value, and the local-box argument of
//! C1 implies the sampled decrease.

use dosverify::certify::quadratic as levels;
use dosverify::interval::Interval;
use dosverify::quadratic::Quadratic;
use dosverify::system::System;
use proptest::prelude::*;
use std::sync::OnceLock;

/// `(P, K)` as row lists.
type Design = (Vec<Vec<f64>>, Vec<Vec<f64>>);

/// The default SDP design of the 2-D system (so the local argument has a real margin).
fn design() -> &'static Design {
    static D: OnceLock<Design> = OnceLock::new();
    D.get_or_init(|| {
        let r = dosverify::baseline::compute(&sys2(), &Default::default()).expect("baseline");
        (r.spec.p, r.spec.k)
    })
}

fn sys2() -> System {
    System::load(std::path::Path::new(&format!(
        "{}/examples/paper_2d.json",
        env!("CARGO_MANIFEST_DIR")
    )))
    .unwrap()
}

const P: [[f64; 2]; 2] = [[5.4, 7.3], [7.3, 12.0]];
const K: [[f64; 2]; 1] = [[-1.1, -1.7]];

fn mk_box(c: (f64, f64), w: (f64, f64)) -> Vec<Interval> {
    vec![
        Interval::new(c.0 - w.0, c.0 + w.0),
        Interval::new(c.1 - w.1, c.1 + w.1),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn nu_interval_encloses(cx in -1.0f64..1.0, cy in -1.0f64..1.0, wx in 0.0f64..0.5,
                            wy in 0.0f64..0.5, tx in 0.0f64..1.0, ty in 0.0f64..1.0) {
        let p: Vec<Vec<f64>> = P.iter().map(|r| r.to_vec()).collect();
        let b = mk_box((cx, cy), (wx, wy));
        let x = [b[0].lo + tx * (b[0].hi - b[0].lo), b[1].lo + ty * (b[1].hi - b[1].lo)];
        let x_eq = [0.1, -0.2];
        let v = Quadratic::at_point(&p, &x_eq).eval(&x);
        let e = Quadratic::at_point(&p, &x_eq).bound(&b);
        prop_assert!(e.lo <= v * (1.0 + 1e-12) + 1e-15 && v <= e.hi * (1.0 + 1e-12) + 1e-15);
    }

    #[test]
    fn h1_and_h2_bounds_enclose_samples(cx in -0.8f64..0.8, cy in -0.8f64..0.8,
                                        wx in 0.0f64..0.2, wy in 0.0f64..0.2,
                                        tx in 0.0f64..1.0, ty in 0.0f64..1.0,
                                        u in -0.5f64..0.5, kappa in 0.0f64..0.1) {
        let sys = sys2();
        let p: Vec<Vec<f64>> = P.iter().map(|r| r.to_vec()).collect();
        let k: Vec<Vec<f64>> = K.iter().map(|r| r.to_vec()).collect();
        let q = levels::Quad::new(&sys, &p, &k);
        let b = mk_box((cx, cy), (wx, wy));
        let x = [b[0].lo + tx * (b[0].hi - b[0].lo), b[1].lo + ty * (b[1].hi - b[1].lo)];
        let mut fx = [0.0; 2];
        // h1 with the linear feedback.
        let ul = q.u_lin_f64(&x);
        sys.step(&x, &ul, &mut fx);
        let h1 = q.nu(&fx) - (1.0 - kappa) * q.nu(&x);
        let (nat, mv, _) = q.h1_sup(&b, kappa);
        let tol = 1e-12 * (1.0 + h1.abs());
        prop_assert!(h1 <= nat + tol, "h1 {} > natural {}", h1, nat);
        prop_assert!(h1 <= mv + tol, "h1 {} > mean value {}", h1, mv);
        // h2 with a constant input.
        sys.step(&x, &[u], &mut fx);
        let h2 = q.nu(&fx) - q.nu(&x);
        let (f, nat, mv, _) = q.h2_sup(&b, &[u]);
        let tol = 1e-12 * (1.0 + h2.abs());
        prop_assert!(h2 <= nat + tol && h2 <= mv + tol);
        prop_assert!(f[0].contains(fx[0]) && f[1].contains(fx[1]));
    }

    #[test]
    fn local_box_implies_sampled_decrease(s in 0.01f64..0.15, tx in -1.0f64..1.0,
                                          ty in -1.0f64..1.0) {
        let sys = sys2();
        let (p, k) = design();
        let q = levels::Quad::new(&sys, p, k);
        let r = [s, s];
        let kappa = 0.005;
        if q.local_ok(&r, kappa) {
            let x = [tx * s, ty * s];
            let mut fx = [0.0; 2];
            sys.step(&x, &q.u_lin_f64(&x), &mut fx);
            let h = q.nu(&fx) - (1.0 - kappa) * q.nu(&x);
            prop_assert!(h <= 1e-14, "local box r = {} passed but h1 = {} at {:?}", s, h, x);
        }
    }
}

#[test]
fn local_box_passes_small_and_fails_large() {
    let sys = sys2();
    let (p, k) = design();
    let q = levels::Quad::new(&sys, p, k);
    assert!(q.local_ok(&[0.02, 0.02], 0.005));
    assert!(!q.local_ok(&[0.5, 0.5], 0.005));
}

#[test]
fn local_box_fails_when_too_large() {
    let sys = sys2();
    let p: Vec<Vec<f64>> = P.iter().map(|r| r.to_vec()).collect();
    let k: Vec<Vec<f64>> = K.iter().map(|r| r.to_vec()).collect();
    let q = levels::Quad::new(&sys, &p, &k);
    // Inputs would leave U = [-0.5, 0.5] (|K|·r = 2.8·0.9 > 0.5).
    assert!(!q.local_ok(&[0.9, 0.9], 0.005));
    // A decay margin that the linearization does not have.
    assert!(!q.local_ok(&[0.01, 0.01], 0.5));
}
