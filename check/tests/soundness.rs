//! Sampling soundness tests: for random boxes and points inside them, every enclosure the checker
//! computes must contain (or, for two independent enclosures of the same real, overlap) the value
//! at the point. Basic operations are tested exactly with error-free transformations.
#![allow(clippy::needless_range_loop)]

use dosverify_check::eval::{eval, Dynamics, FixedUImage};
use dosverify_check::expr::parse;
use dosverify_check::interval::I;
use dosverify_check::net::{h4_crown, h4_mean_value, H4Scratch, Net};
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
        let mut img = FixedUImage::new(2);
        d.image_fixed_u(&b, &u, &mut img);
        let mut s = H4Scratch::new(&net);
        net.ibp(&b, &mut s.bb);
        net.ibp(&img.z, &mut s.bz);
        let mv = h4_mean_value(&net, &mut s, &b, &img);
        let cr = h4_crown(&net, &mut s, &b, &img);
        net.refine(&mut s.bb);
        net.refine(&mut s.bz);
        let mv2 = h4_mean_value(&net, &mut s, &b, &img);
        let cr2 = h4_crown(&net, &mut s, &b, &img);
        let mut bp = net.new_bounds();
        for _ in 0..80 {
            let x = sample(&mut rng, &b);
            let vars = [I::point(x[0]), I::point(x[1]), I::point(u[0])];
            let fx: Vec<I> = d.exprs.iter().map(|e| eval(e, &vars)).collect();
            let wf = net.ibp(&fx, &mut bp);
            let wx = net.eval_point(&x, &mut bp);
            let h = wf - wx;
            for ub in [mv, cr, mv2, cr2] {
                prop_assert!(h.lo <= ub, "h4 at {:?} ⊆ {:?} above bound {}", x, h, ub);
            }
        }
    }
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
