//! Benchmark of `dosverify diff` (`cargo run --release --example bench_diff -- OLD.json
//! NEW.json [--check]`): times reading both certificates, the comparison with its region
//! overlay (the part that scales with the trees), the text report, and with `--check` the
//! checker on NEW (what `diff` runs unless `--checked`). Make two large certificates first, e.g.
//! the bundled 3-D model and a variant with a lower ω2:
//!
//! ```sh
//! dosverify certify certs/paper_3d.model.json -o a.json --quiet
//! # the same model with "omega2": 0.45 added to system.certification:
//! dosverify certify low.model.json -o b.json --quiet
//! cargo run --release --example bench_diff -- a.json b.json --check
//! ```

use dosverify::diff;
use dosverify::partition::PartitionIndex;
use std::path::Path;
use std::time::Instant;

fn leaves(p: &PartitionIndex) -> usize {
    let mut k = 0;
    p.for_each_leaf(|_, _, _| k += 1);
    k
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let files: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    if files.len() != 2 {
        eprintln!("usage: bench_diff OLD.json NEW.json [--check]");
        std::process::exit(2);
    }
    let check = args.iter().any(|a| a == "--check");
    let t = Instant::now();
    let old = diff::load(Path::new(files[0]), "OLD").unwrap_or_else(|e| panic!("{e}"));
    let t_old = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let new = diff::load(Path::new(files[1]), "NEW").unwrap_or_else(|e| panic!("{e}"));
    let t_new = t.elapsed().as_secs_f64();
    for s in [&old, &new] {
        let c = &s.cert.conditions;
        println!(
            "{}: {} states, leaves C4 {} C5 {}",
            s.file,
            s.cert.model.system.states.len(),
            leaves(&c.c4),
            c.c5.as_ref().map_or(0, leaves)
        );
    }
    let t_check = check.then(|| {
        let t = Instant::now();
        let rep =
            dosverify_check::check_file(Path::new(files[1])).unwrap_or_else(|e| panic!("{e}"));
        println!(
            "checker on NEW: {}",
            if rep.accepted { "ACCEPTED" } else { "REJECTED" }
        );
        t.elapsed().as_secs_f64()
    });
    let t = Instant::now();
    let cmp = diff::compare(&old, &new, 8, false).unwrap_or_else(|e| panic!("{e}"));
    let t_cmp = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let text = diff::render::text(&cmp);
    let md = diff::render::markdown(&cmp);
    let t_render = t.elapsed().as_secs_f64();
    if let Some(r) = &cmp.regions {
        println!(
            "overlay: {} cells in {:.3} s; lost {:.4}% of X in {} boxes, gained {:.4}% in {} boxes",
            r.cells,
            r.seconds,
            100.0 * r.lost.volume_fraction,
            r.lost.count,
            100.0 * r.gained.volume_fraction,
            r.gained.count
        );
    }
    println!(
        "report: {} lines of text, {} of Markdown",
        text.lines().count(),
        md.lines().count()
    );
    println!(
        "seconds: read OLD {t_old:.2}, read NEW {t_new:.2}, compare {t_cmp:.2} (overlay {:.2}), \
         render {t_render:.3}{}",
        cmp.regions.as_ref().map_or(0.0, |r| r.seconds),
        t_check.map_or(String::new(), |c| format!(", checker on NEW {c:.2}"))
    );
}
