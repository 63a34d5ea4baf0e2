//! Benchmark of `dosverify baseline` (run with `cargo run --release --example bench_baseline`):
//! per system and design, the time of each stage, the certified levels and the partition sizes.

use dosverify::baseline::{self, BaselineSettings, Design};
use dosverify::system::System;

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    println!(
        "{:<10} {:<4} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} | {:>8} {:>8} {:>8} {:>7} {:>7} | {:>7} {:>7}",
        "system", "des", "design", "local", "c1", "grid", "c2", "total", "c1", "c2", "c2_grid",
        "vol_c1", "vol_c2", "C1 lvs", "C2 lvs"
    );
    for name in ["paper_2d", "paper_3d"] {
        let sys = System::load(std::path::Path::new(&format!(
            "{root}/examples/{name}.json"
        )))
        .expect("system");
        for design in [Design::Sdp, Design::Lqr] {
            let mut s = BaselineSettings::from_system(&sys).expect("settings");
            s.design = design;
            match baseline::compute(&sys, &s) {
                Ok(r) => {
                    let p = &r.report;
                    let lv = |l: &baseline::LeafCounts| l.proved + l.excluded + l.local;
                    println!(
                        "{:<10} {:<4} {:>6.3}s {:>6.3}s {:>6.3}s {:>6.3}s {:>6.3}s {:>6.3}s | {:>8.5} {:>8.5} {:>8.5} {:>7.4} {:>7.4} | {:>7} {:>7}",
                        name, design.name(), p.seconds_design, p.seconds_local, p.seconds_c1,
                        p.seconds_grid, p.seconds_c2, p.seconds_total, p.c1, p.c2, p.c2_grid,
                        p.volume_fraction_c1, p.volume_fraction_c2, lv(&p.c1_leaves),
                        lv(&p.c2_leaves)
                    );
                }
                Err(e) => println!("{name:<10} {:<4} failed: {e}", design.name()),
            }
        }
    }
}
