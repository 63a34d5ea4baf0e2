//! The audit report: files written and non-empty, content of the Markdown, figures, timings only
//! when given, determinism, and the command's errors.

mod use_support;

use dosverify::partition::compact;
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
    let out = write_report(&compact(&cert), &dir, &opts).unwrap();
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
    write_report(&compact(&cert), &a, &opts).unwrap();
    write_report(&compact(&cert), &b, &opts).unwrap();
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
    let out = write_report(&compact(&cert), &dir, &opts).unwrap();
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

fn assert_files(dir: &std::path::Path, names: &[&str]) {
    for f in names {
        let len = std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 500, "{f} has {len} bytes");
    }
}

#[test]
fn extension_section_legend_and_theorem_with_d_plus() {
    let dir = tmp("c5");
    let cert = synthetic_certificate_c5(8);
    let opts = ReportOptions {
        samples: 6,
        steps: 150,
        reference: false,
        ..Default::default()
    };
    let out = write_report(&compact(&cert), &dir, &opts).unwrap();
    assert!(out.warnings.is_empty(), "{:?}", out.warnings);
    assert_files(
        &dir,
        &[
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
        ],
    );
    let md = std::fs::read_to_string(&out.markdown).unwrap();
    for s in [
        "## The extension (C5)",
        "extension_layers = **2**",
        "| layers | reach leaves | volume | cumulative |",
        "| all |",
        "certified D⁺ = D ∪ reach leaves",
        "**Frontier left unproved:**",
        "Why it stopped: `layer limit`",
        "Every initial state in D⁺ = D ∪ (the C5 reach leaves)",
        "the witness input of the leaf of lowest layer containing x",
        "extension_layers + ⌈(ω2−ω1)/δω⌉ + ⌈(c2−c1)/δν⌉ = 2 + ",
        "D⁺ covers at least",
        "| C5 | extension: reach leaves map into D or a lower layer |",
        "| extension_layers | 2 |",
        "extension steps reached D or a strictly lower layer",
        "C5 reach leaves outside the proved parts of D by layer",
        "x̂ = x* = (0, 0)",
    ] {
        assert!(md.contains(s), "missing {s:?}");
    }
    // The per-layer rows match the tree.
    let reach = leaf_boxes(cert.conditions.c5.as_ref().unwrap());
    for k in [1u32, 2] {
        let n = reach
            .iter()
            .filter(|(_, l)| l.t == dosverify::schema::LeafKind::Reach && l.k == Some(k))
            .count();
        assert!(md.contains(&format!("| {k} | {n} | ")), "layer {k}: {n}");
    }
    let svg = std::fs::read_to_string(dir.join("figures/dos.svg")).unwrap();
    for s in ["C5 layer 1", "C5 layer 2", "neural estimate boundary"] {
        assert!(svg.contains(s), "legend misses {s}");
    }
    let cj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("controller.json")).unwrap())
            .unwrap();
    // The compact tables: the C5 tree, and leaf rows with layers 1 and 2.
    assert_eq!(cj["format"], "dosverify-controller-tables");
    assert!(!cj["trees"]["c5"]["tree"].as_str().unwrap().is_empty());
    let layers: std::collections::BTreeSet<u64> = cj["leaves"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r[2].as_u64().unwrap())
        .collect();
    assert!(layers.contains(&1) && layers.contains(&2), "{layers:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn many_layers_are_shaded_in_bands() {
    // Six layers on a finer tree: the figure groups them (⌈6/8⌉ = 1 layer per band) and a
    // relabelled certificate with 37 layers uses bands of 5.
    let dir = tmp("bands");
    let mut cert = with_extension(synthetic_certificate(8), 14, 6);
    assert_eq!(cert.theorem.extension_layers, 6);
    // Spread the layers: k ↦ 6k + 1 (layers 7, 13, …, 37).
    for n in cert.conditions.c5.as_mut().unwrap().nodes.iter_mut() {
        if let dosverify::schema::Node::Leaf(l) = n {
            if let Some(k) = std::sync::Arc::make_mut(l).k.as_mut() {
                *k = 6 * *k + 1;
            }
        }
    }
    cert.theorem.extension_layers = 37;
    let opts = ReportOptions {
        samples: 2,
        steps: 60,
        reference: false,
        ..Default::default()
    };
    let out = write_report(&compact(&cert), &dir, &opts).unwrap();
    let md = std::fs::read_to_string(&out.markdown).unwrap();
    assert!(md.contains("(bands of 5 layers, as shaded in the DOS figure)"));
    assert!(
        md.contains("| 1–5 | 0 | 0.00 % |"),
        "empty bands are listed"
    );
    assert!(md.contains("| 36–37 |"));
    let svg = std::fs::read_to_string(dir.join("figures/dos.svg")).unwrap();
    assert!(svg.contains("C5 layers 6–10"), "legend names the bands");
    assert!(
        !svg.contains("C5 layers 1–5"),
        "only drawn bands are in the legend"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn systems_without_inputs_are_reported_as_domains_of_attraction() {
    let dir = tmp("doa");
    let cert = autonomous_certificate_c5(8);
    let opts = ReportOptions {
        samples: 4,
        steps: 150,
        ..Default::default()
    };
    let out = write_report(&compact(&cert), &dir, &opts).unwrap();
    assert!(out.warnings.is_empty(), "{:?}", out.warnings);
    assert_files(
        &dir,
        &[
            "report.html",
            "report.md",
            "controller.json",
            "trajectories.csv",
            "figures/dos.svg",
            "figures/dos.png",
            "figures/norms.svg",
            "figures/norms.png",
        ],
    );
    assert!(!dir.join("figures/inputs.svg").exists());
    assert!(!dir.join("figures/inputs.png").exists());
    let md = std::fs::read_to_string(&out.markdown).unwrap();
    for s in [
        "**no inputs**",
        "x+ = f(x)",
        "**Claim (domain of attraction).** Every state of D⁺",
        "converges to x̂ = x* = (0, 0)",
        "is an inner estimate of the domain of attraction of x̂",
        "No inputs figure: the system has no inputs",
        "## The extension (C5)",
        "the dynamics map, as a whole",
        "reference DOA estimate",
    ] {
        assert!(md.contains(s), "missing {s:?}");
    }
    for s in [
        "| K |",
        "switching controller —",
        "inputs in U =",
        "figures/inputs.png",
    ] {
        assert!(!md.contains(s), "unexpected {s:?}");
    }
    let html = std::fs::read_to_string(&out.html).unwrap();
    assert_eq!(html.matches("<svg").count(), 2, "dos and norms inlined");
    let svg = std::fs::read_to_string(dir.join("figures/dos.svg")).unwrap();
    assert!(svg.contains("Domain of attraction estimates"));
    let csv = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    assert!(csv.starts_with("traj,k,x1,x2,mode,nu,omega\n"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn krawczyk_centre_box_is_named() {
    let dir = tmp("krawczyk");
    let mut cert = synthetic_certificate(6);
    cert.theorem.fixed_point = dosverify::schema::FixedPoint::Krawczyk {
        y: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
    };
    cert.theorem.centre = vec![[-1e-9, 1e-9], [-2e-9, 2e-9]];
    let opts = ReportOptions {
        samples: 2,
        steps: 60,
        reference: false,
        ..Default::default()
    };
    let out = write_report(&compact(&cert), &dir, &opts).unwrap();
    let md = std::fs::read_to_string(&out.markdown).unwrap();
    assert!(
        md.contains(
            "steered to the unique equilibrium x̂ of the closed loop in B̂ = [-1.0000e-9, 1.0000e-9] × [-2.0000e-9, 2.0000e-9] (width 4.0000e-9)"
        ),
        "{md}"
    );
    assert!(md.contains("Krawczyk test proves"));
    assert!(md.contains("centre box: holds the unique equilibrium x̂ (Krawczyk)"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The report's `controller.json` (the compact tables, streamed) is no larger than the
/// certificate, on every golden certificate.
#[test]
fn controller_json_is_no_larger_than_the_certificate() {
    let mut checked = 0;
    for name in ["paper_2d", "paper_3d", "pendulum_upright", "vdp_reversed"] {
        let path = std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/certs"))
            .join(format!("{name}.cert.json"));
        let cert = dosverify::partition::read_cert(&path).unwrap();
        let dir = std::env::temp_dir().join(format!("use_report_cj_{}_{name}", std::process::id()));
        let opts = ReportOptions {
            cert_name: path.display().to_string(),
            cert_file: Some(path.clone()),
            samples: 2,
            steps: 50,
            reference: false,
            ..Default::default()
        };
        write_report(&cert, &dir, &opts).unwrap();
        let cert_len = std::fs::metadata(&path).unwrap().len();
        let text = std::fs::read_to_string(dir.join("controller.json")).unwrap();
        assert!(
            text.len() as u64 <= cert_len,
            "{name}: controller.json {} B > certificate {cert_len} B",
            text.len()
        );
        // It names the file it was read off, and holds the C4 tree node for node.
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(
            v["certificate_sha256"].as_str().unwrap(),
            dosverify::export::sha256_file(&path).unwrap()
        );
        let mut nodes = 0;
        dosverify_check::nodes::decode_tree(v["trees"]["c4"]["tree"].as_str().unwrap(), |_| {
            nodes += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!(nodes, cert.conditions.c4.node_count());
        std::fs::remove_dir_all(&dir).ok();
        checked += 1;
    }
    assert_eq!(checked, 4);
}
