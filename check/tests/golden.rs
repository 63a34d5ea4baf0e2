//! Golden certificates: every certificate in `certs/` (files whose `format` is
//! "dosverify-certificate") must be ACCEPTED, and every `certs/bad/NAME.json` must be REJECTED
//! with a failure containing the text of `certs/bad/NAME.reason`. Regenerate the bad set with
//! `dosverify-check --make-bad certs/CERT.json certs/bad` (it re-checks what it writes).

use dosverify_check::check_file;
use std::path::{Path, PathBuf};

fn certs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../certs")
}

fn json_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "json"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn is_certificate(p: &Path) -> bool {
    std::fs::read_to_string(p)
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|v| {
            v.get("format")
                .and_then(|f| f.as_str())
                .map(|f| f == "dosverify-certificate")
        })
        .unwrap_or(false)
}

#[test]
fn golden_certificates_are_accepted() {
    let certs: Vec<PathBuf> = json_files(&certs_dir())
        .into_iter()
        .filter(|p| is_certificate(p))
        .collect();
    // The two paper systems are bundled: the test must not pass vacuously.
    assert!(
        certs.len() >= 2,
        "expected the golden certificates in certs/, found {}",
        certs.len()
    );
    for p in certs {
        let rep = check_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(rep.accepted, "{}: REJECTED: {:?}", p.display(), rep.failure);
    }
}

#[test]
fn bad_certificates_are_rejected_for_their_reason() {
    let bad = json_files(&certs_dir().join("bad"));
    assert!(
        bad.len() >= 8,
        "expected the tampered set in certs/bad/, found {}",
        bad.len()
    );
    for p in bad {
        let reason_path = p.with_extension("reason");
        let reason = std::fs::read_to_string(&reason_path)
            .unwrap_or_else(|e| panic!("{}: {e}", reason_path.display()));
        let reason = reason.trim();
        assert!(!reason.is_empty(), "{} is empty", reason_path.display());
        let rep = check_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(!rep.accepted, "{} ACCEPTED", p.display());
        let f = rep.failure.unwrap_or_default();
        assert!(
            f.contains(reason),
            "{}: failure \"{f}\" does not contain \"{reason}\"",
            p.display()
        );
    }
}
