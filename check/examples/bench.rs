//! Per-leaf cost of the checker's bounds on the paper systems' sizes (2-D, 20-20 network; 3-D,
//! 30-30 network): `cargo run --release -p dosverify-check --example bench`.
//! Measures IBP, CROWN-tightened ω bounds and the full h4 pipeline (natural, mean-value, CROWN,
//! refined) on random small boxes; the full pipeline is the worst case of a C4 `proved` leaf.
#![allow(clippy::needless_range_loop)]

use dosverify_check::eval::{Dynamics, FixedUImage};
use dosverify_check::expr::parse;
use dosverify_check::interval::I;
use dosverify_check::net::{h4_crown, h4_mean_value, H4Scratch, Net};
use dosverify_check::schema::{LayerSpec, MlpSpec};
use std::collections::BTreeMap;
use std::time::Instant;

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

fn main() {
    let cases: [(&str, usize, Vec<&str>, usize); 2] = [
        (
            "paper-2d",
            2,
            vec!["x1 + 0.1*x2", "x2 + 0.1*(x1 + x1^3 + x2 + u)"],
            20,
        ),
        (
            "paper-3d",
            3,
            vec![
                "x1 + 0.1*x2",
                "x2 + 0.1*x3",
                "x3 + 0.1*(x1 + x1^3 - x2 + u)",
            ],
            30,
        ),
    ];
    for (name, n, src, h) in cases {
        let mut rng = Rng(1);
        let names: Vec<String> = (1..=n)
            .map(|i| format!("x{i}"))
            .chain(["u".into()])
            .collect();
        let exprs = src
            .iter()
            .map(|s| parse(s, &names, &BTreeMap::new()).unwrap())
            .collect();
        let d = Dynamics { n, m: 1, exprs };
        let mut layers = Vec::new();
        let mut nin = 2 * n;
        for w in [h, h, 1] {
            let s = (1.0 / nin as f64).sqrt();
            layers.push(LayerSpec {
                weights: (0..w)
                    .map(|_| (0..nin).map(|_| rng.range(-s, s)).collect())
                    .collect(),
                biases: (0..w).map(|_| rng.range(-0.1, 0.1)).collect(),
            });
            nin = w;
        }
        let net = Net::from_spec(&MlpSpec { layers }, n).unwrap();
        let boxes: Vec<Vec<I>> = (0..20000)
            .map(|_| {
                (0..n)
                    .map(|_| {
                        let c = rng.range(-0.9, 0.9);
                        let r = 2f64.powi(-(5 + (rng.next() * 4.0) as i32));
                        I::new(c - r, c + r)
                    })
                    .collect()
            })
            .collect();
        let mut s = H4Scratch::new(&net);
        let mut img = FixedUImage::new(n);
        let t = Instant::now();
        let mut acc = 0.0;
        for b in &boxes {
            acc += net.ibp(b, &mut s.bb).lo;
        }
        let t_ibp = t.elapsed().as_secs_f64() / boxes.len() as f64;
        let t = Instant::now();
        for b in &boxes {
            net.ibp(b, &mut s.bb);
            acc += net.tighten_full(&mut s.bb).lo;
        }
        let t_crown = t.elapsed().as_secs_f64() / boxes.len() as f64;
        let t = Instant::now();
        for b in &boxes {
            d.image_fixed_u(b, &[0.1], &mut img);
            net.ibp(b, &mut s.bb);
            net.ibp(&img.z, &mut s.bz);
            acc += h4_mean_value(&net, &mut s, b, &img) + h4_crown(&net, &mut s, b, &img);
            net.refine(&mut s.bb);
            net.refine(&mut s.bz);
            acc += h4_mean_value(&net, &mut s, b, &img) + h4_crown(&net, &mut s, b, &img);
            net.tighten_out(&mut s.bb);
            net.tighten_out(&mut s.bz);
        }
        let t_h4 = t.elapsed().as_secs_f64() / boxes.len() as f64;
        println!(
            "{name} ({n}-D, {h}-{h} net): per leaf IBP {:.2} µs, ω by refined CROWN {:.2} µs, full h4 pipeline {:.2} µs; 1e5 worst-case leaves ≈ {:.1} s on one core  [{acc:.1}]",
            t_ibp * 1e6,
            t_crown * 1e6,
            t_h4 * 1e6,
            t_h4 * 1e5
        );
    }
}
