//! End-to-end tests of the quadratic baseline: levels on the paper's 2-D system, independent
//! re-checks of every leaf against sampled points, a planted system where large levels must
//! fail, determinism, and bad inputs.

use dosverify::baseline::{self, BaselineSettings, Design};
use dosverify::bnb::Budget;
use dosverify::certify::quadratic as levels;
use dosverify::interval::Interval;
use dosverify::linalg;
use dosverify::partition::for_each_leaf;
use dosverify::quadratic::Quadratic;
use dosverify::schema::SystemSpec;
use dosverify::system::System;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn load(name: &str) -> System {
    System::load(std::path::Path::new(&format!(
        "{}/examples/{name}",
        env!("CARGO_MANIFEST_DIR")
    )))
    .unwrap()
}

fn spec_with(name: &str, edit: impl FnOnce(&mut SystemSpec)) -> System {
    let sys = load(name);
    let mut spec = sys.spec.clone();
    edit(&mut spec);
    System::from_spec(spec, "planted.json").unwrap()
}

/// Sample points of every leaf and check the leaf's claim pointwise (f64 with a tolerance far
/// below the margins): a wrong "proved" leaf would show up here.
fn sample_check(sys: &System, res: &baseline::BaselineResult, per_leaf: usize, seed: u64) {
    let p = &res.spec.p;
    let k = &res.spec.k;
    let x_eq = &sys.x_eq;
    let n = sys.n;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut fx = vec![0.0; n];
    let kappa = res.spec.kappa;
    let c1 = res.spec.c1;
    let r = &res.proof.c1_proof.local_radius;
    let mut leaves = 0;
    let mut in_e1 = 0;
    // The claim of C1 holds on E_c1: inputs of the linear feedback in U (the ellipsoidal bound)
    // and the contraction, whatever the leaf kind that covers the point.
    let mut check_c1 = |x: &[f64], v: f64| {
        if v > c1 {
            return;
        }
        in_e1 += 1;
        let u: Vec<f64> = (0..sys.m)
            .map(|i| sys.u_eq[i] + (0..n).map(|j| k[i][j] * (x[j] - x_eq[j])).sum::<f64>())
            .collect();
        for (ui, bi) in u.iter().zip(&sys.input_box) {
            assert!(
                bi.lo - 1e-12 <= *ui && *ui <= bi.hi + 1e-12,
                "u = {ui} not in U at {x:?}"
            );
        }
        sys.step(x, &u, &mut fx);
        let h = Quadratic::at_point(p, x_eq).eval(&fx) - (1.0 - kappa) * v;
        assert!(h <= 1e-12, "C1 violated: h1 = {h} at {x:?}");
    };
    for_each_leaf(&res.proof.c1_proof.partition, |b, leaf| {
        leaves += 1;
        for _ in 0..per_leaf.max(400) {
            let x: Vec<f64> = b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
            let v = Quadratic::at_point(p, x_eq).eval(&x);
            match leaf.t.name() {
                "excluded" => assert!(v > c1 * (1.0 - 1e-9), "excluded leaf has nu {v} <= c1"),
                "local" => {
                    for j in 0..n {
                        assert!((x[j] - x_eq[j]).abs() <= r[j] * (1.0 + 1e-12));
                    }
                    check_c1(&x, v);
                }
                "proved" => check_c1(&x, v),
                t => panic!("unexpected C1 leaf kind {t}"),
            }
        }
    })
    .unwrap();
    assert!(leaves >= 1);
    assert!(
        in_e1 >= 32,
        "only {in_e1} sampled points of E_c1 were checked"
    );
    let (c2, dnu) = (res.spec.c2, res.spec.delta_nu);
    for_each_leaf(&res.proof.c2_proof, |b, leaf| {
        for _ in 0..per_leaf {
            let x: Vec<f64> = b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
            let v = Quadratic::at_point(p, x_eq).eval(&x);
            match leaf.t.name() {
                "excluded" => assert!(v > c2 * (1.0 - 1e-9) || v < c1 * (1.0 + 1e-9)),
                "proved" => {
                    let u = leaf.u.as_ref().expect("C2 proved leaf has a witness");
                    for (ui, bi) in u.iter().zip(&sys.input_box) {
                        assert!(bi.contains(*ui));
                    }
                    sys.step(&x, u, &mut fx);
                    assert!(sys.in_domain(&fx), "f(x,u) leaves X at {x:?}");
                    let d = Quadratic::at_point(p, x_eq).eval(&fx) - v;
                    assert!(d <= -dnu + 1e-12, "C2 decrease {d} > -delta_nu at {x:?}");
                }
                t => panic!("unexpected C2 leaf kind {t}"),
            }
        }
    })
    .unwrap();
    // Regions: inside X, containing bbox(E_c) computed independently in f64.
    let pm = nalgebra::DMatrix::from_fn(n, n, |i, j| p[i][j]);
    let pinv = pm.try_inverse().unwrap();
    for (part, c) in [
        (&res.proof.c1_proof.partition, c1),
        (&res.proof.c2_proof, c2),
    ] {
        for j in 0..n {
            let rad = (c * pinv[(j, j)]).sqrt();
            let [lo, hi] = part.region[j];
            assert!(lo <= x_eq[j] - rad && x_eq[j] + rad <= hi);
            assert!(sys.domain[j].lo <= lo && hi <= sys.domain[j].hi);
        }
    }
}

#[test]
fn paper_2d_levels_are_certified_and_close_to_the_grid() {
    let sys = load("paper_2d.json");
    let s = BaselineSettings::default();
    let res = baseline::compute(&sys, &s).unwrap();
    let r = &res.report;
    assert!(res.spec.c1 > 0.0);
    assert!(res.spec.c2 >= res.spec.c1);
    assert!(linalg::is_spd(&res.spec.p));
    // Certified c2 within a few percent of the paper's non-formal grid value.
    let grid = r.c2_grid.min(r.c_domain_cap);
    assert!(
        res.spec.c2 >= 0.95 * grid,
        "c2 {} vs grid {grid}",
        res.spec.c2
    );
    assert!(res.spec.c2 <= r.c_domain_cap);
    assert_eq!(r.c1_leaves.unknown + r.c1_leaves.refuted, 0);
    assert_eq!(r.c2_leaves.unknown + r.c2_leaves.refuted, 0);
    assert!(
        r.c1_leaves.local > 0,
        "no local leaves: the hole around x* is not covered"
    );
    sample_check(&sys, &res, 4, 7);
}

#[test]
fn lqr_design_also_certifies() {
    let sys = load("paper_2d.json");
    let s = BaselineSettings {
        design: Design::Lqr,
        lqr_r: 10.0,
        ..BaselineSettings::default()
    };
    let res = baseline::compute(&sys, &s).unwrap();
    assert_eq!(res.spec.design, "lqr");
    assert!(res.spec.c1 > 0.0 && res.spec.c2 >= res.spec.c1);
    sample_check(&sys, &res, 2, 8);
}

#[test]
fn prove_for_is_deterministic_across_thread_counts() {
    let sys = load("paper_2d.json");
    let s = BaselineSettings::default();
    let a = baseline::compute(&sys, &s).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(|| baseline::prove_for(&sys, &a.spec.p, &a.spec.k, &s).unwrap());
    assert_eq!(
        (a.spec.c1, a.spec.c2, a.spec.delta_nu),
        (b.spec.c1, b.spec.c2, b.spec.delta_nu)
    );
    assert_eq!(a.proof.c1_proof, b.proof.c1_proof);
    assert_eq!(a.proof.c2_proof, b.proof.c2_proof);
}

#[test]
fn planted_small_input_bound_proves_less_and_large_levels_fail() {
    let normal = baseline::compute(&load("paper_2d.json"), &BaselineSettings::default()).unwrap();
    // Same dynamics with a tenfold smaller input bound: far less can be stabilized.
    let sys = spec_with("paper_2d.json", |s| s.input_box = vec![[-0.05, 0.05]]);
    let s = BaselineSettings::default();
    let res = baseline::compute(&sys, &s).unwrap();
    assert!(res.spec.c1 > 0.0 && res.spec.c2 >= res.spec.c1);
    sample_check(&sys, &res, 4, 9);
    let vol = |r: &baseline::BaselineResult| {
        Quadratic::at_point(&r.spec.p, &sys.x_eq).volume_fraction(r.spec.c2, &sys.domain)
    };
    assert!(
        vol(&res) < 0.5 * vol(&normal),
        "planted {} vs normal {}",
        vol(&res),
        vol(&normal)
    );
    // Asking C2 for a level far above what the grid allows must not be claimed.
    let q = levels::Quad::new(&sys, &res.spec.p, &res.spec.k);
    let too_big = (res.report.c2_grid * 1.3).min(res.report.c_domain_cap);
    if too_big > res.report.c2_grid * 1.05 {
        let prm = levels::C2Params {
            c1: res.spec.c1,
            delta_nu: res.spec.delta_nu,
            witness_grid: s.witness_grid,
            dense_grid: s.dense_grid,
        };
        let budget = Budget {
            max_depth: 24,
            ..Budget::default()
        };
        let (_, out) = levels::run_c2(&q, too_big, &prm, &budget).unwrap();
        assert!(
            !out.complete(),
            "C2 claimed at level {too_big} above the grid value"
        );
    }
    // And C1 far above the sampled violation level must not be claimed either.
    let cap = res.report.c_domain_cap.min(res.report.c_input_cap);
    let sampled = levels::sampled_c1(&q, s.kappa(), cap, 201);
    // (Above the input cap C1 is not even attempted: the ellipsoidal input bound fails.)
    let c = sampled * 1.5;
    if sampled >= cap {
        assert!(
            !levels::input_bound_ok(&q, cap * 1.01),
            "inputs leave U above the cap"
        );
    } else if let Some((_, out)) = levels::run_c1(
        &q,
        c,
        s.kappa(),
        &res.proof.c1_proof.local_radius,
        &Budget {
            max_depth: 20,
            ..Budget::default()
        },
    ) {
        assert!(!out.complete(), "C1 claimed at level {c}");
    }
}

#[test]
fn bad_inputs_give_clear_errors() {
    // Unstabilizable: the input does not reach the unstable mode.
    let sys = spec_with("paper_2d.json", |s| {
        s.dynamics = vec!["1.2*x1".into(), "0.5*x2 + 0.1*u".into()];
    });
    let e = baseline::compute(&sys, &BaselineSettings::default()).unwrap_err();
    assert_eq!(e.exit_code(), 1);
    assert!(e.to_string().contains("not stabilizable"), "{e}");
    // Equilibrium input on the border of U.
    let sys = spec_with("paper_2d.json", |s| s.input_box = vec![[0.0, 0.5]]);
    let e = baseline::compute(&sys, &BaselineSettings::default()).unwrap_err();
    assert!(e.to_string().contains("border of U"), "{e}");
    // Settings: unknown field and out-of-range value name the field, exit code 2.
    let mut spec = load("paper_2d.json").spec;
    spec.baseline = Some(serde_json::json!({"kapa": 0.1}));
    let e = BaselineSettings::from_spec(&spec, "s.json").unwrap_err();
    assert_eq!(e.field, "baseline.kapa");
    spec.baseline = Some(serde_json::json!({"kappa": 1.5}));
    let e = BaselineSettings::from_spec(&spec, "s.json").unwrap_err();
    assert_eq!(e.field, "baseline.kappa");
    spec.baseline = Some(serde_json::json!({"design": "lqr", "delta_nu": -1.0}));
    let e = BaselineSettings::from_spec(&spec, "s.json").unwrap_err();
    assert_eq!(e.field, "baseline.delta_nu");
    spec.baseline = Some(serde_json::json!({"design": "lqr", "lqr_r": 5.0}));
    let s = BaselineSettings::from_spec(&spec, "s.json").unwrap();
    assert_eq!(s.design, Design::Lqr);
    // A P that is not positive definite is refused by prove_for.
    let sys = load("paper_2d.json");
    let p = vec![vec![1.0, 2.0], vec![2.0, 1.0]];
    let k = vec![vec![-1.0, -1.0]];
    let e = baseline::prove_for(&sys, &p, &k, &BaselineSettings::default()).unwrap_err();
    assert!(e.to_string().contains("positive definite"), "{e}");
    // Wrong shapes.
    let e = baseline::prove_for(&sys, &p, &[vec![1.0]], &BaselineSettings::default()).unwrap_err();
    assert!(e.to_string().contains("K must be"), "{e}");
}

#[test]
fn cli_writes_a_baseline_file() {
    let out = std::env::temp_dir().join(format!("dosverify_baseline_{}.json", std::process::id()));
    let args = dosverify::cli::BaselineArgs {
        file: format!("{}/examples/paper_2d.json", env!("CARGO_MANIFEST_DIR")).into(),
        output: Some(out.clone()),
        json: true,
        design: None,
        quiet: true,
    };
    dosverify::cli::run_baseline(&args).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["format"], "dosverify-baseline");
    let spec: dosverify::schema::BaselineSpec =
        serde_json::from_value(v["baseline"].clone()).unwrap();
    assert!(spec.c1 > 0.0);
    let _: dosverify::schema::C1Proof = serde_json::from_value(v["c1"].clone()).unwrap();
    std::fs::remove_file(&out).ok();
    let _ = Interval::ZERO;
}
