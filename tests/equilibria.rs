//! Equilibria anywhere and systems without inputs, end to end through the binary: a shifted
//! 2-D equilibrium that is exact in floating point (fixed point `exact`), one that is not
//! (`krawczyk`, a centre box narrower than 1e-12), the upright pendulum at θ = π (Krawczyk),
//! the reversed Van der Pol oscillator without inputs (a domain of attraction, no witnesses),
//! each ACCEPTED by `dosverify check`; and the bad inputs of these features (exit 2, file and
//! field named, no panic).

#[path = "../check/tests/common/tamper.rs"]
mod tamper;

use dosverify::schema::{Certificate, FixedPoint, Node, Partition};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("equilibria_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn example(name: &str) -> serde_json::Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name);
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn write(dir: &Path, name: &str, v: &serde_json::Value) -> PathBuf {
    let f = dir.join(name);
    std::fs::write(&f, serde_json::to_string_pretty(v).unwrap()).unwrap();
    f
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Small data and training (the certification still runs in full).
fn small_training() -> serde_json::Value {
    serde_json::json!({
        "n_traj": 200, "n_d": 600, "n_pi": 1200, "n_holdout": 100, "epochs": 60,
        "grid": 21, "record_times": false
    })
}

/// `dosverify run FILE -o DIR`, then `dosverify check DIR/cert.json`: both must succeed and the
/// checker must say ACCEPTED. Returns the certificate and the run's output.
fn run_and_check(file: &Path, out: &Path, steps: &str) -> (Certificate, String) {
    let o = bin()
        .arg("run")
        .arg(file)
        .args(["--samples", "2", "--steps", steps, "-o"])
        .arg(out)
        .output()
        .unwrap();
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(t.contains("checker           ACCEPTED"), "{t}");
    let cert_path = out.join("cert.json");
    let o = bin().arg("check").arg(&cert_path).output().unwrap();
    let c = text(&o);
    assert_eq!(o.status.code(), Some(0), "{c}");
    assert!(c.contains("ACCEPTED"), "{c}");
    let cert: Certificate =
        serde_json::from_str(&std::fs::read_to_string(&cert_path).unwrap()).unwrap();
    (cert, t)
}

fn leaves(p: &Partition) -> impl Iterator<Item = &dosverify::schema::Leaf> {
    p.nodes.iter().filter_map(|n| match n {
        Node::Leaf(l) => Some(&**l),
        _ => None,
    })
}

/// The equilibrium variants of the checker's tamper helpers on a generated certificate: each
/// must be REJECTED for its stated reason (by the library and, for the first, by the binary);
/// the expected ones must all be there. Returns how many were checked.
fn tampered_rejected(cert: &Certificate, dir: &Path, want: &[&str]) -> usize {
    let vs = tamper::equilibrium_variants(cert);
    let names: Vec<&str> = vs.iter().map(|v| v.name).collect();
    for w in want {
        assert!(names.contains(w), "variant {w} missing: {names:?}");
    }
    for v in &vs {
        let r = dosverify_check::check(&v.cert);
        let f = r.failure.clone().unwrap_or_default();
        assert!(!r.accepted, "{} was accepted", v.name);
        assert!(
            f.contains(&v.reason),
            "{}: \"{f}\" lacks \"{}\"",
            v.name,
            v.reason
        );
    }
    let first = &vs[0];
    let p = dir.join(format!("{}.json", first.name));
    std::fs::write(&p, serde_json::to_string(&first.cert).unwrap()).unwrap();
    let o = bin().arg("check").arg(&p).output().unwrap();
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("REJECTED") && t.contains(&first.reason), "{t}");
    vs.len()
}

fn centre_width(cert: &Certificate) -> f64 {
    cert.theorem
        .centre
        .iter()
        .map(|[lo, hi]| hi - lo)
        .fold(0.0, f64::max)
}

fn shifted_2d(x: [f64; 2], u: f64) -> serde_json::Value {
    let mut s = example("paper_2d.json");
    s["equilibrium"] = serde_json::json!({"x": x, "u": [u]});
    s["training"] = small_training();
    s
}

#[test]
fn shifted_exact_equilibrium_is_exact() {
    // 0.25³ = 0.015625 and 0.25 + 0.015625 − 0.265625 = 0: every operation is exact, so
    // f(x*, u*) is the point x* in interval arithmetic.
    let d = tmp("exact");
    let f = write(&d, "s25.json", &shifted_2d([0.25, 0.0], -0.265625));
    let (cert, out) = run_and_check(&f, &d.join("out"), "300");
    assert_eq!(cert.theorem.fixed_point, FixedPoint::Exact, "{out}");
    assert_eq!(cert.theorem.centre, vec![[0.25, 0.25], [0.0, 0.0]]);
    assert_eq!(cert.theorem.x_eq, vec![0.25, 0.0]);
    assert!(cert.summary.certified_volume_fraction > 0.05, "{out}");
    assert!(leaves(&cert.conditions.c2).count() > 0);
    assert!(out.contains("fixed point  exact"), "{out}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn shifted_inexact_equilibrium_gets_a_krawczyk_box() {
    // 0.2 and −0.208 are not binary fractions: the residual is a rounding error, so the
    // certifier proves a unique fixed point in a tiny box around x*.
    let d = tmp("krawczyk");
    let f = write(&d, "s20.json", &shifted_2d([0.2, 0.0], -0.208));
    let (cert, out) = run_and_check(&f, &d.join("out"), "300");
    let FixedPoint::Krawczyk { y } = &cert.theorem.fixed_point else {
        panic!("expected a Krawczyk fixed point: {out}")
    };
    assert_eq!(y.len(), 2);
    let w = centre_width(&cert);
    assert!(w > 0.0 && w < 1e-12, "centre width {w}");
    for (x, [lo, hi]) in cert.theorem.x_eq.iter().zip(&cert.theorem.centre) {
        assert!(lo < x && x < hi, "x* {x} not inside [{lo}, {hi}]");
    }
    assert!(out.contains("fixed point  Krawczyk"), "{out}");
    assert!(out.contains("width"), "{out}");
    assert!(cert.summary.certified_volume_fraction > 0.05, "{out}");
    let n = tampered_rejected(
        &cert,
        &d,
        &[
            "krawczyk_shifted_centre",
            "centre_too_small",
            "centre_misses_fixed_point",
            "krawczyk_negated_y",
            "exact_claimed",
        ],
    );
    assert_eq!(n, 5);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn pendulum_upright_at_pi_is_certified_with_krawczyk() {
    let d = tmp("pendulum");
    let mut s = example("pendulum_upright.json");
    s["training"] = serde_json::json!({
        "n_traj": 400, "n_d": 1500, "n_pi": 3000, "n_holdout": 200, "epochs": 100,
        "grid": 31, "record_times": false
    });
    let f = write(&d, "pendulum_upright.json", &s);
    let (cert, out) = run_and_check(&f, &d.join("out"), "1000");
    assert!(
        matches!(cert.theorem.fixed_point, FixedPoint::Krawczyk { .. }),
        "{out}"
    );
    assert_eq!(cert.theorem.x_eq[0], std::f64::consts::PI);
    let w = centre_width(&cert);
    assert!(w > 0.0 && w < 1e-12, "centre width {w}");
    assert!(cert.summary.certified_volume_fraction > 0.1, "{out}");
    assert!(cert.theorem.k.len() == 1);
    // Witnesses with inputs: every proved C2 leaf carries one.
    let c2: Vec<_> = leaves(&cert.conditions.c2)
        .filter(|l| l.t == dosverify::schema::LeafKind::Proved)
        .collect();
    assert!(!c2.is_empty());
    assert!(c2
        .iter()
        .all(|l| l.u.as_ref().is_some_and(|u| u.len() == 1)));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn reversed_van_der_pol_domain_of_attraction_stage_by_stage() {
    // Every stage on its own for a system without inputs: system, baseline, train, certify,
    // check, simulate, report.
    let d = tmp("vdp");
    let mut s = example("vdp_reversed.json");
    assert!(s.get("inputs").is_none() && s.get("input_box").is_none());
    s["certification"] = serde_json::json!({"extension_refine": 3});
    s.as_object_mut().unwrap().remove("name");
    let f = write(&d, "vdp_small.json", &s);
    let o = bin().arg("system").arg(&f).arg("--json").output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["m"], 0);
    assert_eq!(
        v["name"], "vdp_small",
        "the name defaults to the file's stem"
    );
    let o = bin()
        .arg("baseline")
        .arg(&f)
        .arg("-o")
        .arg(d.join("baseline.json"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("K = []"), "{}", text(&o));
    let model = d.join("model.json");
    let o = bin()
        .arg("train")
        .arg(&f)
        .args(["--quiet", "-o"])
        .arg(&model)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let cert_path = d.join("cert.json");
    let o = bin()
        .arg("certify")
        .arg(&model)
        .arg("-o")
        .arg(&cert_path)
        .output()
        .unwrap();
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(t.contains("fixed point  exact"), "{t}");
    let o = bin().arg("check").arg(&cert_path).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("ACCEPTED"));
    let cert: Certificate =
        serde_json::from_str(&std::fs::read_to_string(&cert_path).unwrap()).unwrap();
    assert!(cert.theorem.u_eq.is_empty() && cert.theorem.k.is_empty());
    assert!(cert.model.system.inputs.is_empty());
    assert_eq!(cert.theorem.fixed_point, FixedPoint::Exact);
    // No witness anywhere, and the trees are not empty.
    let c5 = cert.conditions.c5.as_ref().expect("the extension ran");
    let mut counted = 0;
    for p in [
        &cert.conditions.c1.partition,
        &cert.conditions.c2,
        &cert.conditions.c3,
        &cert.conditions.c4,
        c5,
    ] {
        for l in leaves(p) {
            assert!(
                l.u.is_none(),
                "a leaf of a system without inputs has a witness"
            );
            counted += 1;
        }
    }
    assert!(counted > 100, "{counted} leaves");
    assert!(leaves(&cert.conditions.c2).any(|l| l.t == dosverify::schema::LeafKind::Proved));
    assert!(leaves(c5).any(|l| l.t == dosverify::schema::LeafKind::Reach));
    assert!(cert.theorem.extension_layers > 0);
    assert!(
        cert.summary.certified_volume_fraction > 0.2,
        "{}",
        cert.summary.certified_volume_fraction
    );
    let n = tampered_rejected(
        &cert,
        &d,
        &["autonomous_with_witness", "autonomous_with_input_witness"],
    );
    assert_eq!(n, 2);
    let o = bin()
        .arg("simulate")
        .arg(&cert_path)
        .args(["--samples", "3", "--steps", "3000"])
        .output()
        .unwrap();
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(t.contains("3/3 trajectories converged"), "{t}");
    let o = bin()
        .arg("report")
        .arg(&cert_path)
        .args(["--samples", "2", "--steps", "2000", "-o"])
        .arg(d.join("report"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let md = std::fs::read_to_string(d.join("report").join("report.md")).unwrap();
    assert!(
        md.contains("DOA") || md.contains("domain of attraction"),
        "{md}"
    );
    std::fs::remove_dir_all(&d).ok();
}

/// `dosverify system FILE` and `dosverify run FILE` on a bad file: exit 2, the file and each
/// expected fragment in the message, no panic.
fn expect_input_error(dir: &Path, name: &str, spec: &serde_json::Value, want: &[&str]) {
    let f = write(dir, name, spec);
    for cmd in ["system", "run"] {
        let mut c = bin();
        c.arg(cmd).arg(&f);
        if cmd == "run" {
            c.arg("-o").arg(dir.join("o"));
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{cmd} {name}: {err}");
        assert!(!err.contains("panicked"), "{cmd} {name}: {err}");
        assert!(
            err.contains(name),
            "{cmd} {name}: the file is not named: {err}"
        );
        for w in want {
            assert!(err.contains(w), "{cmd} {name}: missing '{w}' in: {err}");
        }
    }
}

#[test]
fn bad_inputs_of_equilibria_and_autonomous_systems_exit_2() {
    let d = tmp("bad");
    let vdp = example("vdp_reversed.json");
    let mut checked = 0;
    // An input box without inputs.
    let mut s = vdp.clone();
    s["input_box"] = serde_json::json!([[-1, 1]]);
    expect_input_error(&d, "box_no_inputs.json", &s, &["input_box", "0 inputs"]);
    checked += 1;
    // Inputs without a box.
    let mut s = example("paper_2d.json");
    s.as_object_mut().unwrap().remove("input_box");
    expect_input_error(&d, "inputs_no_box.json", &s, &["input_box", "1 inputs"]);
    checked += 1;
    // An equilibrium outside X.
    let mut s = vdp.clone();
    s["equilibrium"] = serde_json::json!({"x": [5.0, 0.0], "u": []});
    expect_input_error(&d, "outside.json", &s, &["equilibrium.x[0]", "domain"]);
    checked += 1;
    // A point that is not an equilibrium (residual far beyond rounding), in component 1.
    let mut s = example("paper_2d.json");
    s["equilibrium"] = serde_json::json!({"x": [0.2, 0.0], "u": [-0.2]});
    expect_input_error(
        &d,
        "not_eq.json",
        &s,
        &["equilibrium.x[1]", "not an equilibrium", "x2", "8.000e-4"],
    );
    checked += 1;
    // u* for a system without inputs.
    let mut s = vdp.clone();
    s["equilibrium"] = serde_json::json!({"x": [0.0, 0.0], "u": [0.0]});
    expect_input_error(&d, "u_no_inputs.json", &s, &["equilibrium.u"]);
    checked += 1;
    assert_eq!(checked, 5);
    // Unstable without inputs: the baseline fails with a clear message (exit 1, a run-time
    // failure, not bad input), no panic.
    let mut s = vdp;
    s["dynamics"] = serde_json::json!(["x1 + dt*x2", "x2 + dt*x1"]);
    let f = write(&d, "unstable.json", &s);
    let o = bin().arg("baseline").arg(&f).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("not Schur stable") && !err.contains("panicked"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).ok();
}
