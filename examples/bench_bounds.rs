//! Benchmark of the certifier's bounds on `ω` per box (`cargo run --release --example
//! bench_bounds [CERT.json ...]`, default the 2-D and 3-D goldens): for 1000 random boxes of
//! `X` per side length, the mean width of the enclosure of `ω` and the time per box, one thread,
//! for each bound the certifier can escalate to — IBP ∩ CROWN on IBP intermediate bounds (the
//! cheap bound every box gets), CROWN on CROWN-refined intermediate bounds, and CROWN with
//! optimized lower slopes α on the refined bounds (both ends) — and a sampled inner width as the
//! floor no sound bound can beat. Every enclosure is checked against the samples (a violation
//! aborts the benchmark).

use dosverify::certify::net::{linear_sup, Ibp, StateNet, ALPHA_STEPS};
use dosverify::interval::Interval;
use dosverify::schema::Certificate;
use dosverify::system::System;
use rand::{Rng, SeedableRng};
use std::time::Instant;

const BOXES: usize = 1000;
const SIDES: [f64; 3] = [0.5, 0.125, 0.03];

fn alpha_bounds(net: &StateNet, b: &[Interval], ibp: &Ibp) -> Interval {
    let up = {
        let a = net.optimize_alpha(b, &ibp.pre, 1.0, ALPHA_STEPS);
        let (c, k) = net.crown_linear_alpha(&ibp.pre, 1.0, &a);
        linear_sup(&c, k, b)
    };
    let lo = {
        let a = net.optimize_alpha(b, &ibp.pre, -1.0, ALPHA_STEPS);
        let (c, k) = net.crown_linear_alpha(&ibp.pre, -1.0, &a);
        -linear_sup(&c, k, b)
    };
    Interval::new(ibp.out.lo.max(lo), ibp.out.hi.min(up))
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    if args.is_empty() {
        args = vec![
            "certs/paper_2d.cert.json".into(),
            "certs/paper_3d.cert.json".into(),
        ];
    }
    println!("| network | box side | IBP ∩ CROWN | refined | refined + α | sampled | µs: cheap | refined | α |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for path in &args {
        let cert: Certificate =
            serde_json::from_str(&std::fs::read_to_string(path).expect("readable"))
                .expect("a certificate");
        let sys = System::from_spec(cert.model.system.clone(), path).expect("system");
        let net = StateNet::new(&cert.model.network, sys.n).expect("network");
        let name = std::path::Path::new(path)
            .file_name()
            .map_or(path.clone(), |f| f.to_string_lossy().into_owned());
        for side in SIDES {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(28);
            let boxes: Vec<Vec<Interval>> = (0..BOXES)
                .map(|_| {
                    sys.domain
                        .iter()
                        .map(|d| {
                            let w = side.min(d.width());
                            let lo = rng.gen_range(d.lo..=d.hi - w);
                            Interval::new(lo, lo + w)
                        })
                        .collect()
                })
                .collect();
            let mut width = [0.0f64; 4];
            let mut secs = [0.0f64; 3];
            for b in &boxes {
                let t = Instant::now();
                let ibp = net.ibp(b);
                let cheap = net.bounds_with(b, &ibp);
                secs[0] += t.elapsed().as_secs_f64();
                let t = Instant::now();
                let ibp = net.ibp(b);
                let r = net.refine(b, &ibp);
                let refined = net.bounds_with(b, &r).intersect(&cheap).unwrap_or(cheap);
                secs[1] += t.elapsed().as_secs_f64();
                let t = Instant::now();
                let ibp = net.ibp(b);
                let r = net.refine(b, &ibp);
                let alpha = alpha_bounds(&net, b, &r)
                    .intersect(&refined)
                    .unwrap_or(refined);
                secs[2] += t.elapsed().as_secs_f64();
                let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                for _ in 0..200 {
                    let x: Vec<f64> = b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
                    let v = net.eval(&x);
                    for e in [cheap, refined, alpha] {
                        assert!(e.contains(v), "ω({x:?}) = {v} outside {e:?}");
                    }
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
                for (w, e) in width.iter_mut().zip([cheap, refined, alpha]) {
                    *w += e.width();
                }
                width[3] += hi - lo;
            }
            let base = width[0];
            let us = |s: f64| s / BOXES as f64 * 1e6;
            println!(
                "| {name} | {side} | 1 ({:.4}) | {:.2} × | {:.2} × | {:.2} × | {:.1} | {:.1} | {:.1} |",
                base / BOXES as f64,
                width[1] / base,
                width[2] / base,
                width[3] / base,
                us(secs[0]),
                us(secs[1]),
                us(secs[2]),
            );
        }
    }
}
