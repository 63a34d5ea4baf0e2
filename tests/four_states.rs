//! The two 4-D examples (`examples/chain_4d.json`, `examples/cartpole.json`) end to end with
//! `dosverify run` at CI size (small data and training, small budgets, the C5 window over a box
//! around `E_c2`): the certificate is ACCEPTED, the sampled trajectories were checked, and on the
//! chain C5 certifies more than the ellipsoid (on the cart-pole at this size it adds nothing,
//! measured: the test then asserts only that the window was used and the claim is E_c2's).

use std::process::Command;

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("four_states_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `examples/NAME.json` with CI-size settings in place of the file's own (`design`: the
/// baseline's `design` setting); `extends`: C5 must certify more than `E_c2`. Returns the
/// certificate.
fn run_small(
    name: &str,
    design: &str,
    certification: serde_json::Value,
    extends: bool,
) -> dosverify::schema::Certificate {
    let d = tmp(name);
    let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let mut sys: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    sys["training"] = serde_json::json!({
        "n_traj": 200, "n_d": 600, "n_pi": 1200, "n_holdout": 100, "epochs": 40,
        "grid": 5, "record_times": false
    });
    sys["baseline"] =
        serde_json::json!({"memory_budget_mb": 16, "full_candidates": 1, "design": design});
    sys["certification"] = certification;
    let f = d.join("sys.json");
    std::fs::write(&f, serde_json::to_string(&sys).unwrap()).unwrap();
    let out = d.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_dosverify"))
        .arg("run")
        .arg(&f)
        .args(["--samples", "4", "--steps", "300", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("ACCEPTED"), "{stdout}");
    // "simulation  k/N trajectories from D converged": some were checked.
    let sim = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("simulation"))
        .expect("a simulation line");
    let checked: usize = sim
        .trim()
        .split('/')
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(checked > 0, "{sim}");
    assert!(stderr.contains("C5 window"), "no window: {stderr}");
    let cert: dosverify::schema::Certificate =
        serde_json::from_str(&std::fs::read_to_string(out.join("cert.json")).unwrap()).unwrap();
    // The independent checker once more, on the file as written.
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let s = &cert.summary;
    assert!(s.certified_volume_fraction > 0.0);
    if extends {
        assert!(
            s.certified_volume_fraction > s.ellipsoid_volume_fraction,
            "C5 added nothing: {} vs E_c2 {}\n{stdout}\n{stderr}",
            s.certified_volume_fraction,
            s.ellipsoid_volume_fraction
        );
        assert!(cert.theorem.extension_layers > 0);
    }
    std::fs::remove_dir_all(&d).ok();
    cert
}

#[test]
fn chain_4d_small_run_is_accepted_and_extends_the_ellipsoid() {
    // The SDP design alone (lmi-logdet, a small `E_c2`): this test guards C5's extension in 4-D.
    // The default choice certifies a 77 times larger `E_c2` (README, "Four states"), which C5
    // at this size does not extend, and its window of 737 280 cells fills the 16 MiB budget
    // before layer 1 (about 2.5 minutes). Certification gets 64 MiB: with C4's exemption of
    // E_c2 this model keeps a band (ω2 = −0.004 instead of the fallback), so D is no longer
    // E_c2 alone and C5's first layer needs more than 16 MiB (measured: cut before layer 1).
    run_small(
        "chain_4d",
        "sdp",
        serde_json::json!({
            "memory_budget_mb": 64, "passes": 1, "samples": 2000,
            "extension_window": 1.3, "extension_base": 5, "extension_refine": 2
        }),
        true,
    );
}

#[test]
fn cartpole_small_run_is_accepted_and_extends_the_ellipsoid() {
    // Refine 3, the 4-D default: at refine 2 C5 added nothing to this model's `E_c2`, and with
    // 128 MiB layer 0 filled the budget before layer 1 (both measured). The test takes 105 s.
    run_small(
        "cartpole",
        "auto",
        serde_json::json!({
            "memory_budget_mb": 384, "passes": 1, "samples": 2000,
            "extension_window": 1.3, "extension_base": 4, "extension_refine": 3
        }),
        true,
    );
}
