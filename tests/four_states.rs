//! The bundled 4–6-state examples (`chain_4d`, `cartpole`, `quadrotor2d`) end to end
//! with `dosverify run` on the tool's defaults for baseline and certification (only the training
//! data is CI-sized) and a short run-wide time budget: every run ends on its budget with an
//! ACCEPTED certificate that the independent checker accepts again from the file, certifies at
//! least `E_c2`, and simulates trajectories from the certified set. A budget too small for the
//! baseline's C1 is exit 1 naming the stage and the budget.

use std::process::Command;
use std::time::Instant;

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("four_states_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `examples/NAME.json` with CI-size training data (nothing else changed), written to `d`.
fn system_file(name: &str, d: &std::path::Path) -> std::path::PathBuf {
    let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let mut sys: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    for key in ["baseline", "certification", "time_budget_s"] {
        assert!(sys.get(key).is_none(), "{name}: the example sets `{key}`");
    }
    sys["training"] = serde_json::json!({
        "n_traj": 200, "n_d": 600, "n_pi": 1200, "n_holdout": 100, "epochs": 40,
        "grid": 5, "record_times": false
    });
    let f = d.join("sys.json");
    std::fs::write(&f, serde_json::to_string(&sys).unwrap()).unwrap();
    f
}

/// Run `name` with `budget` seconds; returns (stdout, stderr, certificate).
fn run_budget(name: &str, budget: f64) -> (String, String, dosverify::schema::Certificate) {
    let d = tmp(name);
    let f = system_file(name, &d);
    let out = d.join("out");
    let t = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_dosverify"))
        .arg("run")
        .arg(&f)
        .args(["--samples", "4", "--steps", "300", "--time-budget"])
        .arg(budget.to_string())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let secs = t.elapsed().as_secs_f64();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(0), "{name}: {stdout}\n{stderr}");
    assert!(stdout.contains("ACCEPTED"), "{name}: {stdout}");
    // The stages end on their shares; the fixed costs after certification (check, simulate,
    // report) and the training data come on top, so the bound is loose but finite.
    assert!(
        secs < 2.0 * budget + 120.0,
        "{name}: {secs:.0} s for a {budget} s budget\n{stderr}"
    );
    let cert: dosverify::schema::Certificate =
        serde_json::from_str(&std::fs::read_to_string(out.join("cert.json")).unwrap()).unwrap();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "{name}: checker rejected: {:?}", rep.failure);
    let s = &cert.summary;
    assert!(s.ellipsoid_volume_fraction > 0.0, "{name}: empty E_c2");
    assert!(
        // The two are computed differently (a sound lower bound of D⁺'s volume against the
        // ellipsoid's formula), so equal sets differ in the last digits.
        s.certified_volume_fraction >= s.ellipsoid_volume_fraction * (1.0 - 1e-6),
        "{name}: D⁺ {} below E_c2 {}",
        s.certified_volume_fraction,
        s.ellipsoid_volume_fraction
    );
    // "simulation  k/N trajectories from D⁺ converged within T steps; s/N kept inputs in U and
    // states in X": some were simulated, and all kept U and X (convergence to 1e-3 within the
    // steps is not asked: on the chain the feedback contracts ν by 1 − 7.5e-5 per step).
    let sim = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("simulation"))
        .expect("a simulation line");
    let (_, rest) = sim.split_once("; ").expect("two counts");
    let (safe, total) = rest.split(' ').next().unwrap().split_once('/').unwrap();
    let total: usize = total.parse().unwrap();
    assert!(total > 0, "{name}: {sim}");
    assert_eq!(safe.parse::<usize>().unwrap(), total, "{name}: {sim}");
    std::fs::remove_dir_all(&d).ok();
    eprintln!(
        "{name}: {secs:.0} s, E_c2 {:.3e}, D⁺ {:.3e} of X",
        s.ellipsoid_volume_fraction, s.certified_volume_fraction
    );
    (stdout, stderr, cert)
}

#[test]
fn four_to_six_states_end_on_a_short_budget_accepted() {
    let mut ran = 0;
    // The cart-pole's designs and C2 matrix argument take 10–40 s (3 008 pieces for
    // `lmi-logdet`), more than the baseline's share of a 45 s budget (15 %: measured, under load
    // no candidate was proved; with 180 s, a run sharing the machine ran out at 27 s); the PVTOL
    // (6-D like the quadrotor) is left to the README's measurements to keep CI short.
    for (name, budget) in [
        ("chain_4d", 45.0),
        ("cartpole", 240.0),
        ("quadrotor2d", 45.0),
    ] {
        let (_, stderr, cert) = run_budget(name, budget);
        assert!(cert.model.system.states.len() >= 4);
        if name == "quadrotor2d" {
            tamper_matrix_argument(&cert);
        }
        // Progress: the baseline's design and proofs are not silent.
        assert!(stderr.contains("baseline: proving"), "{name}: {stderr}");
        ran += 1;
    }
    assert_eq!(ran, 3);
}

/// The quadrotor's matrix argument has many pieces, each with its own input range: the checker
/// accepts it as written and rejects it with a margin or a gain it does not have.
fn tamper_matrix_argument(cert: &dosverify::schema::Certificate) {
    let mat = cert
        .conditions
        .c2_matrix
        .as_ref()
        .expect("the quadrotor's C2 is a matrix argument");
    let pieces = dosverify::certify::matrix::pieces(&mat.partition);
    assert!(pieces > 1, "{pieces} pieces");
    let mut rejected = 0;
    for (what, edit) in [
        (
            "kappa",
            Box::new(|m: &mut dosverify::schema::C2Matrix| m.kappa = (m.kappa * 1e3).min(0.5))
                as Box<dyn Fn(&mut dosverify::schema::C2Matrix)>,
        ),
        (
            "h",
            Box::new(|m: &mut dosverify::schema::C2Matrix| {
                m.h.iter_mut().flatten().for_each(|v| *v *= 40.0)
            }),
        ),
    ] {
        let mut bad = cert.clone();
        edit(bad.conditions.c2_matrix.as_mut().unwrap());
        let rep = dosverify_check::verify::check(&bad);
        assert!(!rep.accepted, "c2_matrix.{what} tampered: accepted");
        let why = rep.failure.unwrap_or_default();
        assert!(why.contains("matrix argument"), "c2_matrix.{what}: {why}");
        rejected += 1;
    }
    assert_eq!(rejected, 2);
}

/// Without a terminal a branch-and-bound search prints its leaves every heartbeat (10 s; here
/// 0.25 s, so that the 3-D golden's C4 pass of several seconds shows them).
#[test]
fn searches_in_a_log_print_their_leaves_while_they_run() {
    let d = tmp("heartbeat");
    let o = Command::new(env!("CARGO_BIN_EXE_dosverify"))
        .arg("certify")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/certs/paper_3d.model.json"
        ))
        .arg("--no-extension")
        .arg("-o")
        .arg(d.join("cert.json"))
        .env("DOSVERIFY_HEARTBEAT_S", "0.25")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stderr}");
    let beats = stderr
        .lines()
        .filter(|l| l.starts_with("  C4 pass 1 ") && l.contains(" leaves so far, "))
        .count();
    assert!(
        beats >= 3,
        "{beats} heartbeat lines of C4 pass 1:\n{stderr}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_budget_too_small_for_c1_names_the_stage() {
    let d = tmp("tiny_budget");
    let f = system_file("quadrotor2d", &d);
    let o = Command::new(env!("CARGO_BIN_EXE_dosverify"))
        .arg("run")
        .arg(&f)
        .args(["--time-budget", "0.01", "--out"])
        .arg(d.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("baseline FAILED"), "{stderr}");
    assert!(stderr.contains("time budget"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    std::fs::remove_dir_all(&d).ok();
}
