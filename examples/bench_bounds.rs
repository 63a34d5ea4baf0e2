//! Benchmark of the certifier's bounds on `ω` per box (`cargo run --release --example
//! bench_bounds [CERT.json ...]`, default the 2-D and 3-D goldens): for 1000 random boxes of
//! `X` per side length, the mean width of the enclosure of `ω` and the time per box, one thread,
//! for each bound the certifier can escalate to — IBP ∩ CROWN on IBP intermediate bounds (the
//! cheap bound every box gets), CROWN on CROWN-refined intermediate bounds, and CROWN with
//! optimized lower slopes α on the refined bounds (both ends) — and a sampled inner width as the
//! floor no sound bound can beat. Every enclosure is checked against the samples (a violation
//! aborts the benchmark).
//!
//! Then C4's one-step bound `sup ω(f(x, u)) − ω(x)` on 200 random boxes per side whose centre
//! lies in the certificate's band `[ω1, ω2]`, with the three best grid inputs at the centre: how
//! many boxes each bound proves (`≤ −δω`) — the composed CROWN bound on refined intermediate
//! bounds, the same with slopes optimized for it, the difference bound — and how many a sampled
//! constant witness could prove at all (500 samples: no sound bound can beat it). Every bound is
//! checked against the samples.

use dosverify::certify::net::{
    crown_step_sup_alpha, difference_sup, linear_sup, step_bound_with, BoxSide, Ibp, StateNet,
    ALPHA_STEPS,
};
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
    println!();
    println!("| model | box side (of X) | band boxes | composed (refined) | + optimized slopes | difference | any | sampled constant witness | µs per bound: composed / slopes / difference |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for path in &args {
        step_table(path);
    }
}

/// C4's step bounds on random band boxes of one certificate (see the module comment).
fn step_table(path: &str) {
    let text = std::fs::read_to_string(path).expect("readable");
    let cert: Certificate = serde_json::from_str(&text).expect("a certificate");
    let sys = System::from_spec(cert.model.system.clone(), path).expect("system");
    let net = StateNet::new(&cert.model.network, sys.n).expect("network");
    let th = &cert.theorem;
    let target = -th.delta_omega;
    let grid = dosverify::grid::input_grid(&sys.input_box, 11);
    let name = std::path::Path::new(path)
        .file_name()
        .map_or(path.to_string(), |f| f.to_string_lossy().into_owned());
    for div in [8.0, 16.0, 32.0, 64.0] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(25);
        let (mut boxes, mut tries) = (0usize, 0usize);
        let mut proved = [0usize; 5];
        let mut secs = [0.0f64; 3];
        while boxes < 200 && tries < 200_000 {
            tries += 1;
            let b: Vec<Interval> = sys
                .domain
                .iter()
                .map(|d| {
                    let w = d.width() / div;
                    let lo = rng.gen_range(d.lo..=d.hi - w);
                    Interval::new(lo, lo + w)
                })
                .collect();
            let c: Vec<f64> = b.iter().map(|i| i.mid()).collect();
            let wc = net.eval(&c);
            if wc < th.omega1 || wc > th.omega2 {
                continue;
            }
            boxes += 1;
            let mut y = vec![0.0; sys.n];
            let mut ranked: Vec<(f64, usize)> = grid
                .iter()
                .enumerate()
                .filter_map(|(k, u)| {
                    sys.step(&c, u, &mut y);
                    sys.in_domain(&y).then(|| (net.eval(&y) - wc, k))
                })
                .collect();
            ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let pts: Vec<Vec<f64>> = (0..500)
                .map(|_| b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect())
                .collect();
            let mut best = [f64::INFINITY; 3];
            let mut feasible = false;
            for &(_, k) in ranked.iter().take(3) {
                let u = &grid[k];
                let ui: Vec<Interval> = u.iter().map(|&v| Interval::point(v)).collect();
                let (fx, jx, _) = sys.jacobian_interval(&b, &ui);
                let ci: Vec<Interval> = c.iter().map(|&v| Interval::point(v)).collect();
                let mut fc = vec![Interval::ZERO; sys.n];
                sys.step_interval(&ci, &ui, &mut fc);
                let t = Instant::now();
                let sb = step_bound_with(&net, &sys, &b, &BoxSide::refined(&net, &b), u);
                secs[0] += t.elapsed().as_secs_f64();
                let (rx, ry) = (net.refine(&b, &net.ibp(&b)), net.refine(&fx, &net.ibp(&fx)));
                let t = Instant::now();
                let (sa, _, _) =
                    crown_step_sup_alpha(&net, &b, &rx, &ry, &fx, &jx, &fc, ALPHA_STEPS);
                secs[1] += t.elapsed().as_secs_f64();
                let t = Instant::now();
                let sd = difference_sup(&net, &b, &rx, &ry, &jx, &fc);
                secs[2] += t.elapsed().as_secs_f64();
                let mut all = true;
                for x in &pts {
                    // An enclosure of the exact change: the bounds are checked without tolerance.
                    let xi: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
                    let mut yi = vec![Interval::ZERO; sys.n];
                    sys.step_interval(&xi, &ui, &mut yi);
                    let h = net.bounds(&yi) - net.bounds(&xi);
                    for v in [sb.sup, sa, sd] {
                        assert!(h.lo <= v, "h ∈ {h:?} at {x:?} above the bound {v}");
                    }
                    sys.step(x, u, &mut y);
                    all &= sys.in_domain(&y) && h.hi <= target;
                }
                feasible |= all;
                for (bst, v) in best.iter_mut().zip([sb.sup, sa, sd]) {
                    *bst = bst.min(v);
                }
            }
            for (p, v) in proved.iter_mut().zip(best) {
                *p += usize::from(v <= target);
            }
            proved[3] += usize::from(best.iter().any(|&v| v <= target));
            proved[4] += usize::from(feasible);
        }
        let us = |s: f64| s / (3 * boxes.max(1)) as f64 * 1e6;
        println!(
            "| {name} | 1/{div} | {boxes} | {} | {} | {} | {} | {} | {:.0} / {:.0} / {:.0} |",
            proved[0],
            proved[1],
            proved[2],
            proved[3],
            proved[4],
            us(secs[0]),
            us(secs[1]),
            us(secs[2])
        );
    }
}
