//! `dosverify run`: bad input exits 2; starting from a certificate runs check → simulate →
//! report and writes every file; a run never exits 0 unless the checker accepted.

mod use_support;

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("use_run_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const SYS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper_2d.json");

#[test]
fn bad_inputs_exit_2() {
    let d = tmp("bad");
    let o = bin()
        .args(["run", d.join("none.json").to_str().unwrap(), "--out"])
        .arg(d.join("o"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("none.json"));
    // A certificate for another system.
    let mut cert = use_support::synthetic_certificate(4);
    cert.model.system.name = "other".into();
    std::fs::write(d.join("c.json"), serde_json::to_string(&cert).unwrap()).unwrap();
    let o = bin()
        .args(["run", SYS, "--out"])
        .arg(d.join("o"))
        .arg("--cert")
        .arg(d.join("c.json"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("model.system") && err.contains("not for the system"),
        "{err}"
    );
    for flag in ["--steps", "--seeds"] {
        let o = bin()
            .args(["run", SYS, flag, "0", "--out"])
            .arg(d.join("o"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{flag} 0");
        assert!(String::from_utf8_lossy(&o.stderr).contains(flag), "{flag}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn several_seeds_keep_the_largest_certified_volume() {
    // A cheap variant of the 2-D system (small data and training), two training seeds: the
    // written certificate must be the better of the two reported, and it must check.
    let d = tmp("seeds");
    let mut sys: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(SYS).unwrap()).unwrap();
    sys["training"] = serde_json::json!({
        "n_traj": 200, "n_d": 600, "n_pi": 1200, "n_holdout": 100, "epochs": 60,
        "grid": 21, "record_times": false
    });
    let f = d.join("sys.json");
    std::fs::write(&f, serde_json::to_string(&sys).unwrap()).unwrap();
    let out = d.join("out");
    let o = bin()
        .args(["run"])
        .arg(&f)
        .args(["--seeds", "2", "--samples", "2", "--steps", "200", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stdout}\n{stderr}");
    let reported: Vec<f64> = stderr
        .lines()
        .filter_map(|l| l.trim().strip_prefix("seed "))
        .map(|l| {
            let v = l.split("certified D ").nth(1).unwrap();
            v.split(' ').next().unwrap().parse::<f64>().unwrap()
        })
        .collect();
    assert_eq!(reported.len(), 2, "{stderr}");
    let cert: dosverify::schema::Certificate =
        serde_json::from_str(&std::fs::read_to_string(out.join("cert.json")).unwrap()).unwrap();
    let best = reported.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let got = 100.0 * cert.summary.certified_volume_fraction;
    assert!(
        (got - best).abs() < 0.006,
        "kept {got} %, best reported {best} %"
    );
    let model: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("model.json")).unwrap()).unwrap();
    assert_eq!(cert.model.training["seed"], model["training"]["seed"]);
    assert!(stdout.contains("ACCEPTED"), "{stdout}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn from_a_certificate_writes_the_report_and_summary() {
    let d = tmp("cert");
    let c = d.join("in.json");
    std::fs::write(
        &c,
        serde_json::to_string(&use_support::synthetic_certificate(6)).unwrap(),
    )
    .unwrap();
    let out = d.join("out");
    let o = bin()
        .args([
            "run",
            SYS,
            "--quiet",
            "--samples",
            "3",
            "--steps",
            "100",
            "--out",
        ])
        .arg(&out)
        .arg("--cert")
        .arg(&c)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    // The synthetic certificate is not checkable (checker not wired here, or rejects it after
    // merge): either way the run must not report success.
    assert_eq!(o.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(!stderr.contains("[1/"), "--quiet hides progress: {stderr}");
    for s in [
        "certified D",
        "reference DOS",
        "checker",
        "timings",
        "report.html",
    ] {
        assert!(stdout.contains(s), "missing {s}: {stdout}");
    }
    assert!(!stdout.contains("ACCEPTED"), "{stdout}");
    for f in [
        "cert.json",
        "timings.json",
        "report/report.html",
        "report/report.md",
        "report/figures/dos.png",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(
        md.contains("## Timings") && md.contains("| simulate |"),
        "run passes timings"
    );
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timings.json")).unwrap()).unwrap();
    assert!(t["total"].as_f64().unwrap() > 0.0);
    std::fs::remove_dir_all(&d).ok();
}
