//! Benchmark of the extension C5 alone (`cargo run --release --example bench_extension --
//! CERT.json [base] [refine]`): reads a certificate (its model and proved levels), runs the
//! extension from its `D` and prints the layers, the certified volume and the time.

use dosverify::certify::extension::ExtensionProblem;
use dosverify::certify::net::StateNet;
use dosverify::quadratic::Quadratic;
use dosverify::schema::Certificate;
use dosverify::system::System;

/// A setting from the environment (for trade-off runs), else the certifier's default.
fn env_or(name: &str, default: usize) -> usize {
    std::env::var(name).map_or(default, |v| v.parse().expect("a number"))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .expect("usage: bench_extension CERT.json [base] [refine]");
    let cert: Certificate = serde_json::from_str(&std::fs::read_to_string(path).expect("readable"))
        .expect("a certificate");
    let sys = System::from_spec(cert.model.system.clone(), path).expect("system");
    let th = &cert.theorem;
    let nu = Quadratic::at_point(&th.p, &th.x_eq);
    let net = StateNet::new(&cert.model.network, sys.n).expect("network");
    let base = args.get(1).map_or(
        match sys.n {
            2 => 6,
            3 => 5,
            _ => 4,
        },
        |s| s.parse().expect("base"),
    );
    let refine = args.get(2).map_or(4, |s| s.parse().expect("refine"));
    // Optional: the depths of the earlier stages, comma-separated ("3" or "2,3").
    let stages: Vec<usize> = args.get(3).map_or(Vec::new(), |s| {
        s.split(',')
            .map(|v| v.parse().expect("stage depth"))
            .collect()
    });
    let prob = ExtensionProblem {
        sys: &sys,
        nu: &nu,
        net: &net,
        c2: th.c2,
        omega2: th.omega2,
        omega_empty: false,
        candidates: dosverify::grid::input_grid(&sys.input_box, env_or("BENCH_U_GRID", 11)),
        window: dosverify::certify::window::Window::full(sys.n, base),
        refine,
        stages,
        max_layers: env_or("BENCH_LAYERS", 2000),
        tries: env_or("BENCH_TRIES", 4),
        hold: env_or(
            "BENCH_HOLD",
            dosverify::settings::default_extension_hold(sys.n),
        ),
        policy: None,
        policy_hold: 1,
        time_limit: None,
        max_nodes: dosverify::settings::leaf_budget(None, sys.n),
    };
    let t = std::time::Instant::now();
    let r = prob.run(None);
    let vol_x: f64 = sys.domain.iter().map(|d| d.hi - d.lo).product();
    println!(
        "n = {} base {base} refine {refine}: {} layers, {} leaves, D+ >= {:.4} of X (reach {:.4}), {:.2} s ({})",
        sys.n,
        r.layers,
        r.leaves,
        r.volume / vol_x,
        r.summary.reach_volume_fraction,
        t.elapsed().as_secs_f64(),
        r.summary.stop
    );
}
