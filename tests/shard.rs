//! Sharded certification end to end, every step a separate process as in a Slurm job array:
//! `certify MODEL --plan`, `certify MODEL --plan PLAN --shard i/N` (the shards of a round run
//! concurrently), `merge PLAN PARTS` (exit 3 and the next plan while ω2 shrinks, exit 0 and the
//! certificate at the end). The merged certificate is byte-identical to the single-process
//! `certify` for N = 1, 3, 4 (the plans of every round too), and ACCEPTED by the independent
//! checker; the collapse of every band (ω1 lowered with ω2, the fallback to D = E_c2) goes
//! through the rounds alike; bad shard strings, parts of another plan, missing and duplicate
//! parts are exit 2 naming the file or flag, never a panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const MODEL: &str = "certs/paper_2d.model.json";

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dosverify-shard-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("dosverify runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "panic: {err}");
    out
}

fn ok(cmd: &mut Command) -> Output {
    let out = run(cmd);
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Exit 2 with every needle in stderr.
fn bad(cmd: &mut Command, needles: &[&str]) {
    let out = run(cmd);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{cmd:?}: exit code, stderr: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "{cmd:?}: expected '{n}' in: {err}");
    }
}

fn single(model: &Path, out: &Path, extra: &[&str]) -> Vec<u8> {
    ok(bin()
        .args(["certify", "--quiet"])
        .arg(model)
        .arg("-o")
        .arg(out)
        .args(extra));
    std::fs::read(out).unwrap()
}

fn plan(model: &Path, out: &Path, extra: &[&str]) {
    ok(bin()
        .args(["certify", "--quiet"])
        .arg(model)
        .args(["--plan", "-o"])
        .arg(out)
        .args(extra));
}

/// The shards of one round as concurrent processes; returns the part files.
fn shards(model: &Path, plan: &Path, n: usize, d: &Path, round: usize) -> Vec<PathBuf> {
    let parts: Vec<PathBuf> = (0..n)
        .map(|i| d.join(format!("r{round}_part_{i}.json")))
        .collect();
    let children: Vec<_> = parts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            bin()
                .args(["certify", "--quiet"])
                .arg(model)
                .arg("--plan")
                .arg(plan)
                .args(["--shard", &format!("{i}/{n}"), "-o"])
                .arg(p)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("shard starts")
        })
        .collect();
    for c in children {
        let out = c.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "shard failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    parts
}

/// Rounds of shards and merges until the merge writes the certificate. Returns the certificate
/// bytes and the plan bytes of every round.
fn sharded(model: &Path, first_plan: &Path, n: usize, d: &Path) -> (Vec<u8>, Vec<Vec<u8>>) {
    let cert = d.join(format!("cert_{n}.json"));
    let mut plan = first_plan.to_path_buf();
    let mut plans = vec![std::fs::read(&plan).unwrap()];
    for round in 1..=12 {
        let parts = shards(model, &plan, n, d, round);
        let next = d.join(format!("plan_{n}_{}.json", round + 1));
        let out = run(bin()
            .args(["merge", "--quiet"])
            .arg(&plan)
            .args(&parts)
            .arg("-o")
            .arg(&cert)
            .arg("--next-plan")
            .arg(&next));
        match out.status.code() {
            Some(0) => {
                assert!(!next.exists(), "no next plan with a certificate");
                return (std::fs::read(&cert).unwrap(), plans);
            }
            Some(3) => {
                assert!(!cert.exists(), "no certificate while a level shrinks");
                let err = String::from_utf8_lossy(&out.stderr);
                assert!(err.contains("exit code 3"), "{err}");
                plans.push(std::fs::read(&next).unwrap());
                plan = next;
            }
            c => panic!("merge exit {c:?}: {}", String::from_utf8_lossy(&out.stderr)),
        }
    }
    panic!("more rounds than the passes allow");
}

fn accepted(bytes: &[u8], d: &Path) {
    let p = d.join("to_check.json");
    std::fs::write(&p, bytes).unwrap();
    let rep = dosverify_check::check_file(&p).expect("readable certificate");
    assert!(rep.accepted, "checker rejected: {}", rep.to_text());
}

#[test]
fn sharded_certificate_equals_single_process_for_any_shard_count() {
    let d = dir("golden");
    let model = Path::new(MODEL);
    let reference = single(model, &d.join("single.json"), &[]);
    let p = d.join("plan.json");
    plan(model, &p, &[]);
    let mut all_plans: Option<Vec<Vec<u8>>> = None;
    for n in [4, 1, 3] {
        let (cert, plans) = sharded(model, &p, n, &d);
        // The golden model's first C4 pass fails: ω2 shrinks, so a second round runs.
        assert!(plans.len() >= 2, "N = {n}: {} rounds", plans.len());
        assert!(cert == reference, "N = {n}: merged certificate differs");
        match &all_plans {
            None => all_plans = Some(plans),
            Some(first) => assert!(*first == plans, "N = {n}: the plans depend on N"),
        }
    }
    accepted(&reference, &d);
    let _ = std::fs::remove_dir_all(&d);
}

/// A model with ω2 fixed at the golden certificate's level: no level shrinks, so one round
/// gives the certificate.
#[test]
fn one_round_when_no_level_shrinks() {
    let d = dir("oneround");
    let golden: serde_json::Value =
        serde_json::from_slice(&std::fs::read("certs/paper_2d.cert.json").unwrap()).unwrap();
    let omega2 = golden["theorem"]["omega2"].clone();
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(MODEL).unwrap()).unwrap();
    m["system"]["certification"] = serde_json::json!({ "omega2": omega2 });
    let model = d.join("fixed.model.json");
    std::fs::write(&model, serde_json::to_vec(&m).unwrap()).unwrap();
    // Without C5 (it runs in the merge as in certify, and is tested above): a shorter test.
    let reference = single(&model, &d.join("single.json"), &["--no-extension"]);
    let p = d.join("plan.json");
    plan(&model, &p, &["--no-extension"]);
    let (cert, plans) = sharded(&model, &p, 2, &d);
    assert_eq!(plans.len(), 1, "one round");
    assert!(cert == reference, "merged certificate differs");
    accepted(&cert, &d);
    let _ = std::fs::remove_dir_all(&d);
}

/// The band collapses (tests/data/collapse_2d.model.json with δω 0.5 and C4's depth 4, see
/// tests/certify.rs): the first round's failures push ω2 below ω1, ω1 is lowered with it, and
/// the second round proves the empty band (its boxes at that level are excluded, those inside
/// `E_c2` by C4's exemption), so D = E_c2, exactly as `certify` does.
#[test]
fn collapsing_band_goes_through_the_rounds() {
    let d = dir("collapse");
    // Two passes from a low target keep the test short.
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read("tests/data/collapse_2d.model.json").unwrap())
            .unwrap();
    m["system"]["certification"] =
        serde_json::json!({ "passes": 2, "omega2": 0.08, "delta_omega": 0.5, "max_depth_c4": 4 });
    let model = &d.join("collapse.model.json");
    std::fs::write(model, serde_json::to_vec(&m).unwrap()).unwrap();
    let reference = single(model, &d.join("single.json"), &["--no-extension"]);
    let p = d.join("plan.json");
    plan(model, &p, &["--no-extension"]);
    let (cert, plans) = sharded(model, &p, 2, &d);
    assert_eq!(plans.len(), 2, "a failing round, then the collapsed band");
    assert!(cert == reference, "merged certificate differs");
    let c: dosverify::schema::Certificate = serde_json::from_slice(&cert).unwrap();
    assert_eq!(c.theorem.omega1, c.theorem.omega2, "the band is empty");
    accepted(&cert, &d);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_shard_inputs_are_named() {
    let d = dir("bad");
    let model = Path::new(MODEL);
    let p = d.join("plan.json");
    // A plan that needs no further round is not needed here: round 1 of the golden model.
    plan(model, &p, &[]);
    let shard_to = |spec: &str, out: &Path| {
        let mut c = bin();
        c.args(["certify", "--quiet", MODEL, "--plan"])
            .arg(&p)
            .arg(format!("--shard={spec}"))
            .arg("-o")
            .arg(out);
        c
    };
    let x = d.join("x.json");
    let shard = |spec: &str| shard_to(spec, &x);
    for spec in ["5/4", "4/4", "0/0", "a/b", "1", "-1/4", "1/-4", ""] {
        bad(&mut shard(spec), &["--shard", spec]);
    }
    assert!(!x.exists());
    // --shard without a plan file, a plan file without --shard, flags that the plan owns.
    bad(
        bin().args(["certify", MODEL, "--shard", "0/2"]),
        &["--shard", "--plan"],
    );
    bad(
        bin().args(["certify", MODEL, "--plan"]).arg(&p),
        &["--plan", "--shard"],
    );
    bad(
        shard("0/2").args(["--delta-omega", "1e-3"]),
        &["--delta-omega", "plan"],
    );
    // The wrong model for the plan.
    bad(
        bin()
            .args(["certify", "tests/data/collapse_2d.model.json", "--plan"])
            .arg(&p)
            .args(["--shard", "0/2"]),
        &["collapse_2d.model.json", "not the model of the plan"],
    );
    // A time limit cannot be sharded faithfully.
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(MODEL).unwrap()).unwrap();
    m["system"]["certification"] = serde_json::json!({ "time_limit_s": 100.0 });
    let timed = d.join("timed.model.json");
    std::fs::write(&timed, serde_json::to_vec(&m).unwrap()).unwrap();
    bad(
        bin()
            .arg("certify")
            .arg(&timed)
            .arg("--plan")
            .arg("-o")
            .arg(d.join("t.json")),
        &[
            "timed.model.json",
            "certification.time_limit_s",
            "without --plan",
        ],
    );
    // Not a plan.
    bad(
        bin().args(["merge", MODEL, MODEL]),
        &[MODEL, "format", "not a dosverify plan"],
    );

    // Parts: two good ones of 0/2 and 1/2.
    let parts = shards(model, &p, 2, &d, 1);
    let merge = |files: &[&Path]| {
        let mut c = bin();
        c.args(["merge", "--quiet"])
            .arg(&p)
            .args(files)
            .arg("-o")
            .arg(d.join("never.json"));
        c
    };
    bad(
        &mut merge(&[&parts[0]]),
        &["plan.json", "parts", "shard 1/2"],
    );
    bad(
        &mut merge(&[&parts[0], &parts[0], &parts[1]]),
        &["r1_part_0.json", "shard", "also given"],
    );
    // A part of another plan: round 2's plan with round 1's parts.
    let next = d.join("plan2.json");
    let out = run(merge(&[&parts[0], &parts[1]]).arg("--next-plan").arg(&next));
    assert_eq!(out.status.code(), Some(3));
    bad(
        bin()
            .args(["merge", "--quiet"])
            .arg(&next)
            .args(&parts)
            .arg("-o")
            .arg(d.join("never.json")),
        &["r1_part_0.json", "plan_sha256", "another plan"],
    );
    // Parts of 2 shards mixed with a part of 3.
    let three = d.join("three.json");
    ok(&mut shard_to("2/3", &three));
    bad(&mut merge(&[&parts[0], &three]), &["three.json", "shards"]);
    // A truncated part, a part with a unit's subtree cut off.
    let text = std::fs::read_to_string(&parts[1]).unwrap();
    let cut = d.join("cut.json");
    std::fs::write(&cut, &text[..text.len() / 2]).unwrap();
    bad(&mut merge(&[&parts[0], &cut]), &["cut.json"]);
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["nodes"].as_array_mut().unwrap().pop();
    let short = d.join("short.json");
    std::fs::write(&short, serde_json::to_vec(&v).unwrap()).unwrap();
    bad(&mut merge(&[&parts[0], &short]), &["short.json", "nodes"]);
    assert!(!d.join("never.json").exists());
    let _ = std::fs::remove_dir_all(&d);
}
