//! C2's matrix argument with per-piece input ranges, on the 6-state quadrotor (where the
//! saturated feedback's inputs vary most): its contraction claim is sampled on `E_cm`, and the
//! per-piece ranges must be what the proof used (counted, so the test cannot pass vacuously);
//! the polytopic designs, which see inputs scaled like their box, must be feasible there. The
//! per-piece range itself is sampled where the feedback saturates (the upright pendulum).

use dosverify::baseline::{design, BaselineSettings};
use dosverify::certify::matrix;
use dosverify::certify::quadratic as levels;
use dosverify::interval::Interval;
use dosverify::partition::for_each_leaf;
use dosverify::system::System;
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn load(name: &str) -> System {
    System::load(std::path::Path::new(&format!(
        "{}/examples/{name}",
        env!("CARGO_MANIFEST_DIR")
    )))
    .unwrap()
}

#[test]
fn per_piece_inputs_widen_the_quadrotor_matrix_argument_and_its_claim_holds_on_samples() {
    let sys = load("quadrotor2d.json");
    let settings = BaselineSettings::default().resolved(&sys);
    let cands = design::candidates(&sys, &settings);
    // The polytopic designs see the inputs scaled like their box: with U's full range (zero
    // thrust included) they were infeasible at every scale.
    let feasible: Vec<&str> = cands
        .iter()
        .filter(|c| c.name.starts_with("lmi-robust-") && !c.p.is_empty())
        .map(|c| c.name.as_str())
        .collect();
    assert!(
        feasible.len() >= 2,
        "feasible polytopic designs: {feasible:?}"
    );
    let c = cands
        .iter()
        .find(|c| c.name == "lmi-shaped" && !c.p.is_empty())
        .expect("the shaped design solves on the quadrotor");
    let proof = levels::prove_ellipsoids(&sys, &c.p, &c.k, &settings, None).unwrap();
    let mat = proof.c2_matrix.clone().expect("a matrix argument");
    let (cm, k2) = (mat.level, mat.kappa);
    // Before the per-piece ranges this design's matrix argument stopped at cm = 1.95e-3 (36
    // pieces), 2.3 × c1: the per-piece ranges must take it well beyond (1.27e-2 measured).
    assert!(cm > 5.0 * proof.c1, "cm = {cm:e}, c1 = {:e}", proof.c1);

    // The per-piece ranges are narrower than the global one on most pieces.
    let q = levels::Quad::with_centre(&sys, &c.p, &c.k, proof.centre.centre.clone());
    let l2 = levels::region_in_domain(&q, cm).unwrap();
    let v = matrix::input_range(&q, &mat.h, &l2).unwrap();
    let (mut pieces, mut narrower) = (0usize, 0usize);
    for_each_leaf(&mat.partition, |b, _| {
        pieces += 1;
        let vb = matrix::piece_input_range(&q, &mat.h, b, &v);
        let w = |x: &[Interval]| x.iter().map(|i| i.hi - i.lo).sum::<f64>();
        narrower += usize::from(w(&vb) < 0.5 * w(&v));
    })
    .unwrap();
    assert!(pieces > 1, "{pieces} pieces");
    assert!(narrower * 2 > pieces, "{narrower} of {pieces} pieces");

    // The claim: ν(f(x, clamp_U(u* + K(x − x*)))) ≤ (1 − κ2)·ν(x) on E_cm, sampled inside and on
    // the boundary (x = x̂ + L⁻ᵀy, |y|² ≤ cm, with P = LLᵀ).
    let n = sys.n;
    let p = DMatrix::from_fn(n, n, |i, j| c.p[i][j]);
    let l = p.clone().cholesky().unwrap().l();
    let lt_inv = l.transpose().try_inverse().unwrap();
    let centre: Vec<f64> = proof.centre.centre.iter().map(|i| i.mid()).collect();
    let nu = |x: &[f64]| {
        let e = DMatrix::from_fn(n, 1, |i, _| x[i] - centre[i]);
        (e.transpose() * &p * &e)[(0, 0)]
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut fx = vec![0.0; n];
    let (mut checked, mut saturated) = (0usize, 0usize);
    for s in 0..20_000 {
        let mut y: Vec<f64> = (0..n)
            .map(|_| {
                let (a, b): (f64, f64) = (1.0 - rng.gen::<f64>(), rng.gen());
                (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
            })
            .collect();
        let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
        // Half the samples on the boundary, the others inside.
        let r = cm.sqrt()
            * if s % 2 == 0 {
                1.0
            } else {
                rng.gen::<f64>().powf(1.0 / n as f64)
            };
        y.iter_mut().for_each(|v| *v *= r / norm);
        let e = &lt_inv * DMatrix::from_fn(n, 1, |i, _| y[i]);
        let x: Vec<f64> = (0..n).map(|i| centre[i] + e[(i, 0)]).collect();
        let u: Vec<f64> = (0..sys.m)
            .map(|j| {
                let raw = sys.u_eq[j]
                    + (0..n)
                        .map(|i| c.k[j][i] * (x[i] - sys.x_eq[i]))
                        .sum::<f64>();
                let b = sys.input_box[j];
                saturated += usize::from(raw < b.lo || raw > b.hi);
                raw.clamp(b.lo, b.hi)
            })
            .collect();
        sys.step(&x, &u, &mut fx);
        let (v0, v1) = (nu(&x), nu(&fx));
        assert!(
            v1 <= (1.0 - k2) * v0,
            "x = {x:?}: ν {v0:e} → {v1:e}, more than 1 − κ2 = 1 − {k2:e}"
        );
        checked += 1;
    }
    assert_eq!(checked, 20_000);
    eprintln!(
        "cm = {cm:e} (c1 = {:e}), {pieces} pieces, {narrower} with narrower inputs, {saturated} saturated inputs in {checked} samples",
        proof.c1
    );
}

/// The rule itself: for `x` with `û + H(x − x̂) ∈ U`, every point `x(t)` of the segment from `x̂`
/// and its input `û + t·(clamp(û + K(x − x̂)) − û)` lie in `B × V(B)` for the grid cell `B` that
/// holds `x(t)`. On the upright pendulum (`U` narrowed to ±1) with `H = 0.35·K`, where `K` saturates (the
/// saturated samples are counted, so the clamp is exercised).
#[test]
fn per_piece_input_ranges_contain_the_segment_inputs() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/certs/pendulum_upright.cert.json"
    ))
    .unwrap();
    let cert: dosverify::schema::Certificate = serde_json::from_str(&text).unwrap();
    // U narrowed to [−1, 1] (from ±3) so that the feedback saturates inside X.
    let mut spec = cert.model.system.clone();
    spec.input_box = vec![[-1.0, 1.0]];
    let sys = System::from_spec(spec, "pendulum_upright").unwrap();
    let t = &cert.theorem;
    let centre: Vec<Interval> = t
        .centre
        .iter()
        .map(|[a, b]| Interval::new(*a, *b))
        .collect();
    let q = levels::Quad::with_centre(&sys, &t.p, &t.k, centre.clone());
    let h: Vec<Vec<f64>> =
        t.k.iter()
            .map(|r| r.iter().map(|v| 0.35 * v).collect())
            .collect();
    // The largest level (by thirds from the domain cap) where H's ellipsoidal bound holds.
    let mut c = 0.999 * levels::c_domain_cap(&q);
    while !matrix::h_input_ok(&q, &h, c) {
        c /= 1.5;
        assert!(c > 1e-9, "H = 0.35·K leaves U at every level");
    }
    let l = levels::region_in_domain(&q, c).unwrap();
    let v = matrix::input_range(&q, &h, &l).unwrap();
    let n = sys.n;
    let xh: Vec<f64> = centre.iter().map(|i| i.mid()).collect();
    let uh: Vec<f64> = (0..sys.m)
        .map(|j| {
            sys.u_eq[j]
                + (0..n)
                    .map(|i| t.k[j][i] * (xh[i] - sys.x_eq[i]))
                    .sum::<f64>()
        })
        .collect();
    let cells = 16usize;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut checked, mut saturated) = (0usize, 0usize);
    while checked < 20_000 {
        let x: Vec<f64> = l.iter().map(|b| rng.gen_range(b.lo..=b.hi)).collect();
        if q.nu.eval(&x) > c {
            continue;
        }
        let e: Vec<f64> = (0..n).map(|i| x[i] - xh[i]).collect();
        let s: Vec<f64> = (0..sys.m)
            .map(|j| {
                let b = sys.input_box[j];
                let ke = uh[j] + (0..n).map(|i| t.k[j][i] * e[i]).sum::<f64>();
                let he = uh[j] + (0..n).map(|i| h[j][i] * e[i]).sum::<f64>();
                assert!(b.lo <= he && he <= b.hi, "û + He leaves U at {x:?}");
                saturated += usize::from(ke < b.lo || ke > b.hi);
                ke.clamp(b.lo, b.hi) - uh[j]
            })
            .collect();
        let tt: f64 = rng.gen();
        let xt: Vec<f64> = (0..n).map(|i| xh[i] + tt * e[i]).collect();
        let cell: Vec<Interval> = (0..n)
            .map(|i| {
                let w = (l[i].hi - l[i].lo) / cells as f64;
                let k = (((xt[i] - l[i].lo) / w).floor() as usize).min(cells - 1);
                let lo = l[i].lo + k as f64 * w;
                let hi = if k + 1 == cells { l[i].hi } else { lo + w };
                // The segment point lies in the cell up to the rounding of its bounds.
                Interval::new(lo.min(xt[i]), hi.max(xt[i]))
            })
            .collect();
        let vb = matrix::piece_input_range(&q, &h, &cell, &v);
        for j in 0..sys.m {
            let ut = uh[j] + tt * s[j];
            assert!(
                vb[j].lo <= ut && ut <= vb[j].hi,
                "x = {x:?}, t = {tt}: input {ut} outside V(B)_{j} = [{}, {}]",
                vb[j].lo,
                vb[j].hi
            );
        }
        checked += 1;
    }
    assert!(
        saturated >= 1000,
        "{saturated} saturated samples of {checked}"
    );
    eprintln!("{checked} segment points inside V(B), {saturated} with K saturated");
}
