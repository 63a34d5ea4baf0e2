//! The CI recipe for someone else's repository (examples/ci/user-repo/dosverify-gate.sh) on a
//! throwaway git repository, with the built binary on the PATH as the installed dosverify: a
//! golden certificate is committed with its model, then two model changes follow. The first
//! (the extension capped at 100 layers; 36 are used) keeps the guarantee and passes; the second
//! (capped at 1 layer) loses about 2% of the certified volume and fails on the volume gate.
//! Each run is checked for what it did (one model certified, ACCEPTED, diffed; the summary's
//! row; JUnit test cases), so the test cannot pass on a run that did nothing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn git(repo: &Path, args: &[&str]) {
    let out = Command::new("git")
        .args(args)
        .current_dir(repo)
        .output()
        .expect("git runs");
    assert!(
        out.status.success(),
        "git {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Set `system.certification.extension_layers` of the model and commit the change.
fn commit_model_change(repo: &Path, layers: u64, message: &str) {
    let p = repo.join("models/paper_2d.model.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    m["system"]["certification"] = serde_json::json!({ "extension_layers": layers });
    std::fs::write(&p, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    git(repo, &["commit", "-q", "-am", message]);
}

/// The recipe's script at HEAD, against the previous commit, into `out`.
fn gate(repo: &Path, out: &str) -> Output {
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_dosverify")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    Command::new("bash")
        .args([
            "ci/dosverify-gate.sh",
            "--base",
            "HEAD~1",
            "--changed-only",
            "--out",
            out,
        ])
        .current_dir(repo)
        .env("PATH", path)
        .env_remove("DOSVERIFY")
        .env_remove("DOSVERIFY_GATES")
        .output()
        .expect("bash runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// What a run must have done: one model certified, ACCEPTED and diffed, reports written.
fn assert_did_the_work(repo: &Path, out: &str, log: &str, failed: usize) {
    assert!(
        log.contains(&format!(
            "1 of 1 model(s): 1 certified, 1 ACCEPTED, 1 diffed, {failed} failed"
        )),
        "{log}"
    );
    let o = repo.join(out);
    for f in [
        "paper_2d/new.cert.json",
        "paper_2d/diff.md",
        "junit/paper_2d.check.xml",
        "junit/paper_2d.diff.xml",
    ] {
        assert!(o.join(f).is_file(), "{f} missing\n{log}");
    }
    // The checker's JUnit file has a test case per verified step, the diff's one per gate.
    let check = std::fs::read_to_string(o.join("junit/paper_2d.check.xml")).unwrap();
    assert!(check.matches("<testcase").count() >= 5, "{check}");
    let diff = std::fs::read_to_string(o.join("junit/paper_2d.diff.xml")).unwrap();
    assert!(diff.matches("<testcase").count() >= 3, "{diff}");
}

#[test]
fn the_recipe_passes_a_kept_guarantee_and_fails_a_lost_volume() {
    let repo = std::env::temp_dir().join(format!("dosverify-user-repo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&repo);
    for d in ["models", "golden", "ci"] {
        std::fs::create_dir_all(repo.join(d)).unwrap();
    }
    let copy = |from: &str, to: &str| {
        std::fs::copy(root().join(from), repo.join(to)).unwrap_or_else(|e| panic!("{from}: {e}"));
    };
    copy(
        "examples/ci/user-repo/dosverify-gate.sh",
        "ci/dosverify-gate.sh",
    );
    copy("certs/paper_2d.model.json", "models/paper_2d.model.json");
    copy("certs/paper_2d.cert.json", "golden/paper_2d.cert.json");
    git(&repo, &["init", "-q"]);
    git(&repo, &["config", "user.name", "dosverify test"]);
    git(&repo, &["config", "user.email", "test@dosverify.invalid"]);
    git(&repo, &["config", "commit.gpgsign", "false"]);
    git(&repo, &["add", "-A"]);
    git(
        &repo,
        &["commit", "-q", "-m", "models and golden certificates"],
    );

    // Commit 1: a change that keeps the guarantee.
    commit_model_change(&repo, 100, "cap the extension at 100 layers");
    let run = gate(&repo, "out1");
    let log = text(&run);
    assert_eq!(run.status.code(), Some(0), "{log}");
    assert_did_the_work(&repo, "out1", &log, 0);
    let summary = std::fs::read_to_string(repo.join("out1/summary.md")).unwrap();
    assert!(
        summary.starts_with("## dosverify: ✅ 1 model(s) passed"),
        "{summary}"
    );
    assert!(
        summary.contains("| `paper_2d` | ACCEPTED | ✅ pass | 27.8389% → 27.8389% |"),
        "{summary}"
    );
    assert!(summary.contains("verify diff: ✅ PASS"), "{summary}");

    // Commit 2: a change that loses volume: the volume gate trips, nothing else.
    commit_model_change(&repo, 1, "cap the extension at 1 layer");
    let run = gate(&repo, "out2");
    let log = text(&run);
    assert_eq!(run.status.code(), Some(1), "{log}");
    assert_did_the_work(&repo, "out2", &log, 1);
    assert!(log.contains("gate      FAIL  volume-drop=0.01"), "{log}");
    assert!(log.contains("gate      pass  status"), "{log}");
    let summary = std::fs::read_to_string(repo.join("out2/summary.md")).unwrap();
    assert!(
        summary.starts_with("## dosverify: ❌ 1 of 1 model(s) failed"),
        "{summary}"
    );
    assert!(
        summary
            .contains("| ACCEPTED | ❌ gate tripped: `volume-drop=0.01` | 27.8389% → 27.3026% |"),
        "{summary}"
    );
    let junit = std::fs::read_to_string(repo.join("out2/junit/paper_2d.diff.xml")).unwrap();
    assert!(junit.contains("<failure"), "{junit}");

    // No change since the previous commit: nothing to certify, and that is a pass.
    git(&repo, &["commit", "-q", "--allow-empty", "-m", "docs only"]);
    let run = gate(&repo, "out3");
    let log = text(&run);
    assert_eq!(run.status.code(), Some(0), "{log}");
    assert!(log.contains("0 of 1 model(s)"), "{log}");
    std::fs::remove_dir_all(&repo).ok();
}
