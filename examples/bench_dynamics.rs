//! Benchmark: f64 dynamics throughput (state-steps per second per core) for the bundled systems,
//! single-point and batched (structure of arrays). Run: `cargo run --release --example bench_dynamics`.

use dosverify::system::{BatchScratch, System};
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

fn main() {
    for file in [
        "examples/paper_2d.json",
        "examples/paper_3d.json",
        "examples/pendulum.json",
    ] {
        let sys = System::load(Path::new(file)).expect("system");
        let (n, m) = (sys.n, sys.m);
        // Single point.
        let mut x = vec![0.1; n];
        let u = vec![0.01; m];
        let mut out = vec![0.0; n];
        let steps = 20_000_000u64;
        let t = Instant::now();
        for _ in 0..steps {
            sys.step(black_box(&x), &u, &mut out);
            x.copy_from_slice(&out);
            x[0] *= 0.5;
        }
        let single = steps as f64 / t.elapsed().as_secs_f64();
        // Batched.
        let len = 1024;
        let mut xs = vec![0.0; n * len];
        for (i, v) in xs.iter_mut().enumerate() {
            *v = ((i * 7919) % 1000) as f64 / 2000.0 - 0.25;
        }
        let us = vec![0.01; m * len];
        let mut outs = vec![0.0; n * len];
        let mut work = BatchScratch::default();
        let rounds = 100_000u64;
        let t = Instant::now();
        for _ in 0..rounds {
            sys.step_batch(black_box(&xs), &us, len, &mut work, &mut outs);
            std::mem::swap(&mut xs, &mut outs);
            for v in xs.iter_mut() {
                *v *= 0.5;
            }
        }
        let batched = (rounds * len as u64) as f64 / t.elapsed().as_secs_f64();
        black_box(&xs);
        println!(
            "{:<26} single: {:>7.1} M state-steps/s   batched({len}): {:>7.1} M state-steps/s  (1 core)",
            file,
            single / 1e6,
            batched / 1e6
        );
    }
}
