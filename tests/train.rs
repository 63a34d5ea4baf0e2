//! Integration tests of `dosverify train`: determinism across thread counts, bit-for-bit model
//! round trip, settings validation with named fields, and model quality on the paper's 2-D system.

use dosverify::data::InputFamily;
use dosverify::nn::Mlp;
use dosverify::schema::ModelFile;
use dosverify::system::System;
use dosverify::train::{self, TrainSettings};
use std::path::Path;
use std::process::Command;

fn paper_2d() -> System {
    System::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper_2d.json"
    )))
    .unwrap()
}

fn small() -> TrainSettings {
    TrainSettings {
        n_s: 20,
        n_traj: 200,
        n_d: 300,
        n_pi: 600,
        n_holdout: 60,
        epochs: 15,
        batch_size: 100,
        grid: Some(25),
        record_times: false,
        ..TrainSettings::default()
    }
}

fn train_with_threads(k: usize, sys: &System, s: &TrainSettings) -> String {
    let bl = train::baseline_for_training(sys).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(k)
        .build()
        .unwrap();
    pool.install(|| train::model_to_string(&train::train_model(sys, &bl, s, 42, true).unwrap()))
}

#[test]
fn same_seed_same_bytes_on_one_and_two_threads() {
    let sys = paper_2d();
    let s = small();
    let a = train_with_threads(1, &sys, &s);
    let b = train_with_threads(2, &sys, &s);
    assert!(a == b, "MODEL.json differs between 1 and 2 threads");
    // A different seed gives a different model (the seed is really used).
    let bl = train::baseline_for_training(&sys).unwrap();
    let c = train::model_to_string(&train::train_model(&sys, &bl, &s, 43, true).unwrap());
    assert_ne!(a, c);
}

#[test]
fn model_file_reads_back_bit_for_bit() {
    let sys = paper_2d();
    let text = train_with_threads(2, &sys, &small());
    let model: ModelFile = serde_json::from_str(&text).unwrap();
    assert_eq!(model.format, "dosverify-model");
    assert_eq!(model.embedding, "hyper-interval");
    assert_eq!(
        model.schema_version,
        dosverify::schema::MODEL_SCHEMA_VERSION
    );
    assert_eq!(model.system, sys.spec);
    assert_eq!(train::model_to_string(&model), text);
    let net = Mlp::from_spec(&model.network).unwrap();
    assert_eq!(net.widths(), &[4, 20, 20, 1]);
    let again: ModelFile = serde_json::from_str(&train::model_to_string(&model)).unwrap();
    let net2 = Mlp::from_spec(&again.network).unwrap();
    for (a, b) in net.params().iter().zip(net2.params()) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
    // Metadata: every setting, losses, levels, no times when switched off.
    let t = &model.training;
    assert_eq!(t["seed"], 42);
    assert_eq!(t["settings"]["n_traj"], 200);
    assert!(t["settings"]["alpha_scale"].as_f64().unwrap() > 0.0);
    assert!(t["losses"]["physics"].as_f64().unwrap().is_finite());
    assert!(t["holdout"]["rmse"].as_f64().unwrap().is_finite());
    assert!(t["grid_levels"]["omega2"].as_f64().is_some());
    assert!(t.get("times").is_none());
}

/// Reduced data and training, enough for a meaningful 2-D fit in a few seconds.
fn medium(epochs: usize, grid: usize) -> TrainSettings {
    TrainSettings {
        n_s: 30,
        n_traj: 300,
        n_d: 1000,
        n_pi: 2000,
        n_holdout: 200,
        epochs,
        grid: Some(grid),
        record_times: false,
        ..TrainSettings::default()
    }
}

#[test]
fn trained_model_is_near_zero_at_equilibrium_and_fits_held_out_data() {
    let sys = paper_2d();
    let s = medium(200, 41);
    let bl = train::baseline_for_training(&sys).unwrap();
    let model = train::train_model(&sys, &bl, &s, 1, true).unwrap();
    let net = Mlp::from_spec(&model.network).unwrap();
    let rmse = model.training["holdout"]["rmse"].as_f64().unwrap();
    let at_eq = net.omega(&sys.x_eq);
    // Points the paper's figure shows outside the DOS: x1 and x2 of the same sign, far out.
    let far = net.omega(&[0.95, 0.95]);
    assert!(rmse < 0.06, "held-out RMSE {rmse}");
    assert!(at_eq.abs() < 0.05, "omega(x*) = {at_eq}");
    assert!(far > 0.9, "omega(0.95, 0.95) = {far}");
    let o1 = model.training["grid_levels"]["omega1"].as_f64().unwrap();
    let o2 = model.training["grid_levels"]["omega2"].as_f64().unwrap();
    assert!(o1 <= o2, "omega1 {o1} > omega2 {o2}");
    eprintln!("rmse {rmse} omega(x*) {at_eq} omega(far) {far} omega1 {o1} omega2 {o2}");
}

#[test]
fn decrease_term_makes_omega_decrease_along_some_input() {
    // The same data and seed with and without the decrease term: with it, the measured hinge
    // `max(0, min_u ω(f(x,u)) − ω(x) + margin)²` at the collocation points must be smaller.
    let sys = paper_2d();
    let base = medium(150, 21);
    let bl = train::baseline_for_training(&sys).unwrap();
    let hinge = |lambda_dec: f64| {
        let s = TrainSettings {
            lambda_dec,
            ..base.clone()
        };
        let m = train::train_model(&sys, &bl, &s, 3, true).unwrap();
        m.training["losses"]["decrease"].as_f64().unwrap()
    };
    let (off, on) = (hinge(0.0), hinge(1.0));
    eprintln!("decrease hinge: off {off:.3e}, on {on:.3e}");
    assert!(off.is_finite() && on.is_finite());
    assert!(
        on < 0.85 * off,
        "decrease hinge with the term {on:.3e} vs without {off:.3e}"
    );
}

#[test]
fn bad_training_sections_name_the_field() {
    let mut sys = paper_2d();
    sys.spec.training = Some(serde_json::json!({"n_traj": 10, "n_trajj": 5}));
    let e = TrainSettings::from_system(&sys).unwrap_err();
    assert_eq!(e.field, "training.n_trajj");
    sys.spec.training = Some(serde_json::json!({"n_traj": 0}));
    let s = TrainSettings::from_system(&sys).unwrap();
    assert_eq!(s.validate("f").unwrap_err().field, "training.n_traj");
    sys.spec.training = Some(serde_json::json!({"lambda_dec": -1.0}));
    let s = TrainSettings::from_system(&sys).unwrap();
    assert_eq!(s.validate("f").unwrap_err().field, "training.lambda_dec");
    let s = TrainSettings {
        hidden: Some(vec![20, 0]),
        ..TrainSettings::default()
    };
    assert_eq!(s.validate("f").unwrap_err().field, "training.hidden[1]");
    let s = TrainSettings {
        lambda_pi: f64::INFINITY,
        ..TrainSettings::default()
    };
    assert_eq!(s.validate("f").unwrap_err().field, "training.lambda_pi");
    let s = TrainSettings {
        alpha: "cubic".into(),
        ..TrainSettings::default()
    };
    assert_eq!(s.validate("f").unwrap_err().field, "training.alpha");
    sys.spec.training = Some(serde_json::json!({"input_family": "random"}));
    assert_eq!(
        TrainSettings::from_system(&sys).unwrap_err().field,
        "training"
    );
    sys.spec.training = Some(serde_json::json!({"input_family": "bang_bang"}));
    assert_eq!(
        TrainSettings::from_system(&sys).unwrap().input_family,
        InputFamily::BangBang
    );
}

#[test]
fn command_line_errors_exit_2_without_panicking() {
    let dir = std::env::temp_dir().join(format!("dosverify-train-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/paper_2d.json"
        ))
        .unwrap(),
    )
    .unwrap();
    spec["training"] = serde_json::json!({"n_pi": 0});
    let f = dir.join("bad.json");
    std::fs::write(&f, spec.to_string()).unwrap();
    let exe = env!("CARGO_BIN_EXE_dosverify");
    let out = Command::new(exe)
        .args(["train", f.to_str().unwrap(), "-o"])
        .arg(dir.join("m.json"))
        .arg("--quiet")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("training.n_pi"), "stderr: {err}");
    // A bad flag value.
    let out = Command::new(exe)
        .args([
            "train",
            "examples/paper_2d.json",
            "--quiet",
            "--family",
            "wild",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--family"));
    let out = Command::new(exe)
        .args([
            "train",
            "examples/paper_2d.json",
            "--quiet",
            "--hidden",
            "20,0",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("hidden[1]"));
    std::fs::remove_dir_all(&dir).ok();
}
