//! Bad system files give clear errors (file and field named, exit code 2, no panic); good ones
//! print the linearization the issue specifies. Hostile inputs (huge expressions, deep nesting,
//! duplicate keys) in system, model and certificate files read by the tool: exit 0 or a clean
//! exit 2 naming the file, the field and the column or key, never a crash.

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

/// The 2-D system with `dynamics[0]` = `x1 + dt*x2 + 0*x2 + …` (`terms` terms in all): the same
/// function, as a sum of the length generated dynamics reach.
fn long_sum(terms: usize) -> String {
    format!("x1 + dt*x2{}", " + 0*x2".repeat(terms - 2))
}

fn nested(depth: usize) -> String {
    format!("{}x1 + dt*x2{}", "(".repeat(depth), ")".repeat(depth))
}

fn certs_file(name: &str) -> String {
    std::fs::read_to_string(format!("{}/certs/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Run the tool, expect exit 2 and every needle in stderr (and no panic or abort).
fn expect_input_error(args: &[&str], needles: &[&str]) {
    let out = bin().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{args:?}: exit code, stderr: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "{args:?}: expected '{n}' in: {err}");
    }
    assert!(
        !err.contains("panicked") && !err.contains("overflow"),
        "{err}"
    );
}

#[test]
fn long_sums_are_fine() {
    for terms in [1_200, 100_000] {
        let name = format!("sum{terms}.json");
        let p = write(&name, &GOOD.replace("x1 + dt*x2", &long_sum(terms)));
        let t = std::time::Instant::now();
        let out = bin().arg("system").arg(&p).output().unwrap();
        let secs = t.elapsed().as_secs_f64();
        let so = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{terms} terms: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // Still the paper's system: same linearization, and the input enters once, affinely.
        assert!(so.contains("A = [[1, 0.1], [0.1, 1.1]]"), "{so}");
        assert!(so.contains("hull exact"), "{so}");
        eprintln!("dosverify system, {terms}-term dynamics[0]: {secs:.3} s");
        assert!(secs < 20.0, "{terms} terms took {secs} s");
    }
}

#[test]
fn deep_nesting_is_a_clean_error() {
    expect_bad(
        "nested.json",
        &GOOD.replace("x1 + dt*x2", &nested(10_000)),
        &["dynamics[0]", "column 1001", "nesting deeper than 1000"],
    );
    // Within the limit it works (and is the same system).
    let p = write("nested_ok.json", &GOOD.replace("x1 + dt*x2", &nested(1000)));
    let out = bin().arg("system").arg(&p).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The same expression inside a model file: `certify` names the model file and the field.
    let mut model: serde_json::Value =
        serde_json::from_str(&certs_file("paper_2d.model.json")).unwrap();
    model["system"]["dynamics"][0] = nested(10_000).into();
    let p = write("nested.model.json", &serde_json::to_string(&model).unwrap());
    let o = write("nested.cert.json", "");
    expect_input_error(
        &[
            "certify",
            p.to_str().unwrap(),
            "-o",
            o.to_str().unwrap(),
            "--quiet",
        ],
        &[
            p.to_str().unwrap(),
            "model.system.dynamics[0]",
            "column 1001",
            "nesting deeper than 1000",
        ],
    );
}

/// Insert `extra` right after the first `"{key}":{` (or `"{key}": {`) of `text`, which gives
/// that object a second member of the same name when `extra` repeats one.
fn insert_after(text: &str, key: &str, extra: &str) -> String {
    for pat in [format!("\"{key}\":{{"), format!("\"{key}\": {{")] {
        if let Some(i) = text.find(&pat) {
            let at = i + pat.len();
            return format!("{}{extra}{}", &text[..at], &text[at..]);
        }
    }
    panic!("no object {key} in the text");
}

#[test]
fn duplicate_keys_are_errors() {
    // A system file: a top-level key twice, and a key twice inside `params`.
    let sys = GOOD.replacen("{", "{\"dynamics\": [\"x1\", \"x2\"],", 1);
    expect_bad(
        "dup_key.json",
        &sys,
        &["field `dynamics`", "duplicate key `dynamics`"],
    );
    expect_bad(
        "dup_param.json",
        &GOOD.replace("{\"dt\": 0.1}", "{\"dt\": 0.1, \"dt\": 5}"),
        &["field `params.dt`", "duplicate key `dt`"],
    );
    // A model file: a key twice in the embedded system (the parent of `dynamics`).
    let model = insert_after(
        &certs_file("paper_2d.model.json"),
        "system",
        "\"dynamics\": [\"x1\", \"x2\"], ",
    );
    let p = write("dup.model.json", &model);
    let o = write("dup.cert.json", "");
    expect_input_error(
        &[
            "certify",
            p.to_str().unwrap(),
            "-o",
            o.to_str().unwrap(),
            "--quiet",
        ],
        &[
            p.to_str().unwrap(),
            "field `system.dynamics`",
            "duplicate key `dynamics`",
        ],
    );
    // A certificate, read by the tool's own readers (simulate) and by `check` (the checker).
    let cert = insert_after(
        &certs_file("paper_2d.cert.json"),
        "theorem",
        "\"omega2\": 2.5, ",
    );
    let p = write("dup_theorem.cert.json", &cert);
    expect_input_error(
        &["simulate", p.to_str().unwrap()],
        &[
            p.to_str().unwrap(),
            "field `theorem.omega2`",
            "duplicate key `omega2`",
        ],
    );
    expect_input_error(
        &["check", p.to_str().unwrap()],
        &[
            p.to_str().unwrap(),
            "theorem.omega2",
            "duplicate key `omega2`",
        ],
    );
    let cert = insert_after(
        &certs_file("paper_2d.cert.json"),
        "summary",
        "\"conditions\": {}, ",
    );
    let p = write("dup_summary.cert.json", &cert);
    expect_input_error(
        &["check", p.to_str().unwrap()],
        &["summary.conditions", "duplicate key `conditions`"],
    );
}

/// Every bundled example loads as a system and its `baseline` and `certification` sections are
/// valid settings (counted, so an emptied directory fails).
#[test]
fn every_bundled_example_is_a_valid_system_file() {
    use dosverify::settings::{BaselineSettings, CertifySettings};
    let mut checked = 0;
    let mut paths: Vec<_> = std::fs::read_dir("examples")
        .expect("examples/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    for p in &paths {
        let file = p.display().to_string();
        let sys = dosverify::system::System::load(p);
        assert!(sys.is_ok(), "{file}: {:?}", sys.err());
        let text = std::fs::read_to_string(p).expect("readable");
        let spec: dosverify::schema::SystemSpec = serde_json::from_str(&text).expect("parses");
        BaselineSettings::from_spec(&spec, &file).unwrap_or_else(|e| panic!("{file}: {e}"));
        let cs: CertifySettings =
            dosverify::error::parse_section(spec.certification.as_ref(), &file, "certification")
                .unwrap_or_else(|e| panic!("{file}: {e}"));
        cs.validate_for(&file, &spec.domain)
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        checked += 1;
    }
    assert!(checked >= 9, "only {checked} examples checked");
}
