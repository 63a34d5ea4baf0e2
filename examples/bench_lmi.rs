//! Benchmark of the Clarabel gain-synthesis SDP (`cargo run --release --example bench_lmi`):
//! `baseline::lmi::solve_gain` on the 2-D and 3-D paper linearizations (one vertex, both
//! objectives) and on 16 and 64 vertices (entries of `[A B]` perturbed by about ±2%). Each case
//! is solved `REPS` times; the table shows Clarabel's iterations, the median and the minimum
//! wall time, the objective and the worst constraint margin at the returned point.

use dosverify::baseline::{lmi, BaselineSettings};
use dosverify::system::System;
use nalgebra::DMatrix;
use std::time::Instant;

const REPS: usize = 20;

type Vertex = (DMatrix<f64>, DMatrix<f64>);

/// `2^k` vertices: the first `k` entries `v` of `[A B]` (row-major) each moved by
/// `±0.02·max(|v|, 0.1)`.
fn vertices(a: &DMatrix<f64>, b: &DMatrix<f64>, k: usize) -> Vec<Vertex> {
    let (n, m) = (a.nrows(), b.ncols());
    let mut slots = Vec::new();
    for i in 0..n {
        for j in 0..n + m {
            if slots.len() < k {
                slots.push((i, j));
            }
        }
    }
    assert_eq!(slots.len(), k, "[A B] has fewer than {k} entries");
    (0..1usize << k)
        .map(|mask| {
            let (mut av, mut bv) = (a.clone(), b.clone());
            for (bit, &(i, j)) in slots.iter().enumerate() {
                let s = if mask >> bit & 1 == 1 { 0.02 } else { -0.02 };
                let e = if j < n {
                    &mut av[(i, j)]
                } else {
                    &mut bv[(i, j - n)]
                };
                *e += s * e.abs().max(0.1);
            }
            (av, bv)
        })
        .collect()
}

fn median_min(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0])
}

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    println!(
        "{:<10} {:>8} {:<9} {:<14} {:>5} {:>9} {:>9} {:>12} {:>10}",
        "system",
        "vertices",
        "objective",
        "status",
        "iters",
        "median",
        "min",
        "objective",
        "margin"
    );
    for name in ["paper_2d", "paper_3d"] {
        let sys = System::load(std::path::Path::new(&format!(
            "{root}/examples/{name}.json"
        )))
        .expect("system");
        let kappa = BaselineSettings::from_system(&sys)
            .expect("settings")
            .resolved(&sys)
            .kappa_design();
        let (a, b) = sys.linearization();
        let ubar: Vec<f64> = sys
            .u_eq
            .iter()
            .zip(&sys.input_box)
            .map(|(u, i)| (u - i.lo).min(i.hi - u))
            .collect();
        let rbox: Vec<f64> = sys
            .x_eq
            .iter()
            .zip(&sys.domain)
            .map(|(x, d)| (x - d.lo).min(d.hi - x))
            .collect();
        let cases: Vec<(Vec<Vertex>, lmi::Objective)> = vec![
            (vec![(a.clone(), b.clone())], lmi::Objective::LogDet),
            (vec![(a.clone(), b.clone())], lmi::Objective::ShapedBox),
            (vertices(&a, &b, 4), lmi::Objective::LogDet),
            (vertices(&a, &b, 6), lmi::Objective::LogDet),
        ];
        for (v, objective) in &cases {
            let p = lmi::GainProblem {
                vertices: v,
                kappa,
                ubar: &ubar,
                rbox: &rbox,
                objective: *objective,
            };
            let mut times = Vec::new();
            let mut last = None;
            for _ in 0..REPS {
                let t = Instant::now();
                let s = lmi::solve_gain(&p);
                times.push(t.elapsed().as_secs_f64() * 1e3);
                last = Some(s);
            }
            let s = last.expect("solved at least once");
            let worst = lmi::margins(&p, &s.q, &s.y)
                .iter()
                .map(|(_, m)| *m)
                .fold(f64::INFINITY, f64::min);
            let (med, min) = median_min(times);
            println!(
                "{:<10} {:>8} {:<9} {:<14} {:>5} {:>7.3}ms {:>7.3}ms {:>12.8} {:>10.2e}",
                name,
                v.len(),
                format!("{objective:?}"),
                s.status.to_string(),
                s.iterations,
                med,
                min,
                s.objective,
                worst
            );
        }
    }
}
