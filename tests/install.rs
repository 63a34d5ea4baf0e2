//! The installed tool's self-description and version pinning through `dosverify`: `--version`
//! names the tool, the schema versions and the checker; `deps` is `scripts/deps.sh` (the one
//! list) compiled in; `check` (plain and `--junit`) refuses an unknown schema with exit 2 naming
//! both versions and warns on a certificate of a newer tool; `diff` warns on such a NEW.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dosverify(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
        .args(args)
        .output()
        .expect("dosverify runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn version_names_tool_schemas_and_checker() {
    let o = dosverify(&["--version"]);
    assert!(o.status.success());
    let s = stdout(&o);
    let v = env!("CARGO_PKG_VERSION");
    assert!(s.starts_with(&format!("dosverify {v}\n")), "{s}");
    assert!(
        s.contains("certificates: writes schema_version 3; reads 2 and 3"),
        "{s}"
    );
    assert!(
        s.contains("models: writes and reads schema_version 1"),
        "{s}"
    );
    assert!(s.contains(&format!(
        "checker: dosverify-check {v} (reads certificate schema_version 2 and 3"
    )));
}

#[test]
fn deps_is_the_script() {
    let script = std::fs::read_to_string(root().join("scripts/deps.sh")).unwrap();
    let o = dosverify(&["deps", "--script"]);
    assert!(o.status.success());
    assert_eq!(stdout(&o), script);
    let list = |args: &[&str]| {
        let mut cmd = Command::new("bash");
        cmd.arg(root().join("scripts/deps.sh")).args(args);
        String::from_utf8(cmd.output().unwrap().stdout).unwrap()
    };
    for args in [&["--list"][..], &["--runtime", "--list"]] {
        let mut a = vec!["deps"];
        a.extend_from_slice(args);
        let o = dosverify(&a);
        assert!(o.status.success());
        assert_eq!(stdout(&o), list(args));
        assert!(stdout(&o).lines().count() >= 5);
    }
    // The build packages are installed wherever this test is built (make test runs deps.sh).
    let o = dosverify(&["deps"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("build system packages present"));
    let o = dosverify(&["deps", "--list", "--install"]);
    assert_eq!(o.status.code(), Some(2), "clap refuses the conflict");
}

/// The 2-D golden certificate with its top-level fields changed (outside the model hash).
fn tampered(dir: &Path, name: &str, schema: u64, tool: &str) -> PathBuf {
    let mut v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("certs/paper_2d.cert.json")).unwrap(),
    )
    .unwrap();
    v["schema_version"] = schema.into();
    v["tool_version"] = tool.into();
    let p = dir.join(name);
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

#[test]
fn check_and_diff_pin_versions() {
    let dir = std::env::temp_dir().join(format!("dosverify-install-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let v = env!("CARGO_PKG_VERSION");

    let unknown = tampered(&dir, "v4.json", 4, "0.3.0");
    let junit = dir.join("v4.junit.xml");
    for args in [
        vec!["check", unknown.to_str().unwrap()],
        vec![
            "check",
            unknown.to_str().unwrap(),
            "--junit",
            junit.to_str().unwrap(),
        ],
    ] {
        let o = dosverify(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(
            e.contains("schema_version 4 is unknown to this checker, written by dosverify 0.3.0")
                && e.contains(&format!("dosverify-check {v} reads schema_version 2 and 3")),
            "{e}"
        );
    }
    assert!(std::fs::read_to_string(&junit)
        .unwrap()
        .contains("<failure"));

    let newer = tampered(&dir, "newer.json", 2, "42.0.0");
    let o = dosverify(&["check", newer.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).starts_with("ACCEPTED"));
    assert!(stderr(&o).contains("warning: the certificate was written by dosverify 42.0.0"));
    let o = dosverify(&[
        "check",
        newer.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert!(stderr(&o).contains("42.0.0"));

    let golden = root().join("certs/paper_2d.cert.json");
    let o = dosverify(&[
        "diff",
        golden.to_str().unwrap(),
        newer.to_str().unwrap(),
        "--checked",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning: NEW") && stderr(&o).contains("42.0.0"));
    std::fs::remove_dir_all(&dir).ok();
}
