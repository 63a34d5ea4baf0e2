//! Deterministic single-field mutations of the hand-built certificates are either REJECTED or,
//! if ACCEPTED, still true: every claim of the theorem (C1–C5, `E_c2 ⊆ X`, the centre box, the
//! volume claims) is re-verified by dense sampling in plain f64 from the raw mathematics (the
//! dynamics and ω written out here), independent of the checker, with tolerances far below the
//! certificates' margins. The number of accepted mutations is asserted exactly, so the test
//! cannot pass vacuously (nothing accepted) nor by rejecting everything.
#![allow(clippy::needless_range_loop)]

mod common;

use common::certs::{autonomous_cert, c5_cert, krawczyk_cert, vertices_cert};
use common::{tiny_cert, walk};
use dosverify_check::check;
use dosverify_check::schema::{Certificate, FixedPoint, LeafKind, Node, Partition};

type Dyn = fn(&[f64], &[f64]) -> Vec<f64>;
type Omega = fn(&[f64]) -> f64;

struct Sys {
    name: &'static str,
    cert: Certificate,
    f: Dyn,
    omega: Omega,
}

fn systems() -> Vec<Sys> {
    vec![
        Sys {
            name: "tiny",
            cert: tiny_cert(),
            f: |x, u| vec![x[0] + 0.5 * u[0]],
            omega: |x| x[0].abs(),
        },
        Sys {
            name: "krawczyk",
            cert: krawczyk_cert(),
            f: |x, u| vec![0.3 * x[0] + 0.14 + 0.5 * u[0]],
            omega: |x| x[0].abs(),
        },
        Sys {
            name: "vertices",
            cert: vertices_cert(),
            f: |x, u| {
                vec![
                    0.5 * x[0] + 0.1 * x[1] + 0.05 * x[0] * x[0],
                    0.4 * x[1] + 0.2 * x[0].sin() + 0.5 * u[0],
                ]
            },
            omega: |x| x[0].abs(),
        },
        Sys {
            name: "autonomous",
            cert: autonomous_cert(),
            f: |x, _| vec![0.6 * x[0] + 0.2 * x[1], -0.2 * x[0] + 0.6 * x[1]],
            omega: |x| x[0].abs(),
        },
        Sys {
            name: "c5",
            cert: c5_cert(),
            f: |x, u| vec![0.6 * x[0] + 0.5 * u[0], 0.6 * x[1]],
            omega: |x| x[0].abs(),
        },
    ]
}

struct L {
    bx: Vec<[f64; 2]>,
    t: LeafKind,
    u: Vec<f64>,
    k: u32,
    /// The hold of a C5 witness (1 when absent).
    s: u32,
}

fn leaves(p: &Partition) -> Vec<L> {
    walk(p)
        .into_iter()
        .map(|l| L {
            bx: l.bx,
            t: l.leaf.t,
            u: l.leaf.u.clone().unwrap_or_default(),
            k: l.leaf.k.unwrap_or(0),
            s: l.leaf.s.unwrap_or(1),
        })
        .collect()
}

fn inside(bx: &[[f64; 2]], x: &[f64]) -> bool {
    bx.iter().zip(x).all(|(b, v)| b[0] <= *v && *v <= b[1])
}

/// Re-verify the theorem of an accepted certificate by sampling a grid of `X`.
fn theorem_holds(s: &Sys, c: &Certificate) -> Result<(), String> {
    let t = &c.theorem;
    let sys = &c.model.system;
    let n = sys.states.len();
    let tol = 1e-9;
    let dom = &sys.domain;
    let ub = &sys.input_box;
    let in_u = |u: &[f64]| {
        u.iter()
            .zip(ub)
            .all(|(v, b)| b[0] - tol <= *v && *v <= b[1] + tol)
    };
    let in_x = |x: &[f64]| {
        x.iter()
            .zip(dom)
            .all(|(v, b)| b[0] - tol <= *v && *v <= b[1] + tol)
    };
    let g = |x: &[f64]| -> Vec<f64> {
        let u: Vec<f64> = (0..t.u_eq.len())
            .map(|j| t.u_eq[j] + (0..n).map(|i| t.k[j][i] * (x[i] - t.x_eq[i])).sum::<f64>())
            .collect();
        (s.f)(x, &u)
    };
    // The equilibrium: x* if exact, else the limit of the (contracting) closed loop.
    let mut xh = t.x_eq.clone();
    if matches!(t.fixed_point, FixedPoint::Krawczyk { .. }) {
        for _ in 0..500 {
            xh = g(&xh);
        }
    }
    for i in 0..n {
        if !(t.centre[i][0] - 1e-16 <= xh[i] && xh[i] <= t.centre[i][1] + 1e-16) {
            return Err(format!(
                "x̂ = {xh:?} is not in the centre box {:?}",
                t.centre
            ));
        }
    }
    let nu = |x: &[f64]| -> f64 {
        let mut v = 0.0;
        for i in 0..n {
            for j in 0..n {
                v += (x[i] - xh[i]) * t.p[i][j] * (x[j] - xh[j]);
            }
        }
        v
    };
    let in_d = |x: &[f64]| (s.omega)(x) <= t.omega2 + tol || nu(x) <= t.c2 + tol;
    let c2l = leaves(&c.conditions.c2);
    let c4l = leaves(&c.conditions.c4);
    let c5l = c.conditions.c5.as_ref().map(leaves).unwrap_or_default();
    let decreases = |ls: &[L], x: &[f64], v: &dyn Fn(&[f64]) -> f64, by: f64| {
        ls.iter()
            .filter(|l| l.t == LeafKind::Proved && inside(&l.bx, x))
            .any(|l| {
                let y = (s.f)(x, &l.u);
                in_u(&l.u) && in_x(&y) && v(&y) <= v(x) - by + tol
            })
    };
    let side = if n == 1 { 4001 } else { 121 };
    let mut count = 0usize;
    let (mut nd, mut ndp) = (0usize, 0usize);
    let mut idx = vec![0usize; n];
    loop {
        let x: Vec<f64> = (0..n)
            .map(|i| dom[i][0] + (dom[i][1] - dom[i][0]) * idx[i] as f64 / (side - 1) as f64)
            .collect();
        count += 1;
        let v = nu(&x);
        if v <= t.c1 {
            let u: Vec<f64> = (0..t.u_eq.len())
                .map(|j| t.u_eq[j] + (0..n).map(|i| t.k[j][i] * (x[i] - t.x_eq[i])).sum::<f64>())
                .collect();
            let y = (s.f)(&x, &u);
            if !(in_u(&u) && nu(&y) <= (1.0 - t.kappa) * v + tol) {
                return Err(format!("C1 false at x = {x:?}"));
            }
        }
        if t.c1 <= v && v <= t.c2 && !decreases(&c2l, &x, &nu, t.delta_nu) {
            return Err(format!("C2 false at x = {x:?}"));
        }
        let w = (s.omega)(&x);
        if w <= t.omega1 && v > t.c2 + tol {
            return Err(format!("C3 false at x = {x:?}"));
        }
        // C4 is needed outside E_c2 only (inside it the ν-controller drives).
        if v > t.c2
            && t.omega1 <= w
            && w <= t.omega2
            && !decreases(&c4l, &x, &s.omega, t.delta_omega)
        {
            return Err(format!("C4 false at x = {x:?}"));
        }
        let mut plus = in_d(&x);
        for l in c5l.iter().filter(|l| inside(&l.bx, &x)) {
            match l.t {
                LeafKind::InD => {
                    if !in_d(&x) {
                        return Err(format!("C5 in_d false at x = {x:?}"));
                    }
                    plus = true;
                }
                LeafKind::Reach => {
                    let mut y = x.clone();
                    let mut stays = true;
                    for _ in 0..l.s {
                        y = (s.f)(&y, &l.u);
                        stays &= in_x(&y);
                    }
                    let ok = in_u(&l.u)
                        && stays
                        && (in_d(&y)
                            || c5l
                                .iter()
                                .any(|m| m.t == LeafKind::Reach && m.k < l.k && inside(&m.bx, &y)));
                    if !ok {
                        return Err(format!("C5 reach (layer {}) false at x = {x:?}", l.k));
                    }
                    plus = true;
                }
                _ => {}
            }
        }
        nd += in_d(&x) as usize;
        ndp += plus as usize;
        // next grid point
        let mut i = 0;
        loop {
            if i == n {
                break;
            }
            idx[i] += 1;
            if idx[i] < side {
                break;
            }
            idx[i] = 0;
            i += 1;
        }
        if i == n {
            break;
        }
    }
    // E_c2 ⊆ X (bounding box from P⁻¹, n ≤ 2 here).
    let pinv_diag: Vec<f64> = if n == 1 {
        vec![1.0 / t.p[0][0]]
    } else {
        let det = t.p[0][0] * t.p[1][1] - t.p[0][1] * t.p[1][0];
        vec![t.p[1][1] / det, t.p[0][0] / det]
    };
    for i in 0..n {
        let r = (t.c2 * pinv_diag[i]).sqrt();
        if xh[i] - r < dom[i][0] - tol || xh[i] + r > dom[i][1] + tol {
            return Err("E_c2 not in X".into());
        }
    }
    // Volume claims against the sampled fractions (grid error ≈ a boundary layer of cells).
    let slack = 3.0 * n as f64 / side as f64;
    let (fd, fdp) = (nd as f64 / count as f64, ndp as f64 / count as f64);
    if c.summary.omega_volume_fraction > fd + slack {
        return Err(format!(
            "vol(D) claim {} > sampled {fd}",
            c.summary.omega_volume_fraction
        ));
    }
    if c.summary.certified_volume_fraction > fdp + slack {
        return Err(format!(
            "vol(D⁺) claim {} > sampled {fdp}",
            c.summary.certified_volume_fraction
        ));
    }
    Ok(())
}

const FACTORS: [f64; 8] = [-1.0, 0.0, 0.5, 0.9, 0.99, 1.01, 1.1, 2.0];
const FIELDS: usize = 15;

/// Apply mutation `which` with `factor`; false when it does not apply to this certificate.
fn mutate(c: &mut Certificate, which: usize, factor: f64) -> bool {
    let nth_u = |p: &mut Partition, kind: LeafKind, factor: f64| -> bool {
        for nd in p.nodes.iter_mut() {
            if let Node::Leaf(l) = nd {
                if l.t == kind {
                    if let Some(u) = &mut std::sync::Arc::make_mut(l).u {
                        if !u.is_empty() {
                            u[0] = u[0] * factor + (factor - 1.0) * 0.3;
                            return true;
                        }
                    }
                }
            }
        }
        false
    };
    let t = &mut c.theorem;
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
        8 => c.summary.omega_volume_fraction *= factor,
        9 => c.conditions.c1.local_radius[0] *= factor,
        10 => return nth_u(&mut c.conditions.c4, LeafKind::Proved, factor),
        11 => return nth_u(&mut c.conditions.c2, LeafKind::Proved, factor),
        12 => match &mut c.conditions.c5 {
            Some(p) => return nth_u(p, LeafKind::Reach, factor),
            None => return false,
        },
        13 => {
            // The centre box scaled about x* (only meaningful for Krawczyk boxes).
            if !matches!(t.fixed_point, FixedPoint::Krawczyk { .. }) {
                return false;
            }
            for (b, x) in t.centre.iter_mut().zip(&t.x_eq) {
                let h = 0.5 * (b[1] - b[0]) * factor.abs();
                *b = [x - h, x + h];
            }
        }
        _ => {
            // The layer of the last reach leaf of C5, scaled (at least 1).
            let Some(p) = &mut c.conditions.c5 else {
                return false;
            };
            let Some(l) = p.nodes.iter_mut().rev().find_map(|nd| match nd {
                Node::Leaf(l) if l.t == LeafKind::Reach => Some(l),
                _ => None,
            }) else {
                return false;
            };
            let k = ((l.k.unwrap_or(1) as f64 * factor).round()).max(1.0) as u32;
            std::sync::Arc::make_mut(l).k = Some(k);
            common::fill_summary(c);
        }
    }
    true
}

#[test]
fn the_unmutated_certificates_are_true() {
    for s in systems() {
        theorem_holds(&s, &s.cert).unwrap_or_else(|e| panic!("{}: {e}", s.name));
    }
}

#[test]
fn mutations_are_rejected_or_true() {
    let mut report = Vec::new();
    let mut per = Vec::new();
    let (mut total, mut acc) = (0usize, 0usize);
    for s in systems() {
        let mut a = 0;
        for which in 0..FIELDS {
            for f in FACTORS {
                let mut c = s.cert.clone();
                if !mutate(&mut c, which, f) {
                    continue;
                }
                total += 1;
                if check(&c).accepted {
                    a += 1;
                    if let Err(e) = theorem_holds(&s, &c) {
                        panic!("{}: mutation {which} × {f} accepted but false: {e}", s.name);
                    }
                }
            }
        }
        acc += a;
        per.push(a);
        report.push(format!("{} {a}", s.name));
    }
    println!(
        "accepted mutations: {} of {total} ({})",
        acc,
        report.join(", ")
    );
    assert_eq!(total, 472, "the mutation set changed");
    assert_eq!(
        per, EXPECTED_ACCEPTED,
        "accepted mutations per certificate: {report:?}"
    );
}

/// How many mutations the checker accepts per certificate (tiny, krawczyk, vertices, autonomous,
/// c5), each re-verified by sampling above; 254 of 472 in all. A change means the checker became
/// stricter or more permissive somewhere: find the mutation that flipped before updating this.
/// (251 → 254: C4's exemption of boxes inside `E_c2` admits three more mutations of the tiny
/// certificate, each true by the sampled theorem, which asks C4 only where `ν > c2`.)
const EXPECTED_ACCEPTED: [usize; 5] = [49, 54, 48, 45, 58];
