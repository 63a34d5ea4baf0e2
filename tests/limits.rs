//! Hostile counts and sizes for the tool (issue 27): a certificate whose only top-layer C5 leaf
//! claims layer 2^28 or 2^32 − 1 (every claim still true) goes through `check`, `diff`,
//! `report` and `simulate` in bounded memory (each run under a 1.5 GB address-space limit); a
//! system of 100 000 states or with an oversized expression is refused by `system` and
//! `certify` with exit 2 naming the file and the field, before anything is sized by it.

use dosverify::schema::{Certificate, Node};
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/certs/paper_2d.cert.json");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dosverify-limits-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// `dosverify ARGS` under `ulimit -v` (KB): (exit code, stdout, stderr, seconds).
fn run_limited(kb: u64, args: &[&str]) -> (Option<i32>, String, String, f64) {
    let t = Instant::now();
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {kb} && exec \"$@\""))
        .arg("sh")
        .arg(env!("CARGO_BIN_EXE_dosverify"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        t.elapsed().as_secs_f64(),
    )
}

/// The golden certificate with its only leaf of the top layer at layer `k` and the counts naming
/// the layer changed to match.
fn with_top_layer(k: u32) -> Certificate {
    let mut c: Certificate =
        serde_json::from_str(&std::fs::read_to_string(GOLDEN).unwrap()).unwrap();
    let top = c.theorem.extension_layers;
    let mut moved = 0;
    for nd in c.conditions.c5.as_mut().unwrap().nodes.iter_mut() {
        if let Node::Leaf(l) = nd {
            if l.k == Some(top) {
                std::sync::Arc::make_mut(l).k = Some(k);
                moved += 1;
            }
        }
    }
    assert_eq!(moved, 1);
    c.theorem.extension_layers = k;
    c.summary.extension.as_mut().unwrap().layers = k;
    c
}

const LIMIT_KB: u64 = 1_500_000;

#[test]
fn huge_layer_numbers_pass_check_diff_report_and_simulate_in_bounded_memory() {
    let mut runs = 0;
    // The limit must let the golden file through, or it proves nothing.
    let (code, out, err, _) = run_limited(LIMIT_KB, &["check", GOLDEN]);
    assert_eq!(code, Some(0), "golden: {out}{err}");
    for k in [1u32 << 28, u32::MAX] {
        let p = scratch(&format!("layer{k}.json"));
        std::fs::write(&p, serde_json::to_string(&with_top_layer(k)).unwrap()).unwrap();
        let ps = p.to_str().unwrap();
        let rep = scratch(&format!("report{k}"));
        let cases: [Vec<&str>; 4] = [
            vec!["check", ps],
            vec!["diff", GOLDEN, ps],
            vec!["report", ps, "-o", rep.to_str().unwrap(), "--no-reference"],
            vec!["simulate", ps],
        ];
        for args in &cases {
            let (code, out, err, secs) = run_limited(LIMIT_KB, args);
            eprintln!("layer {k}, {}: exit {code:?} in {secs:.2} s", args[0]);
            // Every claim is still true: accepted, no gate, a report, a simulation.
            assert_eq!(code, Some(0), "layer {k}, {args:?}: {out}{err}");
            assert!(secs < 60.0, "layer {k}, {args:?}: {secs:.1} s");
            runs += 1;
        }
        std::fs::remove_file(&p).ok();
        std::fs::remove_dir_all(&rep).ok();
    }
    assert_eq!(runs, 8);
}

#[test]
fn a_mistyped_leaf_field_is_named_by_check_and_diff() {
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(GOLDEN).unwrap()).unwrap();
    // A reach row of C5's leaf table (schema 3).
    let rows = c["conditions"]["c5"]["leaves"].as_array_mut().unwrap();
    let i = (0..rows.len()).find(|&j| rows[j]["t"] == "reach").unwrap();
    rows[i]["s"] = serde_json::json!(-1);
    let p = scratch("s_neg.json");
    std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
    let ps = p.to_str().unwrap();
    let at = format!("conditions.c5.leaves[{i}].s");
    let mut checked = 0;
    for args in [vec!["check", ps], vec!["diff", GOLDEN, ps]] {
        let (code, out, err, _) = run_limited(LIMIT_KB, &args);
        assert_eq!(code, Some(2), "{args:?}: {out}{err}");
        assert!(
            err.contains(&at) && err.contains("found -1"),
            "{args:?}: {err}"
        );
        checked += 1;
    }
    assert_eq!(checked, 2);
    std::fs::remove_file(&p).ok();
}

/// A system of `n` states and one input (`x_i+ = x_i + u`), as a JSON value.
fn big_system(n: usize) -> serde_json::Value {
    let states: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
    let dynamics: Vec<String> = states.iter().map(|s| format!("0.5*{s} + u")).collect();
    serde_json::json!({
        "name": "big",
        "states": states,
        "inputs": ["u"],
        "dynamics": dynamics,
        "input_box": [[-1.0, 1.0]],
        "domain": vec![[-1.0, 1.0]; n],
    })
}

#[test]
fn a_100000_state_system_is_refused_by_system_and_certify_before_allocating() {
    let n = 100_000;
    let sys = big_system(n);
    let sp = scratch("big.system.json");
    std::fs::write(&sp, serde_json::to_string(&sys).unwrap()).unwrap();
    // A model file around it (the rest need not be consistent: the limit comes first).
    let model = serde_json::json!({
        "format": "dosverify-model", "schema_version": 1, "tool_version": "test",
        "system": sys,
        "alpha": {"kind": "nu", "scale": 1.0},
        "baseline": {"design": "sdp", "p": [[1.0]], "k": [[0.0]], "c1": 1.0, "kappa": 0.5,
                     "c2": 1.0, "delta_nu": 0.1},
        "embedding": "hyper-interval",
        "network": {"layers": [{"weights": [[0.0, 0.0]], "biases": [0.0]}]},
        "training": {},
    });
    let mp = scratch("big.model.json");
    std::fs::write(&mp, serde_json::to_string(&model).unwrap()).unwrap();
    let cert = scratch("big.cert.json");
    let mut checked = 0;
    for (args, field) in [
        (vec!["system", sp.to_str().unwrap()], "field `states`"),
        (
            vec![
                "certify",
                mp.to_str().unwrap(),
                "-o",
                cert.to_str().unwrap(),
                "--quiet",
            ],
            "field `system.states`",
        ),
    ] {
        let (code, out, err, secs) = run_limited(LIMIT_KB, &args);
        eprintln!("{}: exit {code:?} in {secs:.2} s", args[0]);
        assert_eq!(code, Some(2), "{args:?}: {out}{err}");
        assert!(
            err.contains(args[1])
                && err.contains(field)
                && err.contains("n + m = 100001 exceeds the limit of 10"),
            "{args:?}: {err}"
        );
        assert!(secs < 30.0, "{args:?}: {secs:.1} s");
        checked += 1;
    }
    assert_eq!(checked, 2);
    assert!(!cert.exists());
    // At the limit the dimension is no objection (9 states + 1 input).
    let ok = scratch("nine.system.json");
    std::fs::write(&ok, serde_json::to_string(&big_system(9)).unwrap()).unwrap();
    let (code, out, err, _) = run_limited(LIMIT_KB, &["system", ok.to_str().unwrap()]);
    assert!(!err.contains("exceeds the limit"), "{out}{err}");
    eprintln!("9 states + 1 input: exit {code:?}");
    for p in [sp, mp, ok] {
        std::fs::remove_file(p).ok();
    }
}

#[test]
fn an_expression_beyond_the_checkers_size_limit_is_refused_naming_the_field() {
    let mut sys = big_system(2);
    let long = format!("0.5*x0 + u{}", " ".repeat(dosverify::expr::MAX_EXPR_LEN));
    sys["dynamics"][1] = serde_json::json!(long);
    let p = scratch("long.system.json");
    std::fs::write(&p, serde_json::to_string(&sys).unwrap()).unwrap();
    let (code, out, err, _) = run_limited(LIMIT_KB, &["system", p.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(
        err.contains(p.to_str().unwrap())
            && err.contains("field `dynamics[1]`")
            && err.contains("expression limit of 16777216 bytes"),
        "{err}"
    );
    std::fs::remove_file(p).ok();
}

/// `run` under a low address-space cap (700 MB, `ulimit -v`): the memory budgets are derived from
/// the cap (`settings::default_memory_mb` reads `RLIMIT_AS`), so the run ends with exit 0 (or 1
/// with a message), never with an out-of-memory abort (exit 134, "memory allocation … failed").
#[test]
fn run_under_a_low_address_space_cap_ends_with_a_verdict() {
    let out = scratch("run_capped");
    let sys = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/paper_2d.json");
    let (code, stdout, err, secs) = run_limited(
        700_000,
        &[
            "run",
            sys,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--time-budget",
            "45",
        ],
    );
    eprintln!("run under 700 MB: exit {code:?} in {secs:.1} s");
    assert!(
        !err.contains("memory allocation") && matches!(code, Some(0) | Some(1)),
        "exit {code:?}: {stdout}{err}"
    );
    if code == Some(0) {
        assert!(stdout.contains("checker           ACCEPTED"), "{stdout}");
        let cert = std::fs::metadata(out.join("cert.json")).unwrap().len();
        let cj = std::fs::metadata(out.join("report/controller.json"))
            .unwrap()
            .len();
        assert!(cj <= cert, "controller.json {cj} B > certificate {cert} B");
    } else {
        assert!(!err.trim().is_empty(), "exit 1 without a message");
    }
    std::fs::remove_dir_all(&out).ok();
}
