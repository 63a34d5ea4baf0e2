//! Version pinning through the checker's command line: a certificate written by a newer tool
//! than the checker is checked as usual with a warning on stderr (same verdict, same exit
//! status); a schema version the checker does not know is refused with exit 2, and the message
//! names the certificate's schema version, the one the checker reads and both tool versions.

mod common;

use common::tiny_cert;
use dosverify_check::version::CHECKER_VERSION;
use std::path::PathBuf;
use std::process::Command;

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dosverify-pin-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run the checker binary on `v` written to a file: (exit code, stdout, stderr).
fn run(d: &std::path::Path, name: &str, v: &serde_json::Value) -> (i32, String, String) {
    let p = d.join(name);
    std::fs::write(&p, v.to_string()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_dosverify-check"))
        .arg(&p)
        .output()
        .expect("run dosverify-check");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_newer_tool_is_a_warning_and_keeps_the_verdict() {
    let d = dir("newer");
    let mut base = serde_json::to_value(tiny_cert()).unwrap();
    base["tool_version"] = CHECKER_VERSION.into();
    let (rc, out, err) = run(&d, "same.json", &base);
    assert_eq!(rc, 0, "{out}{err}");
    assert!(
        out.starts_with("ACCEPTED") && !err.contains("warning"),
        "{err}"
    );

    // `tool_version` is outside the model hash: the tampered file still verifies.
    let mut v = base.clone();
    v["tool_version"] = "99.1.0".into();
    let (rc, out, err) = run(&d, "newer.json", &v);
    assert_eq!(rc, 0, "{out}{err}");
    assert!(out.starts_with("ACCEPTED"), "{out}");
    assert!(
        err.contains("warning:") && err.contains("99.1.0") && err.contains(CHECKER_VERSION),
        "{err}"
    );
    // The report on stdout is unchanged; `--json` carries the warning.
    assert!(!out.contains("99.1.0"));
    let rep = dosverify_check::check_file(&d.join("newer.json")).unwrap();
    assert_eq!(rep.warnings.len(), 1);
    assert!(rep.to_json().contains("\"warnings\""));

    // Not a version at all: the checker cannot tell, so it warns.
    v["tool_version"] = "nightly".into();
    let (rc, _, err) = run(&d, "nightly.json", &v);
    assert_eq!(rc, 0);
    assert!(err.contains("not a semantic version"), "{err}");

    // A pre-release of the checker's own version is older: no warning.
    v["tool_version"] = format!("{CHECKER_VERSION}-rc.1").into();
    let (rc, _, err) = run(&d, "older.json", &v);
    assert_eq!(rc, 0);
    assert!(!err.contains("warning"), "{err}");

    // A rejected certificate of a newer tool: exit 1 (the verdict) and the warning.
    let mut bad = v.clone();
    bad["tool_version"] = "1.0.0".into();
    bad["theorem"]["delta_omega"] = 0.6.into();
    let (rc, out, err) = run(&d, "bad.json", &bad);
    assert_eq!(rc, 1, "{out}");
    assert!(
        out.starts_with("REJECTED") && err.contains("dosverify 1.0.0"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn an_unknown_schema_is_exit_2_naming_both_versions() {
    let d = dir("schema");
    for (schema, tool) in [(4u64, "0.3.0"), (0, "0.0.1"), (17, "5.0.0")] {
        let mut v = serde_json::to_value(tiny_cert()).unwrap();
        v["schema_version"] = schema.into();
        v["tool_version"] = tool.into();
        let (rc, out, err) = run(&d, "unknown.json", &v);
        assert_eq!(rc, 2, "schema {schema}: {out}{err}");
        assert!(out.is_empty(), "{out}");
        assert!(
            err.contains(&format!("schema_version {schema} is unknown"))
                && err.contains("reads schema_version 2 and 3")
                && err.contains(tool)
                && err.contains(CHECKER_VERSION),
            "{err}"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn version_names_the_checker_and_its_schema() {
    let out = Command::new(env!("CARGO_BIN_EXE_dosverify-check"))
        .arg("--version")
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains(CHECKER_VERSION) && s.contains("schema_version 2 and 3"),
        "{s}"
    );
}
