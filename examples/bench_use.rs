//! Timing and resolution study of the reference estimate and the controller on the bundled
//! examples: `cargo run --release --example bench_use`.

#[path = "../tests/use_support/mod.rs"]
mod use_support;

use dosverify::reference::{estimate, ReferenceSettings};
use dosverify::system::System;
use std::path::Path;

fn main() {
    // `bench_use write-cert FILE DEPTH`: write the synthetic test certificate (for figures).
    let args: Vec<String> = std::env::args().collect();
    if args.len() >= 3 && args[1] == "write-cert" {
        let depth = args.get(3).and_then(|d| d.parse().ok()).unwrap_or(10);
        let cert = if args.get(4).map(|s| s.as_str()) == Some("3d") {
            use_support::synthetic_certificate_3d(depth)
        } else {
            use_support::synthetic_certificate(depth)
        };
        std::fs::write(&args[2], serde_json::to_string(&cert).unwrap()).unwrap();
        return;
    }
    for (file, res) in [
        ("examples/paper_2d.json", vec![101, 201, 301, 601]),
        ("examples/paper_3d.json", vec![31, 61, 81]),
    ] {
        let sys = System::load(Path::new(file)).expect("system");
        for r in res {
            let t = std::time::Instant::now();
            let e = estimate(
                &sys,
                |x| x.iter().map(|v| v * v).sum::<f64>() <= 0.01,
                &ReferenceSettings {
                    cells_per_dim: Some(r),
                    ..Default::default()
                },
            )
            .unwrap();
            println!(
                "{file} cells {r}^{}: fraction {:.4}, max depth {}, {:.2}s",
                sys.n,
                e.volume_fraction,
                e.max_depth,
                t.elapsed().as_secs_f64()
            );
        }
    }
}
