//! Bad system files give clear errors (file and field named, exit code 2, no panic); good ones
//! print the linearization the issue specifies.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

fn write(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dosverify-sysinput-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const GOOD: &str = r#"{
  "name": "t", "states": ["x1", "x2"], "inputs": ["u"], "params": {"dt": 0.1},
  "dynamics": ["x1 + dt*x2", "x2 + dt*(x1 + x1^3 + x2 + u)"],
  "input_box": [[-0.5, 0.5]], "domain": [[-1, 1], [-1, 1]]
}"#;

fn expect_bad(name: &str, text: &str, needles: &[&str]) {
    let p = write(name, text);
    let out = bin().arg("system").arg(&p).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{name}: exit code, stderr: {err}"
    );
    assert!(err.contains(name), "{name}: file not named in: {err}");
    for n in needles {
        assert!(err.contains(n), "{name}: expected '{n}' in: {err}");
    }
    assert!(!err.contains("panicked"), "{name}: panic: {err}");
}

#[test]
fn paper_2d_linearization() {
    let out = bin()
        .args(["system", "examples/paper_2d.json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("A = [[1, 0.1], [0.1, 1.1]]"), "{s}");
    assert!(s.contains("B = [[0, 0.1]]ᵀ"), "{s}");
    assert!(s.contains("0.9382") && s.contains("1.1618"), "{s}");
    assert!(
        s.contains("unstable") && s.contains("is stabilizable"),
        "{s}"
    );
}

#[test]
fn json_output_parses() {
    let out = bin()
        .args(["system", "examples/paper_3d.json", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["n"], 3);
    assert_eq!(v["stabilizable"], true);
}

#[test]
fn bad_inputs_are_named() {
    expect_bad(
        "unknown_key.json",
        &GOOD.replace("\"name\"", "\"colour\": 1, \"name\""),
        &["colour"],
    );
    expect_bad(
        "parse.json",
        &GOOD.replace("x1 + dt*x2", "x1 + * x2"),
        &["dynamics[0]", "column 6", "^"],
    );
    expect_bad(
        "unknown_name.json",
        &GOOD.replace("x1 + dt*x2", "x1 + y"),
        &["dynamics[0]", "unknown name 'y'"],
    );
    expect_bad(
        "arity.json",
        &GOOD.replace("x1 + dt*x2", "max(x1) + x2"),
        &["dynamics[0]", "takes 2"],
    );
    expect_bad(
        "divzero.json",
        &GOOD.replace("x1 + dt*x2", "x1/0"),
        &["dynamics[0]", "division by the literal zero"],
    );
    expect_bad(
        "empty_box.json",
        &GOOD.replace("[[-0.5, 0.5]]", "[[0.5, -0.5]]"),
        &["input_box[0]", "empty"],
    );
    expect_bad(
        "count.json",
        &GOOD.replace("[[-1, 1], [-1, 1]]", "[[-1, 1]]"),
        &["domain", "2 states"],
    );
    expect_bad(
        "dyn_count.json",
        &GOOD.replace("\"x1 + dt*x2\", ", ""),
        &["dynamics", "2 states"],
    );
    expect_bad(
        "not_equilibrium.json",
        &GOOD.replace("x1 + dt*x2", "x1 + dt*x2 + 0.5"),
        &["equilibrium", "differs"],
    );
    expect_bad(
        "eq_outside.json",
        &GOOD.replace(
            "\"domain\"",
            "\"equilibrium\": {\"x\": [1, 0], \"u\": [0]}, \"domain\"",
        ),
        &["equilibrium.x[0]", "interior"],
    );
    expect_bad("syntax.json", "{ \"name\": ", &["EOF"]);
    expect_bad(
        "dup.json",
        &GOOD.replace("[\"u\"]", "[\"x1\"]"),
        &["inputs[0]", "twice"],
    );
    let missing = bin()
        .args(["system", "/nonexistent/sys.json"])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/sys.json"));
}
