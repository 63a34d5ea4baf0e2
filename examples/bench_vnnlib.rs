//! Benchmark of the `vnnlib` verifier on instances of the LSNC kind (`src/vnnlib/lsnc.rs`):
//! the 2-D quadrotor in closed loop with a clamped 6-8-2 ReLU controller and `V(x) = |R x|²`.
//! It builds the ONNX graph, picks `ρ` by sampling (a fraction `BENCH_RHO_FRACTION`, default
//! 0.5, of the smallest `V` at a sampled violation over `X`), writes the instances (sub-boxes of
//! half the width, the benchmark generator's rule) to `target/bench_vnnlib/`, verifies each
//! with a 100 s timeout, then the same instances with `ρ` raised past the sampled violation
//! level (which must never come back `unsat`).
//!
//! `cargo run --release --example bench_vnnlib [-- INSTANCES]` (default 4).
//!
//! `cargo run --release --example bench_vnnlib -- export CERT.json` instead exports the
//! certificate's obligations (`export-vnnlib`, groups of 16 leaves) and verifies every instance,
//! with the answers and times per condition.

use dosverify::onnx::read;
use dosverify::vnnlib::lsnc;
use dosverify::vnnlib::verify::{verify, Settings};
use rand::{Rng, SeedableRng};
use std::time::Duration;

fn exported(cert: &str) {
    let c: dosverify::schema::Certificate = dosverify::error::read_json(cert.as_ref()).unwrap();
    let dir = std::path::Path::new("target/bench_vnnlib/export");
    let t0 = std::time::Instant::now();
    let inst = dosverify::vnnlib::export::export(&c, cert, dir, 16, 60.0).unwrap();
    println!(
        "exported {} instances in {:.2} s",
        inst.len(),
        t0.elapsed().as_secs_f64()
    );
    let st = Settings::default();
    let mut rows: std::collections::BTreeMap<String, (usize, usize, usize, f64, f64)> =
        Default::default();
    for i in &inst {
        let (ans, stats) =
            dosverify::cli::vnnlib_answer(&dir.join(&i.onnx), &dir.join(&i.vnnlib), &st).unwrap();
        let r = rows.entry(i.condition.clone()).or_default();
        r.0 += 1;
        r.1 += i.leaves;
        r.2 += usize::from(ans.word() == "unsat");
        r.3 += stats.seconds;
        r.4 = r.4.max(stats.seconds);
    }
    println!("| condition | instances | leaves | unsat | total s | slowest s |");
    println!("|---|---|---|---|---|---|");
    for (k, (n, l, u, t, m)) in rows {
        println!("| {k} | {n} | {l} | {u} | {t:.2} | {m:.3} |");
    }
}

fn main() {
    if std::env::args().nth(1).as_deref() == Some("export") {
        return exported(&std::env::args().nth(2).expect("export CERT.json"));
    }
    let count: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let frac: f64 = std::env::var("BENCH_RHO_FRACTION")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.5);
    let dir = std::path::Path::new("target/bench_vnnlib");
    std::fs::create_dir_all(dir).unwrap();
    let s: f64 = std::env::var("BENCH_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.02);
    let design = lsnc::design([s; 6], s);
    let bytes = lsnc::onnx(&design);
    let onnx = dir.join("quadrotor2d.onnx");
    std::fs::write(&onnx, &bytes).unwrap();
    let imp = read::read(&onnx).unwrap();
    let g = &imp.graph;
    println!(
        "graph: {} scalar nodes, {} inputs, {} outputs",
        g.nodes.len(),
        g.n_inputs,
        g.outputs.len()
    );
    // The smallest V at a sampled violation over X.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut crit = f64::INFINITY;
    let mut at = vec![0.0; 6];
    let samples = 2_000_000;
    for _ in 0..samples {
        let x: Vec<f64> = lsnc::LIMITS
            .iter()
            .map(|&l| rng.gen_range(-l..=l))
            .collect();
        let y = g.outputs_f64(&x);
        let out = (0..6).any(|i| y[2 + i].abs() > lsnc::LIMITS[i] + lsnc::TOLERANCE);
        if (y[0] <= -lsnc::TOLERANCE || out) && y[1] < crit {
            crit = y[1];
            at = x;
        }
    }
    println!("sampled violation level: min V = {crit:.6e} over {samples} samples of X");
    let rho = frac * crit;
    let raised = 2.0 * crit;
    // The raised instances: half-width boxes around the sampled violation (so one exists).
    let around: (Vec<f64>, Vec<f64>) = {
        let lo: Vec<f64> = (0..6)
            .map(|i| (at[i] - lsnc::LIMITS[i] / 2.0).clamp(-lsnc::LIMITS[i], 0.0))
            .collect();
        let hi = (0..6).map(|i| lo[i] + lsnc::LIMITS[i]).collect();
        (lo, hi)
    };
    let st = Settings {
        timeout: Some(Duration::from_secs_f64(
            std::env::var("BENCH_TIMEOUT")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(100.0),
        )),
        progress: std::env::var("BENCH_PROGRESS").is_ok(),
        ..Default::default()
    };
    println!("| instance | ρ | answer | boxes | seconds |");
    println!("|---|---|---|---|---|");
    for (label, r) in [("true", rho), ("raised", raised)] {
        for k in 0..count {
            let (lo, hi) = if label == "true" {
                lsnc::sub_box(2024, k)
            } else {
                around.clone()
            };
            if label == "raised" && k > 0 {
                break;
            }
            let text = lsnc::property(&lo, &hi, r);
            let name = dir.join(format!("quadrotor2d_{label}_{k}.vnnlib"));
            std::fs::write(&name, &text).unwrap();
            let prop = dosverify::vnnlib::parse(&text, "bench", 6, 8).unwrap();
            let (ans, stats) = verify(g, &prop, &st);
            println!(
                "| {label} {k} | {r:.4e} | {} | {} | {:.2} |",
                ans.word(),
                stats.boxes,
                stats.seconds
            );
            if label == "raised" {
                assert_ne!(ans.word(), "unsat", "a property made false came back unsat");
            }
        }
    }
}
