//! Random single-field mutations of the tiny valid certificate are either REJECTED or, if
//! ACCEPTED, still true: every claim of the theorem is re-verified by dense sampling (f64, with
//! a tolerance far below the margins) from the raw mathematics, independent of the checker.

mod common;

use common::tiny_cert;
use dosverify_check::check;
use dosverify_check::schema::{Certificate, Node, Partition};
use proptest::prelude::*;

/// Leaf intervals and witnesses of a 1-D partition (preorder bisection).
fn leaves(p: &Partition) -> Vec<(f64, f64, Option<f64>, bool)> {
    let mut out = Vec::new();
    let mut stack = vec![(p.region[0][0], p.region[0][1])];
    let mut i = 0;
    while let Some((lo, hi)) = stack.pop() {
        match &p.nodes[i] {
            Node::Split(_) => {
                let m = 0.5 * (lo + hi);
                stack.push((m, hi));
                stack.push((lo, m));
            }
            Node::Leaf(l) => out.push((lo, hi, l.u.as_ref().map(|u| u[0]), l.d == Some(true))),
        }
        i += 1;
    }
    out
}

fn omega(x: f64) -> f64 {
    x.abs()
}
fn f(x: f64, u: f64) -> f64 {
    x + 0.5 * u
}

/// Re-verify the theorem of an accepted (possibly mutated) tiny certificate by sampling.
fn theorem_holds(c: &Certificate) -> Result<(), String> {
    let t = &c.theorem;
    let tol = 1e-12;
    let nu = |x: f64| t.p[0][0] * x * x;
    let kx = |x: f64| t.u_eq[0] + t.k[0][0] * x;
    let in_u = |u: f64| (-1.0 - tol..=1.0 + tol).contains(&u);
    let in_x = |x: f64| (-1.0 - tol..=1.0 + tol).contains(&x);
    let c2l = leaves(&c.conditions.c2);
    let c4l = leaves(&c.conditions.c4);
    let witness = |ls: &[(f64, f64, Option<f64>, bool)], x: f64| {
        ls.iter()
            .filter(|l| l.0 <= x && x <= l.1)
            .filter_map(|l| l.2)
            .collect::<Vec<f64>>()
    };
    let n = 4001;
    for i in 0..n {
        let x = -1.0 + 2.0 * i as f64 / (n - 1) as f64;
        let v = nu(x);
        if v <= t.c1 {
            let u = kx(x);
            if !(in_u(u) && nu(f(x, u)) <= (1.0 - t.kappa) * v + tol) {
                return Err(format!("C1 false at x = {x}"));
            }
        }
        if t.c1 <= v && v <= t.c2 {
            let ok = witness(&c2l, x)
                .iter()
                .any(|&u| in_u(u) && in_x(f(x, u)) && nu(f(x, u)) <= v - t.delta_nu + tol);
            if !ok {
                return Err(format!("C2 false at x = {x}"));
            }
        }
        if omega(x) <= t.omega1 && v > t.c2 + tol {
            return Err(format!("C3 false at x = {x}"));
        }
        let w = omega(x);
        if t.omega1 <= w && w <= t.omega2 {
            let ok = witness(&c4l, x)
                .iter()
                .any(|&u| in_u(u) && in_x(f(x, u)) && omega(f(x, u)) <= w - t.delta_omega + tol);
            if !ok {
                return Err(format!("C4 false at x = {x}"));
            }
        }
    }
    // E_c1, E_c2 ⊆ X, and the volume claim against the true vol(D)/vol(X).
    let r2 = (t.c2 / t.p[0][0]).sqrt();
    if r2 > 1.0 + tol {
        return Err("E_c2 not in X".into());
    }
    let d_len: f64 = (0..n)
        .filter(|&i| {
            let x = -1.0 + 2.0 * i as f64 / (n - 1) as f64;
            omega(x) <= t.omega2 || nu(x) <= t.c2
        })
        .count() as f64
        / n as f64;
    if c.summary.certified_volume_fraction > d_len + 2.0 / n as f64 {
        return Err(format!(
            "volume claim {} > true fraction {d_len}",
            c.summary.certified_volume_fraction
        ));
    }
    Ok(())
}

fn mutate(c: &mut Certificate, which: usize, factor: f64) {
    let t = &mut c.theorem;
    let leaf_u = |p: &mut Partition, k: usize, factor: f64| {
        let mut seen = 0;
        for n in p.nodes.iter_mut() {
            if let Node::Leaf(l) = n {
                if let Some(u) = &mut l.u {
                    if seen == k {
                        u[0] *= factor;
                    }
                    seen += 1;
                }
            }
        }
    };
    match which {
        0 => {
            t.omega1 *= factor;
            c.summary.omega1 = t.omega1;
        }
        1 => {
            t.omega2 *= factor;
            c.summary.omega2 = t.omega2;
        }
        2 => {
            t.c1 *= factor;
            c.summary.c1 = t.c1;
        }
        3 => {
            t.c2 *= factor;
            c.summary.c2 = t.c2;
        }
        4 => t.delta_nu *= factor,
        5 => t.delta_omega *= factor,
        6 => t.kappa = (t.kappa * factor).min(0.999),
        7 => c.summary.certified_volume_fraction *= factor,
        8 => c.conditions.c1.local_radius[0] *= factor,
        9 => leaf_u(
            &mut c.conditions.c4,
            (factor.abs() * 10.0) as usize % 6,
            factor,
        ),
        _ => leaf_u(
            &mut c.conditions.c2,
            (factor.abs() * 10.0) as usize % 4,
            factor,
        ),
    }
}

#[test]
fn the_unmutated_certificate_is_true() {
    theorem_holds(&tiny_cert()).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
    #[test]
    fn mutations_are_rejected_or_true(which in 0usize..11, factor in -1.0f64..6.0) {
        let mut c = tiny_cert();
        mutate(&mut c, which, factor);
        let rep = check(&c);
        if rep.accepted {
            prop_assert!(theorem_holds(&c).is_ok(), "accepted but false: {:?}", theorem_holds(&c));
        }
    }
}
