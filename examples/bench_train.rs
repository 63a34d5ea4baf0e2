//! Benchmark of `dosverify train`: data-generation throughput (state-steps per second per core)
//! per input family, the accuracy comparison of the families against a large reference, and
//! end-to-end data + training times at the paper's settings.
//!
//! `cargo run --release --example bench_train -- [throughput|families|full] [system.json ...]`

use dosverify::data::{self, Alpha, DataSettings, InputFamily};
use dosverify::schema::AlphaSpec;
use dosverify::system::System;
use dosverify::train::{self, TrainSettings};
use std::path::Path;
use std::time::Instant;

const FAMILIES: [InputFamily; 3] = [
    InputFamily::Uniform,
    InputFamily::BangBang,
    InputFamily::Hybrid,
];

fn alpha_for(sys: &System, bl: &dosverify::schema::BaselineSpec) -> Alpha {
    // Same automatic scale as `train_model`.
    let unit = Alpha::new(
        &AlphaSpec {
            kind: "nu".into(),
            scale: 1.0,
        },
        bl,
        &sys.x_eq,
    )
    .unwrap();
    let scale = train::auto_alpha_scale(sys, &unit, train::ALPHA_AUTO_PEAK).unwrap();
    Alpha::new(
        &AlphaSpec {
            kind: "nu".into(),
            scale,
        },
        bl,
        &sys.x_eq,
    )
    .unwrap()
}

/// CPU time (user + system) of this process so far, from /proc (Linux; 0 elsewhere). On a
/// shared machine wall-clock figures mix in other load; CPU seconds do not.
fn cpu_seconds() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which is in parentheses and may contain spaces).
    let rest = &s[s.rfind(')').map_or(0, |i| i + 2)..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn throughput(sys: &System) {
    let bl = train::baseline_for_training(sys).unwrap();
    let alpha = alpha_for(sys, &bl);
    let pts = data::sample_domain(sys, 200, 1, 0);
    for fam in FAMILIES {
        let st = DataSettings {
            family: fam,
            ..DataSettings::default()
        };
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let t = Instant::now();
            let c = cpu_seconds();
            let w = pool.install(|| data::value_data(sys, &alpha, &bl, &pts, &st, 7, None));
            let dt = t.elapsed().as_secs_f64();
            let dc = cpu_seconds() - c;
            let steps = (pts.len() * st.n_traj * st.n_s) as f64;
            println!(
                "{:<10} {:<9} threads {threads}: {:7.1} M state-steps/s wall ({:6.1} per core), {:6.1} M per CPU-second  mean W {:.4}",
                sys.spec.name,
                fam.name(),
                steps / dt / 1e6,
                steps / dt / 1e6 / threads as f64,
                steps / dc.max(1e-9) / 1e6,
                w.iter().sum::<f64>() / w.len() as f64
            );
        }
    }
}

/// Each family's `W̃` at the default N_traj against a reference: per point and step, the minimum
/// over all families with 10× the trajectories. Every sampled state is reachable, so every
/// estimate is an upper bound of the exact `V_Ns`; the smallest one is the most accurate.
fn families(sys: &System, npts: usize, near: bool) {
    let bl = train::baseline_for_training(sys).unwrap();
    let alpha = alpha_for(sys, &bl);
    let mut pts = data::sample_domain(sys, npts, 2, 0);
    if near {
        // Points in x* + 0.1·(X − x*): where α = c·ν should make W̃ follow ν.
        for x in &mut pts {
            for (v, c) in x.iter_mut().zip(&sys.x_eq) {
                *v = c + 0.1 * (*v - c);
            }
        }
    }
    let base = DataSettings::default();
    use rayon::prelude::*;
    let prof = |fam: InputFamily, n_traj: usize, seed: u64| -> Vec<Vec<f64>> {
        let st = DataSettings {
            family: fam,
            n_traj,
            ..base.clone()
        };
        pts.par_iter()
            .enumerate()
            .map(|(i, x)| {
                data::min_alpha_profile(sys, &alpha, &bl, x, &st, &mut data::point_rng(seed, i))
            })
            .collect()
    };
    let big: Vec<Vec<Vec<f64>>> = FAMILIES
        .iter()
        .map(|&f| prof(f, 10 * base.n_traj, 100))
        .collect();
    let reference: Vec<f64> = (0..pts.len())
        .map(|i| {
            let p: Vec<f64> = (0..=base.n_s)
                .map(|k| big.iter().map(|b| b[i][k]).fold(f64::INFINITY, f64::min))
                .collect();
            data::value_from_profile(&p)
        })
        .collect();
    println!(
        "{}: {} points{}, reference = per-step min over all families at N_traj = {}",
        sys.spec.name,
        pts.len(),
        if near {
            " near x* (x* + 0.1(X - x*))"
        } else {
            " uniform in X"
        },
        10 * base.n_traj
    );
    println!("| family | N_traj | RMSE vs reference | mean bias | max error | mean W |");
    println!("|---|---|---|---|---|---|");
    for (fi, &fam) in FAMILIES.iter().enumerate() {
        for (label, profs) in [
            (base.n_traj, prof(fam, base.n_traj, 1)),
            (10 * base.n_traj, big[fi].clone()),
        ] {
            let w: Vec<f64> = profs.iter().map(|p| data::value_from_profile(p)).collect();
            let e: Vec<f64> = w.iter().zip(&reference).map(|(a, b)| a - b).collect();
            let rmse = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
            let bias = e.iter().sum::<f64>() / e.len() as f64;
            let mx = e.iter().map(|v| v.abs()).fold(0.0, f64::max);
            println!(
                "| {} | {label} | {rmse:.4} | {bias:+.4} | {mx:.4} | {:.4} |",
                fam.name(),
                w.iter().sum::<f64>() / w.len() as f64
            );
        }
    }
}

fn full(sys: &System) {
    let bl = train::baseline_for_training(sys).unwrap();
    let settings = TrainSettings::default();
    let t = Instant::now();
    let c = cpu_seconds();
    let model = train::train_model(sys, &bl, &settings, 0, true).unwrap();
    let cpu = cpu_seconds() - c;
    let tm = &model.training["times"];
    println!(
        "{}: paper settings: CPU {cpu:.1} s; wall: data {:.2} s ({:.1} M state-steps/s on {} threads), training {:.2} s, grid levels {:.2} s, total {:.2} s; held-out RMSE {:.4}, omega(x*) {:.4}, omega1 {:.4}, omega2 {:.4}",
        sys.spec.name,
        tm["data_s"].as_f64().unwrap(),
        tm["data_state_steps_per_s"].as_f64().unwrap() / 1e6,
        tm["threads"],
        tm["train_s"].as_f64().unwrap(),
        tm["grid_levels_s"].as_f64().unwrap(),
        t.elapsed().as_secs_f64(),
        model.training["holdout"]["rmse"].as_f64().unwrap(),
        model.training["omega_at_equilibrium"].as_f64().unwrap(),
        model.training["grid_levels"]["omega1"].as_f64().unwrap_or(f64::NAN),
        model.training["grid_levels"]["omega2"].as_f64().unwrap_or(f64::NAN),
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args.first().map(String::as_str).unwrap_or("throughput");
    let files: Vec<String> = if args.len() > 1 {
        args[1..].to_vec()
    } else {
        vec![
            "examples/paper_2d.json".into(),
            "examples/paper_3d.json".into(),
        ]
    };
    for f in &files {
        let sys = System::load(Path::new(f)).unwrap_or_else(|e| panic!("{e}"));
        match mode {
            "throughput" => throughput(&sys),
            "families" => {
                families(&sys, 300, false);
                families(&sys, 100, true);
            }
            "full" => full(&sys),
            m => panic!("unknown mode {m} (throughput | families | full)"),
        }
    }
}
