//! The audit report: files written and non-empty, content of the Markdown, figures, timings only
//! when given, determinism, and the command's errors.

mod use_support;

use dosverify::report::{write_report, ReportOptions};
use use_support::*;

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("use_report_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn writes_every_file_with_the_expected_sections() {
    let dir = tmp("full");
    let cert = synthetic_certificate(8);
    let opts = ReportOptions {
        cert_name: "cert.json".into(),
        samples: 4,
        steps: 120,
        timings: Some(vec![("train".into(), 12.5), ("certify".into(), 3.25)]),
        check: Some((true, "all conditions verified".into())),
        ..Default::default()
    };
    let out = write_report(&cert, &dir, &opts).unwrap();
    assert!(out.warnings.is_empty(), "{:?}", out.warnings);
    for f in [
        "report.html",
        "report.md",
        "controller.json",
        "trajectories.csv",
        "figures/dos.svg",
        "figures/dos.png",
        "figures/norms.svg",
        "figures/norms.png",
        "figures/inputs.svg",
        "figures/inputs.png",
    ] {
        let p = dir.join(f);
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(len > 500, "{f} has {len} bytes");
    }
    let png = std::fs::read(dir.join("figures/dos.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let md = std::fs::read_to_string(&out.markdown).unwrap();
    for s in [
        "## The theorem",
        "## Conditions",
        "## Volumes",
        "## Unproved regions",
        "### C4: ",
        "synthetic: bound too loose",
        "Boxes the certifier gave up on: 1",
        "C4 unknown: synthetic: split budget",
        "## Figures",
        "## Closed-loop simulation",
        "## Timings",
        "| train | 12.50 |",
        "Independent checker: ACCEPTED",
        "non-formal",
        "figures/dos.png",
    ] {
        assert!(md.contains(s), "missing {s:?}");
    }
    // The certified fraction is the certificate's, verbatim to two decimals.
    let want = format!("{:.2} %", 100.0 * cert.summary.certified_volume_fraction);
    assert!(md.contains(&want), "{want}");
    let html = std::fs::read_to_string(&out.html).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert_eq!(html.matches("<svg").count(), 3, "figures are inlined");
    assert!(!html.contains("src=\"figures/"), "self-contained");
    assert!(html.contains("<strong>Independent checker: ACCEPTED.</strong>"));
    assert!(out.reference_fraction.unwrap() > 0.2);
    let cov = out.reference_covered.unwrap();
    assert!(cov > 0.0 && cov < 1.0);
    assert_eq!(out.trajectories, 4);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn no_timings_section_without_timings_and_output_is_deterministic() {
    let cert = synthetic_certificate(6);
    let opts = ReportOptions {
        samples: 3,
        steps: 60,
        reference: false,
        ..Default::default()
    };
    let (a, b) = (tmp("a"), tmp("b"));
    write_report(&cert, &a, &opts).unwrap();
    write_report(&cert, &b, &opts).unwrap();
    let ma = std::fs::read_to_string(a.join("report.md")).unwrap();
    assert!(!ma.contains("Timings"));
    assert!(ma.contains("checker was not run"));
    assert_eq!(ma, std::fs::read_to_string(b.join("report.md")).unwrap());
    assert_eq!(
        std::fs::read(a.join("figures/dos.svg")).unwrap(),
        std::fs::read(b.join("figures/dos.svg")).unwrap()
    );
    std::fs::remove_dir_all(&a).ok();
    std::fs::remove_dir_all(&b).ok();
}

#[test]
fn command_errors_exit_2() {
    let dir = tmp("cli");
    std::fs::create_dir_all(&dir).unwrap();
    let bin = env!("CARGO_BIN_EXE_dosverify");
    let o = std::process::Command::new(bin)
        .args([
            "report",
            dir.join("nope.json").to_str().unwrap(),
            "-o",
            dir.join("r").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.json"));
    let cert = dir.join("c.json");
    std::fs::write(
        &cert,
        serde_json::to_string(&synthetic_certificate(4)).unwrap(),
    )
    .unwrap();
    std::fs::write(dir.join("t.json"), "{\"train\": \"slow\"}").unwrap();
    let o = std::process::Command::new(bin)
        .args([
            "report",
            cert.to_str().unwrap(),
            "-o",
            dir.join("r").to_str().unwrap(),
            "--timings",
        ])
        .arg(dir.join("t.json"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("t.json") && err.contains("train"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn three_dimensional_report_draws_sections() {
    let dir = tmp("3d");
    let cert = synthetic_certificate_3d(9);
    let opts = ReportOptions {
        samples: 2,
        steps: 50,
        ..Default::default()
    };
    let out = write_report(&cert, &dir, &opts).unwrap();
    assert!(out.warnings.is_empty(), "{:?}", out.warnings);
    let svg = std::fs::read_to_string(dir.join("figures/dos.svg")).unwrap();
    for s in ["Section x3 = -0.5", "Section x3 = 0", "Section x3 = 0.5"] {
        assert!(svg.contains(s), "missing {s}");
    }
    let md = std::fs::read_to_string(&out.markdown).unwrap();
    assert!(md.contains("sections of the state space (x3 fixed)"));
    assert!(md.contains("synthetic: time limit"));
    let f = out.reference_fraction.unwrap();
    assert!(f > 0.3 && f < 0.9, "{f}");
    std::fs::remove_dir_all(&dir).ok();
}
