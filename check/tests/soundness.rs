//! Sampling soundness tests: for random boxes and points inside them, every enclosure the checker
//! computes must contain (or, for two independent enclosures of the same real, overlap) the value
//! at the point. Basic operations are tested exactly with error-free transformations.
#![allow(clippy::needless_range_loop)]

mod common;

use common::certs::{skeleton, Spec};
use dosverify_check::check;
use dosverify_check::eval::{eval, Dynamics, FixedUImage};
use dosverify_check::expr::parse;
use dosverify_check::interval::I;
use dosverify_check::net::{
    h4_crown, h4_crown_alphas, h4_difference, h4_mean_value, H4Scratch, Net,
};
use dosverify_check::schema::{FixedPoint, LocalMethod};
use dosverify_check::schema::{LayerSpec, MlpSpec};
use proptest::prelude::*;
use std::collections::BTreeMap;

/// splitmix64: deterministic test data from one seed.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// Exact containment of `x ∘ y = s + e` (e the exact rounding error) in `r`.
fn contains_exact(r: I, s: f64, e: f64) -> bool {
    let lo_ok = r.lo < s || (r.lo == s && e >= 0.0);
    let hi_ok = r.hi > s || (r.hi == s && e <= 0.0);
    lo_ok && hi_ok
}

fn arb_interval() -> impl Strategy<Value = (f64, f64, f64)> {
    (-1e3f64..1e3, 0.0f64..10.0, 0.0f64..1.0).prop_map(|(a, w, t)| (a, a + w, a + t * w))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn add_sub_mul_contain_exact_results((alo, ahi, x) in arb_interval(), (blo, bhi, y) in arb_interval()) {
        let a = I::new(alo, ahi);
        let b = I::new(blo, bhi);
        let s = x + y;
        let bb = s - x;
        let e = (x - (s - bb)) + (y - bb);
        prop_assert!(contains_exact(a + b, s, e));
        let d = x - y;
        let bb = d - x;
        let e = (x - (d - bb)) + (-y - bb);
        prop_assert!(contains_exact(a - b, d, e));
        let p = x * y;
        let e = x.mul_add(y, -p);
        prop_assert!(contains_exact(a * b, p, e));
        let sq = x * x;
        prop_assert!(contains_exact(a.sqr(), sq, x.mul_add(x, -sq)));
    }

    #[test]
    fn div_sqrt_and_libm_contain_point_values((alo, ahi, x) in arb_interval(), (blo, bhi, y) in arb_interval(), k in 0i32..6) {
        let a = I::new(alo, ahi);
        let b = I::new(blo, bhi);
        prop_assert!((a / b).contains(x / y) || b.contains_zero());
        let small = I::new(alo / 200.0, ahi / 200.0);
        let xs = x / 200.0;
        prop_assert!(small.sin().contains(xs.sin()));
        prop_assert!(small.cos().contains(xs.cos()));
        prop_assert!(small.exp().contains(xs.exp()));
        prop_assert!(small.tanh().contains(xs.tanh()));
        prop_assert!(small.powi(k).contains(xs.powi(k)));
        let t = I::new(alo / 1000.0, ahi / 1000.0);
        if t.tan().is_finite() { prop_assert!(t.tan().contains((x / 1000.0).tan())); }
        let pos = I::new(alo.abs() + 1e-3, alo.abs() + 1e-3 + (ahi - alo));
        let xp = alo.abs() + 1e-3 + (x - alo);
        prop_assert!(pos.sqrt().contains(xp.sqrt()));
        prop_assert!(pos.ln().contains(xp.ln()));
        prop_assert!(pos.pow(I::point(0.7)).contains(xp.powf(0.7)));
        prop_assert!(pos.pow(I::new(0.5, 1.5)).contains(xp.powf(1.0)));
    }
}

fn dynamics(src: &[&str], n: usize) -> Dynamics {
    let names: Vec<String> = (1..=n)
        .map(|i| format!("x{i}"))
        .chain(["u".to_string()])
        .collect();
    let exprs = src
        .iter()
        .map(|s| parse(s, &names, &BTreeMap::new()).unwrap())
        .collect();
    Dynamics { n, m: 1, exprs }
}

fn random_net(rng: &mut Rng, n: usize, widths: &[usize]) -> Net {
    let mut layers = Vec::new();
    let mut nin = 2 * n;
    for &w in widths.iter().chain([1usize].iter()) {
        let weights = (0..w)
            .map(|_| (0..nin).map(|_| rng.range(-1.0, 1.0)).collect())
            .collect();
        let biases = (0..w).map(|_| rng.range(-0.3, 0.3)).collect();
        layers.push(LayerSpec { weights, biases });
        nin = w;
    }
    Net::from_spec(&MlpSpec { layers }, n).unwrap()
}

fn random_box(rng: &mut Rng, n: usize, w: f64) -> Vec<I> {
    (0..n)
        .map(|_| {
            let c = rng.range(-0.8, 0.8);
            let r = rng.range(0.0, w);
            I::new(c - r, c + r)
        })
        .collect()
}

/// A random point of the box; one time in four a random corner (where linear bounds are tight).
fn sample(rng: &mut Rng, b: &[I]) -> Vec<f64> {
    let corner = rng.next() < 0.25;
    b.iter()
        .map(|x| {
            let t = rng.next();
            if corner {
                if t < 0.5 {
                    x.lo
                } else {
                    x.hi
                }
            } else {
                x.lo + (x.hi - x.lo) * t
            }
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn dynamics_enclosures_and_mean_value_form(seed in any::<u64>()) {
        let mut rng = Rng(seed);
        let d = dynamics(&["x1 + 0.1*x2", "x2 + 0.1*(x1 + x1^3 + x2 + u) + 0.05*sin(3*x1)*exp(x2) - 0.01*abs(x2)"], 2);
        let b = random_box(&mut rng, 2, 0.3);
        let u = [rng.range(-0.5, 0.5)];
        let mut img = FixedUImage::new(2);
        d.image_fixed_u(&b, &u, &mut img);
        for _ in 0..50 {
            let x = sample(&mut rng, &b);
            let vars = [I::point(x[0]), I::point(x[1]), I::point(u[0])];
            for i in 0..2 {
                let v = eval(&d.exprs[i], &vars);
                prop_assert!(v.overlaps(img.z[i]), "f{} at {:?}: {:?} vs {:?}", i, x, v, img.z[i]);
                let mut mv = img.fc[i];
                for k in 0..2 { mv = mv + img.jac[i * 2 + k] * (I::point(x[k]) - I::point(img.c[k])); }
                prop_assert!(v.overlaps(mv));
            }
        }
    }

    /// CROWN with a leaf's slopes (`al` / `au`): any slopes in [0, 1] — random, all 0, all 1 —
    /// give bounds on both ends that contain sampled values.
    #[test]
    fn slope_bounds_contain_sampled_values(seed in any::<u64>(), deep in any::<bool>()) {
        let mut rng = Rng(seed);
        let n = 2 + (seed % 2) as usize;
        let widths: &[usize] = if deep { &[12, 10, 8] } else { &[16, 16] };
        let net = random_net(&mut rng, n, widths);
        let w: usize = widths.iter().sum();
        let b = random_box(&mut rng, n, 0.4);
        let random: String = (0..w).map(|_| format!("{:02x}", (rng.next() * 255.0) as u8)).collect();
        let mut ends = Vec::new();
        for hex in [random, "00".repeat(w), "ff".repeat(w)] {
            let alpha = net.parse_alphas(&hex).unwrap();
            for lower in [true, false] {
                let mut bd = net.new_bounds();
                net.ibp(&b, &mut bd);
                ends.push((lower, net.end_with_alphas(&mut bd, lower, &alpha)));
            }
        }
        let mut bp = net.new_bounds();
        let mut checked = 0;
        for _ in 0..40 {
            let x = sample(&mut rng, &b);
            let v = net.eval_point(&x, &mut bp);
            for &(lower, e) in &ends {
                if lower {
                    prop_assert!(v.hi >= e, "ω = {:?} below the slope bound {}", v, e);
                } else {
                    prop_assert!(v.lo <= e, "ω = {:?} above the slope bound {}", v, e);
                }
                checked += 1;
            }
        }
        prop_assert_eq!(checked, 240);
        prop_assert!(net.parse_alphas(&"00".repeat(w + 1)).is_err());
    }

    #[test]
    fn network_bounds_contain_sampled_values(seed in any::<u64>(), deep in any::<bool>()) {
        let mut rng = Rng(seed);
        let n = 2 + (seed % 2) as usize;
        let widths: &[usize] = if deep { &[12, 10, 8] } else { &[16, 16] };
        let net = random_net(&mut rng, n, widths);
        let b = random_box(&mut rng, n, 0.2);
        let mut bd = net.new_bounds();
        let ibp = net.ibp(&b, &mut bd);
        let crown = net.crown_out(&mut bd);
        let full = net.tighten_full(&mut bd);
        prop_assert!(full.subset_of(ibp));
        let mut coef = vec![I::ZERO; n];
        let mu = net.crown_linear(&mut bd, 1.0, &mut coef);
        let mut g = vec![I::ZERO; n];
        net.grad(&mut bd, &mut g);
        let c: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let mut bp = net.new_bounds();
        let wc = net.eval_point(&c, &mut bp);
        for _ in 0..40 {
            let x = sample(&mut rng, &b);
            let w = net.eval_point(&x, &mut bp);
            prop_assert!(w.overlaps(ibp) && w.overlaps(crown) && w.overlaps(full), "{:?} {:?} {:?} {:?}", w, ibp, crown, full);
            let xi: Vec<I> = x.iter().map(|&v| I::point(v)).collect();
            prop_assert!(w.hi >= Net::concretize(&coef, mu, &xi));
            let mut lin = wc;
            for k in 0..n { lin = lin + g[k] * (xi[k] - I::point(c[k])); }
            prop_assert!(w.overlaps(lin));
        }
    }

    #[test]
    fn h4_bounds_are_sound(seed in any::<u64>()) {
        let mut rng = Rng(seed);
        let d = dynamics(&["x1 + 0.1*x2", "x2 + 0.1*(x1 + x1^3 + x2 + u)"], 2);
        let net = random_net(&mut rng, 2, &[20, 20]);
        let b = random_box(&mut rng, 2, if seed % 2 == 0 { 0.05 } else { 0.003 });
        let u = [rng.range(-0.5, 0.5)];
        let (img, mut s) = h4_setup(&d, &net, &b, &u);
        let mv = h4_mean_value(&net, &mut s, &b, &img);
        let cr = h4_crown(&net, &mut s, &b, &img);
        let df = h4_difference(&net, &s, &b, &img);
        net.refine(&mut s.bb);
        net.refine(&mut s.bz);
        let mv2 = h4_mean_value(&net, &mut s, &b, &img);
        let cr2 = h4_crown(&net, &mut s, &b, &img);
        let df2 = h4_difference(&net, &s, &b, &img);
        // Any slopes give a sound composed bound: random ones for both copies.
        let w = 40;
        let mut slopes = || -> Vec<f64> { (0..w).map(|_| rng.range(0.0, 1.0)).collect() };
        let (al, au) = (slopes(), slopes());
        let ca = h4_crown_alphas(&net, &mut s, &b, &img, &al, &au);
        let mut bp = net.new_bounds();
        for _ in 0..80 {
            let x = sample(&mut rng, &b);
            let h = h4_at(&d, &net, &x, &u, &mut bp);
            for ub in [mv, cr, mv2, cr2, df, df2, ca] {
                prop_assert!(h.lo <= ub, "h4 at {:?} ⊆ {:?} above bound {}", x, h, ub);
            }
        }
    }
}

/// The image data of `B` under `u` and the scratch with IBP hidden bounds of `B` and the image.
fn h4_setup(d: &Dynamics, net: &Net, b: &[I], u: &[f64]) -> (FixedUImage, H4Scratch) {
    let mut img = FixedUImage::new(b.len());
    d.image_fixed_u(b, u, &mut img);
    let mut s = H4Scratch::new(net);
    net.ibp(b, &mut s.bb);
    net.ibp(&img.z, &mut s.bz);
    (img, s)
}

/// An enclosure of the exact `h4(x) = ω(f(x, u)) − ω(x)` at the point `x`.
fn h4_at(
    d: &Dynamics,
    net: &Net,
    x: &[f64],
    u: &[f64],
    bp: &mut dosverify_check::net::Bounds,
) -> I {
    let vars: Vec<I> = x.iter().chain(u).map(|&v| I::point(v)).collect();
    let fx: Vec<I> = d.exprs.iter().map(|e| eval(e, &vars)).collect();
    net.ibp(&fx, bp) - net.eval_point(x, bp)
}

#[test]
fn crown_is_tighter_than_ibp_on_small_boxes() {
    let mut rng = Rng(7);
    let net = random_net(&mut rng, 2, &[20, 20]);
    let (mut wi, mut wc) = (0.0, 0.0);
    for _ in 0..200 {
        let b = random_box(&mut rng, 2, 0.05);
        let mut bd = net.new_bounds();
        let i = net.ibp(&b, &mut bd);
        let c = net.tighten_full(&mut bd);
        wi += i.hi - i.lo;
        wc += c.hi - c.lo;
    }
    assert!(wc < 0.8 * wi, "CROWN width {wc} vs IBP {wi}");
}

#[test]
fn h4_composed_bounds_beat_natural_on_small_boxes() {
    // With correlation kept, h4 over a small box is bounded much better than ω_hi(F(B)) − ω_lo(B).
    let mut rng = Rng(11);
    let d = dynamics(&["x1 + 0.1*x2", "x2 + 0.1*(x1 + x1^3 + x2 + u)"], 2);
    let net = random_net(&mut rng, 2, &[20, 20]);
    let (mut nat, mut best) = (0.0, 0.0);
    for _ in 0..100 {
        let b = random_box(&mut rng, 2, 0.02);
        let mut img = FixedUImage::new(2);
        d.image_fixed_u(&b, &[0.1], &mut img);
        let mut s = H4Scratch::new(&net);
        let wb = net.ibp(&b, &mut s.bb);
        let wz = net.ibp(&img.z, &mut s.bz);
        let natural = wz.hi - wb.lo;
        let mv = h4_mean_value(&net, &mut s, &b, &img);
        let cr = h4_crown(&net, &mut s, &b, &img);
        // distance of each bound above the value at the centre
        let c: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let mut bp = net.new_bounds();
        let h0 = net.ibp(&img.fc, &mut bp).lo - net.eval_point(&c, &mut bp).hi;
        nat += natural - h0;
        best += mv.min(cr) - h0;
    }
    assert!(best < 0.5 * nat, "composed {best} vs natural {nat}");
}

/// The difference bound on a fine time step (dt = 0.01), where the composed bound's error is
/// of the size of the box and the difference bound's of the size of the step: sound at every
/// sample (counted), and tighter than composed CROWN on most boxes.
#[test]
fn h4_difference_is_sound_and_wins_on_a_fine_time_step() {
    let mut rng = Rng(29);
    let d = dynamics(&["x1 + 0.01*x2", "x2 + 0.01*(x1 + x1^3 + x2 + u)"], 2);
    let (mut checked, mut wins, mut boxes) = (0, 0, 0);
    for _ in 0..100 {
        let net = random_net(&mut rng, 2, &[16, 16]);
        let b = random_box(&mut rng, 2, 0.1);
        let u = [rng.range(-0.5, 0.5)];
        let (img, mut s) = h4_setup(&d, &net, &b, &u);
        net.refine(&mut s.bb);
        net.refine(&mut s.bz);
        let cr = h4_crown(&net, &mut s, &b, &img);
        let df = h4_difference(&net, &s, &b, &img);
        boxes += 1;
        wins += usize::from(df < cr);
        let mut bp = net.new_bounds();
        for _ in 0..40 {
            let x = sample(&mut rng, &b);
            let h = h4_at(&d, &net, &x, &u, &mut bp);
            assert!(
                h.lo <= df,
                "h4 at {x:?} ⊆ {h:?} above the difference bound {df}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 4000);
    assert!(
        2 * wins > boxes,
        "the difference bound won on {wins} of {boxes} boxes"
    );
}

/// A 2-D certificate whose first steps pass for any data: constant dynamics `f ≡ c` (so the
/// closed loop's Jacobian is 0 and its fixed point is `c`), `X = [−10, 10]²`, and the regions
/// large; only the numbers under test vary.
#[allow(clippy::too_many_arguments)]
fn constant_map_cert(
    c: &[f64],
    inputs: usize,
    x_eq: Vec<f64>,
    u_eq: Vec<f64>,
    p: Vec<Vec<f64>>,
    k: Vec<Vec<f64>>,
    c1: f64,
    input_box: Vec<[f64; 2]>,
    centre: Vec<[f64; 2]>,
    fixed_point: FixedPoint,
) -> dosverify_check::schema::Certificate {
    let names = ["u1", "u2"];
    skeleton(Spec {
        states: vec!["x1", "x2"],
        inputs: names[..inputs].to_vec(),
        dynamics: c.iter().map(|v| format!("{v}")).collect(),
        input_box,
        domain: vec![[-10.0, 10.0], [-10.0, 10.0]],
        x_eq,
        u_eq,
        p,
        k,
        c1,
        kappa: 0.5,
        c2: c1,
        delta_nu: 0.1,
        omega: (-1.0, -1.0, 0.1),
        network: common::abs_net(2, 0),
        centre,
        fixed_point,
        local_radius: vec![2.0, 2.0],
        local_method: LocalMethod::Margin,
        c1_region: vec![[-10.0, 10.0], [-10.0, 10.0]],
        c2_region: vec![[-10.0, 10.0], [-10.0, 10.0]],
    })
}

/// Whether a fact starting with `prefix` was verified.
fn verified(rep: &dosverify_check::Report, prefix: &str) -> bool {
    rep.facts.iter().any(|f| f.starts_with(prefix))
}

/// The ellipsoidal input bound: when the checker verifies it, `u* + K(x − x*)` lies in `U` at
/// the points of `E_c1` (centred at the equilibrium `x̂ ∈ B̂`) that maximise and minimise each
/// input, and at random points of `E_c1`. The instances straddle the edge (`U` within ±2% of
/// the exact extent), so both outcomes occur.
#[test]
fn ellipsoidal_input_bound_is_sound() {
    let mut rng = Rng(2024);
    let (mut acc, mut rej) = (0, 0);
    for case in 0..400 {
        let m = 1 + case % 2;
        let a = rng.range(0.5, 3.0);
        let cc = rng.range(0.5, 3.0);
        let b = rng.range(-0.9, 0.9) * (a * cc).sqrt();
        let p = [[a, b], [b, cc]];
        let xs = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
        let us: Vec<f64> = (0..m).map(|_| rng.range(-1.0, 1.0)).collect();
        let k: Vec<Vec<f64>> = (0..m)
            .map(|_| vec![rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)])
            .collect();
        let c1 = rng.range(0.01, 1.0);
        // The equilibrium: x* itself (exact), or a constant c near x* inside a Krawczyk box.
        let krawczyk = case % 3 == 0;
        let (xh, centre, fp) = if krawczyk {
            let w = [rng.range(1e-6, 0.1), rng.range(1e-6, 0.1)];
            let xh = [
                xs[0] + rng.range(-0.9, 0.9) * w[0],
                xs[1] + rng.range(-0.9, 0.9) * w[1],
            ];
            (
                xh,
                vec![[xs[0] - w[0], xs[0] + w[0]], [xs[1] - w[1], xs[1] + w[1]]],
                FixedPoint::Krawczyk {
                    y: vec![vec![-1.0, 0.0], vec![0.0, -1.0]],
                },
            )
        } else {
            (xs, vec![[xs[0], xs[0]], [xs[1], xs[1]]], FixedPoint::Exact)
        };
        // Exact extent of u_i over E_c1(x̂): u*_i + K_i(x̂ − x*) ± sqrt(c1 K_i P⁻¹ K_iᵀ).
        let det = a * cc - b * b;
        let pinv = [[cc / det, -b / det], [-b / det, a / det]];
        let mut ubox = Vec::new();
        let mut centres = Vec::new();
        let mut rho = Vec::new();
        for j in 0..m {
            let q: f64 = (0..2)
                .map(|r| (0..2).map(|s| k[j][r] * pinv[r][s] * k[j][s]).sum::<f64>())
                .sum();
            let r = (c1 * q).sqrt();
            // The box of u*_i + K_i(B̂ − x*) (its centre is u*_i; the half-width from B̂).
            let hw: f64 = (0..2)
                .map(|i| k[j][i].abs() * 0.5 * (centre[i][1] - centre[i][0]))
                .sum();
            let (lo, hi) = (us[j] - hw - r, us[j] + hw + r);
            let s1 = rng.range(0.98, 1.02);
            let s2 = rng.range(0.98, 1.02);
            ubox.push([us[j] - (us[j] - lo) * s1, us[j] + (hi - us[j]) * s2]);
            centres.push(us[j] + (0..2).map(|i| k[j][i] * (xh[i] - xs[i])).sum::<f64>());
            rho.push(r);
        }
        let cert = constant_map_cert(
            &xh,
            m,
            xs.to_vec(),
            us.clone(),
            vec![p[0].to_vec(), p[1].to_vec()],
            k.clone(),
            c1,
            ubox.clone(),
            centre,
            fp,
        );
        let rep = check(&cert);
        if !verified(&rep, "C1 local:") {
            panic!(
                "case {case}: the steps before the input bound failed: {:?}",
                rep.failure
            );
        }
        if !verified(&rep, "C1 input bound:") {
            rej += 1;
            continue;
        }
        acc += 1;
        // Extreme points e = ±sqrt(c1)·P⁻¹K_iᵀ/sqrt(K_iP⁻¹K_iᵀ), and random points, around x̂.
        let mut pts: Vec<[f64; 2]> = Vec::new();
        for j in 0..m {
            let v = [
                pinv[0][0] * k[j][0] + pinv[0][1] * k[j][1],
                pinv[1][0] * k[j][0] + pinv[1][1] * k[j][1],
            ];
            let q = k[j][0] * v[0] + k[j][1] * v[1];
            if q > 0.0 {
                let s = (c1 / q).sqrt();
                pts.push([s * v[0], s * v[1]]);
                pts.push([-s * v[0], -s * v[1]]);
            }
        }
        for _ in 0..50 {
            let e = [rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)];
            let nu = a * e[0] * e[0] + 2.0 * b * e[0] * e[1] + cc * e[1] * e[1];
            if nu <= c1 {
                pts.push(e);
            }
        }
        for e in pts {
            for j in 0..m {
                let u = centres[j] + k[j][0] * e[0] + k[j][1] * e[1];
                let tol = 1e-12 * (1.0 + u.abs() + rho[j]);
                assert!(
                    ubox[j][0] - tol <= u && u <= ubox[j][1] + tol,
                    "case {case}: accepted, but u_{j} = {u} ∉ {:?} at e = {e:?}",
                    ubox[j]
                );
            }
        }
    }
    println!("input bound: accepted {acc}, rejected {rej}");
    assert!(acc > 50 && rej > 50, "accepted {acc}, rejected {rej}");
}

/// Krawczyk: when the checker verifies the fixed-point proof, the closed loop has exactly one
/// fixed point in `B̂`: for affine maps `x ↦ Ax + b` (2-D, the fixed point solved in f64) and
/// `x ↦ a·x + b + s·sin(x)` (1-D, located by bisection, with `F(x) = f(x) − x` changing sign
/// exactly once on a fine grid of `B̂`).
#[test]
fn krawczyk_is_sound() {
    let mut rng = Rng(77);
    let (mut acc, mut rej) = (0, 0);
    for case in 0..300 {
        let one_d = case % 2 == 1;
        let n = if one_d { 1 } else { 2 };
        let w: Vec<f64> = (0..n).map(|_| 10f64.powf(rng.range(-8.0, -2.0))).collect();
        let (dynamics, xt, y): (Vec<String>, Vec<f64>, Vec<Vec<f64>>) = if one_d {
            let (a, b, s) = (
                rng.range(-0.8, 0.8),
                rng.range(-1.0, 1.0),
                rng.range(-0.2, 0.2),
            );
            // Solve x = a x + b + s sin x by bisection on [-5, 5] (F is monotone: |a| + |s| < 1).
            let fx = |x: f64| a * x + b + s * x.sin() - x;
            let (mut lo, mut hi) = (-5.0f64, 5.0f64);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if fx(mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let d = a + s * lo.cos() - 1.0;
            let y = vec![vec![rng.range(0.8, 1.2) / d]];
            (vec![format!("{a}*x1 + {b} + {s}*sin(x1)")], vec![lo], y)
        } else {
            let a = [
                [rng.range(-0.6, 0.6), rng.range(-0.3, 0.3)],
                [rng.range(-0.3, 0.3), rng.range(-0.6, 0.6)],
            ];
            let b = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
            // (I − A) x = b.
            let m = [[1.0 - a[0][0], -a[0][1]], [-a[1][0], 1.0 - a[1][1]]];
            let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
            let x = [
                (m[1][1] * b[0] - m[0][1] * b[1]) / det,
                (m[0][0] * b[1] - m[1][0] * b[0]) / det,
            ];
            // Y ≈ (A − I)⁻¹, perturbed.
            let pert = rng.range(0.9, 1.1);
            let y = vec![
                vec![-m[1][1] / det * pert, m[0][1] / det],
                vec![m[1][0] / det, -m[0][0] / det * pert],
            ];
            (
                vec![
                    format!("{}*x1 + {}*x2 + {}", a[0][0], a[0][1], b[0]),
                    format!("{}*x1 + {}*x2 + {}", a[1][0], a[1][1], b[1]),
                ],
                x.to_vec(),
                y,
            )
        };
        // B̂ around the fixed point, offset by up to 1.3 half-widths (so some miss it); x* = the
        // box's midpoint.
        let centre: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let c = xt[i] + rng.range(-1.3, 1.3) * w[i];
                [c - w[i], c + w[i]]
            })
            .collect();
        let xs: Vec<f64> = centre.iter().map(|b| 0.5 * (b[0] + b[1])).collect();
        let names = ["x1", "x2"];
        let cert = skeleton(Spec {
            states: names[..n].to_vec(),
            inputs: vec![],
            dynamics,
            input_box: vec![],
            domain: vec![[-10.0, 10.0]; n],
            x_eq: xs.clone(),
            u_eq: vec![],
            p: (0..n)
                .map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
                .collect(),
            k: vec![],
            c1: 0.1,
            kappa: 0.5,
            c2: 0.1,
            delta_nu: 0.1,
            omega: (-1.0, -1.0, 0.1),
            network: common::abs_net(n, 0),
            centre: centre.clone(),
            fixed_point: FixedPoint::Krawczyk { y },
            local_radius: vec![1.0; n],
            local_method: LocalMethod::Margin,
            c1_region: vec![[-10.0, 10.0]; n],
            c2_region: vec![[-10.0, 10.0]; n],
        });
        let rep = check(&cert);
        if !verified(&rep, "fixed point: Krawczyk") {
            rej += 1;
            continue;
        }
        acc += 1;
        for i in 0..n {
            let tol = 1e-15 * (1.0 + xt[i].abs());
            assert!(
                centre[i][0] - tol <= xt[i] && xt[i] <= centre[i][1] + tol,
                "case {case}: Krawczyk accepted B̂ = {centre:?} without the fixed point {xt:?}"
            );
        }
        if one_d {
            // Exactly one sign change of F on a grid of B̂ (F is monotone here; the grid checks
            // the checker's box holds the crossing, not a neighbour's).
            let src = &cert.model.system.dynamics[0];
            let coef: Vec<f64> = src
                .split(['*', '+'])
                .filter_map(|t| t.trim().parse::<f64>().ok())
                .collect();
            let (a, b, s) = (coef[0], coef[1], coef[2]);
            let fx = |x: f64| a * x + b + s * x.sin() - x;
            let g = 1000;
            let signs: Vec<bool> = (0..=g)
                .map(|j| {
                    fx(centre[0][0] + (centre[0][1] - centre[0][0]) * j as f64 / g as f64) > 0.0
                })
                .collect();
            let changes = signs.windows(2).filter(|w| w[0] != w[1]).count();
            assert!(changes <= 1, "case {case}: {changes} sign changes");
        }
    }
    println!("Krawczyk: accepted {acc}, rejected {rej}");
    assert!(acc > 40 && rej > 40, "accepted {acc}, rejected {rej}");
}

/// A policy network `n → h → h → m` with random weights; `dead` of each hidden layer's neurons
/// get zero outgoing weights (as the residual of an untrained policy has), so the checker's
/// `Policy::new` drops them.
fn policy_spec(rng: &mut Rng, n: usize, m: usize, h: usize, dead: usize) -> MlpSpec {
    let layer = |fin: usize, fout: usize, rng: &mut Rng| LayerSpec {
        weights: (0..fout)
            .map(|_| (0..fin).map(|_| rng.range(-1.5, 1.5)).collect())
            .collect(),
        biases: (0..fout).map(|_| rng.range(-0.5, 0.5)).collect(),
    };
    let mut layers = vec![layer(n, h, rng), layer(h, h, rng), layer(h, m, rng)];
    for l in 1..3 {
        for row in &mut layers[l].weights {
            for v in row.iter_mut().skip(h - dead) {
                *v = 0.0;
            }
        }
    }
    MlpSpec { layers }
}

/// `spec` with the last `dead` neurons of each hidden layer removed outright.
fn without_last(spec: &MlpSpec, dead: usize) -> MlpSpec {
    let mut s = spec.clone();
    let h = s.layers[0].biases.len();
    for l in 0..2 {
        s.layers[l].weights.truncate(h - dead);
        s.layers[l].biases.truncate(h - dead);
    }
    for l in 1..3 {
        for row in &mut s.layers[l].weights {
            row.truncate(h - dead);
        }
    }
    s
}

#[test]
fn policy_enclosures_are_sound_and_dead_neurons_change_nothing() {
    use dosverify_check::policy::Policy;
    use dosverify_check::schema::PolicySpec;
    let mut rng = Rng(23);
    let (mut overlaps, mut same) = (0usize, 0usize);
    for &(n, m) in &[(4usize, 1usize), (3, 2), (6, 2)] {
        let xeq: Vec<f64> = (0..n).map(|_| rng.range(-0.2, 0.2)).collect();
        let ueq: Vec<f64> = (0..m).map(|_| rng.range(-0.5, 0.5)).collect();
        let ubox: Vec<I> = (0..m).map(|_| I { lo: -2.0, hi: 2.0 }).collect();
        for trial in 0..6 {
            let dead = [0, 3, 10][trial % 3];
            let net = policy_spec(&mut rng, n, m, 12, dead);
            let make = |network: MlpSpec| {
                let spec = PolicySpec {
                    network,
                    centre: "equilibrium".into(),
                };
                Policy::new(&spec, n, &xeq, &ueq, &ubox).expect("shapes fit")
            };
            let p = make(net.clone());
            let cut = make(without_last(&net, dead));
            for _ in 0..150 {
                let w = 0.5f64.powi((rng.next() * 6.0) as i32);
                let b: Vec<I> = (0..n)
                    .map(|_| {
                        let lo = rng.range(-1.0, 1.0 - w);
                        I { lo, hi: lo + w }
                    })
                    .collect();
                let (ub, jac) = p.jacobian(&b);
                // The network with its dead neurons and the one without them: the same
                // enclosures bit for bit.
                let (ub2, jac2) = cut.jacobian(&b);
                for (a, c) in ub.iter().chain(&jac).zip(ub2.iter().chain(&jac2)) {
                    assert!(a.lo.to_bits() == c.lo.to_bits() && a.hi.to_bits() == c.hi.to_bits());
                    same += 1;
                }
                // Two points of the box: `π(x) − π(y)` (enclosed at the points) must meet
                // `J·(x − y)`, and `π(x)` must meet `π(B)`; both hold for the exact values.
                let x: Vec<f64> = b.iter().map(|v| rng.range(v.lo, v.hi)).collect();
                let y: Vec<f64> = b.iter().map(|v| rng.range(v.lo, v.hi)).collect();
                let px = p.bound(&x.iter().map(|&v| I::point(v)).collect::<Vec<_>>());
                let py = p.bound(&y.iter().map(|&v| I::point(v)).collect::<Vec<_>>());
                for i in 0..m {
                    let mut lin = I::ZERO;
                    for k in 0..n {
                        lin = lin + jac[i * n + k] * (I::point(x[k]) - I::point(y[k]));
                    }
                    let diff = px[i] - py[i];
                    assert!(
                        diff.lo <= lin.hi && lin.lo <= diff.hi,
                        "π(x) − π(y) ∈ {diff:?} misses J·(x − y) ∈ {lin:?} on {b:?}"
                    );
                    assert!(px[i].lo <= ub[i].hi && ub[i].lo <= px[i].hi);
                    overlaps += 1;
                }
            }
        }
    }
    // Not vacuous: every sample counted.
    assert_eq!(overlaps, 6 * 150 * (1 + 2 + 2));
    assert_eq!(same, 6 * 150 * (1 + 4 + 2 + 6 + 2 + 12));
    eprintln!("{overlaps} sampled differences, {same} entries compared with the pruned network");
}
