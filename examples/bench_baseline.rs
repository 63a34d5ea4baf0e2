//! Benchmark of `dosverify baseline` (run with `cargo run --release --example bench_baseline`):
//! per system and design, the time of each stage, the certified levels and the partition sizes,
//! and for the default design (`auto`) the comparison of the candidates.

use dosverify::baseline::{self, BaselineSettings, Design};
use dosverify::system::System;

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    let only: Vec<String> = std::env::args().skip(1).collect();
    println!(
        "{:<16} {:<22} {:>7} {:>7} {:>7} {:>7} | {:>8} {:>8} {:>7} {:>7} | {:>7} {:>7}",
        "system",
        "design",
        "design",
        "c1",
        "c2",
        "total",
        "c1",
        "c2",
        "vol_c1",
        "vol_c2",
        "C1 lvs",
        "C2 lvs"
    );
    for name in ["paper_2d", "paper_3d", "pendulum", "chain_4d", "cartpole"] {
        if !only.is_empty() && !only.iter().any(|o| o == name) {
            continue;
        }
        let sys = System::load(std::path::Path::new(&format!(
            "{root}/examples/{name}.json"
        )))
        .expect("system");
        for design in [Design::Auto, Design::Sdp, Design::Lqr] {
            let mut s = BaselineSettings::from_system(&sys).expect("settings");
            s.design = design;
            match baseline::compute(&sys, &s) {
                Ok(r) => {
                    let p = &r.report;
                    let lv = |l: &baseline::LeafCounts| l.proved + l.excluded + l.local;
                    println!(
                        "{:<16} {:<22} {:>6.3}s {:>6.3}s {:>6.3}s {:>6.3}s | {:>8.5} {:>8.5} {:>7.4} {:>7.4} | {:>7} {:>7}",
                        name, format!("{} ({})", design.name(), p.design), p.seconds_design,
                        p.seconds_c1, p.seconds_c2, p.seconds_total, p.c1, p.c2,
                        p.volume_fraction_c1, p.volume_fraction_c2, lv(&p.c1_leaves),
                        lv(&p.c2_leaves)
                    );
                    if design == Design::Auto {
                        for c in &p.candidates {
                            println!(
                                "    {:<22} sampled {:>7} certified {:>7} c1 {:>9} c2 {:>9} {:.3}s {}",
                                c.name,
                                c.sampled_volume_fraction.map_or("-".into(), |v| format!("{v:.4}")),
                                c.certified_volume_fraction.map_or("-".into(), |v| format!("{v:.4}")),
                                c.c1.map_or("-".into(), |v| format!("{v:.4}")),
                                c.c2.map_or("-".into(), |v| format!("{v:.4}")),
                                c.seconds,
                                c.error.clone().unwrap_or_else(|| c.status.clone())
                            );
                        }
                    }
                }
                Err(e) => println!("{name:<16} {:<22} failed: {e}", design.name()),
            }
        }
    }
}
