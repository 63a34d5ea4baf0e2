//! Golden certificates: every certificate in `certs/` (files whose `format` is
//! "dosverify-certificate") must be ACCEPTED, and every `certs/bad/NAME.json` must be REJECTED
//! with a failure containing the text of `certs/bad/NAME.reason`. Regenerate the bad set with
//! `cargo run --release -p dosverify-check --example make_bad -- certs/CERT.json certs/bad` (it
//! re-checks what it writes).
//!
//! Until the golden files are re-blessed with a version-2 certifier, files with
//! `schema_version` 1 are still tested: each must be refused with exactly the version-1
//! message (a printed note says so); any other version fails the test. No file is skipped.
//! Meanwhile each version-1 golden certificate is also upgraded in memory to version 2 (point
//! centre box at `x*`, `exact`, margin form, no extension, `omega_volume_fraction` = the old
//! claim) and must then be ACCEPTED: the version-2 rules (among them the ellipsoidal input bound
//! that replaces v1's per-leaf input test) re-verified on the real certifier output.

use dosverify_check::schema::Certificate;
use dosverify_check::{check, check_file};
use std::path::{Path, PathBuf};

const V1_REFUSAL: &str = "schema_version 1 is not supported by this checker (it reads 2 and 3): re-certify the model with the current dosverify";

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

fn header(p: &Path) -> Option<(String, u64)> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()?;
    let f = v.get("format")?.as_str()?.to_string();
    let s = v.get("schema_version")?.as_u64()?;
    Some((f, s))
}

/// A version-1 file must be refused with exactly the version-1 message.
fn refused_as_v1(p: &Path) {
    let rep = check_file(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert!(!rep.accepted, "{}: a version-1 file ACCEPTED", p.display());
    assert_eq!(rep.failure.as_deref(), Some(V1_REFUSAL), "{}", p.display());
}

#[test]
fn golden_certificates_are_accepted() {
    let certs: Vec<(PathBuf, u64)> = json_files(&certs_dir())
        .into_iter()
        .filter_map(|p| match header(&p) {
            Some((f, v)) if f == "dosverify-certificate" => Some((p, v)),
            _ => None,
        })
        .collect();
    // The two paper systems are bundled: the test must not pass vacuously.
    assert!(
        certs.len() >= 2,
        "expected the golden certificates in certs/, found {}",
        certs.len()
    );
    let mut v1 = 0;
    for (p, v) in &certs {
        match v {
            2 | 3 => {
                let rep = check_file(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                assert!(rep.accepted, "{}: REJECTED: {:?}", p.display(), rep.failure);
            }
            1 => {
                refused_as_v1(p);
                v1 += 1;
            }
            v => panic!("{}: schema_version {v}", p.display()),
        }
    }
    if v1 > 0 {
        println!(
            "note: {v1} of {} golden certificates are schema_version 1 and were checked to be refused as such; re-bless them (DOSVERIFY_BLESS=1 bash scripts/bless-certs.sh) to test their acceptance",
            certs.len()
        );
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
    let mut v1 = 0;
    for p in &bad {
        let reason_path = p.with_extension("reason");
        let reason = std::fs::read_to_string(&reason_path)
            .unwrap_or_else(|e| panic!("{}: {e}", reason_path.display()));
        let reason = reason.trim();
        assert!(!reason.is_empty(), "{} is empty", reason_path.display());
        let version = header(p).map(|h| h.1);
        if version == Some(1) && !V1_REFUSAL.contains(reason) {
            refused_as_v1(p);
            v1 += 1;
            continue;
        }
        let rep = check_file(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(!rep.accepted, "{} ACCEPTED", p.display());
        let f = rep.failure.unwrap_or_default();
        assert!(
            f.contains(reason),
            "{}: failure \"{f}\" does not contain \"{reason}\"",
            p.display()
        );
    }
    if v1 > 0 {
        println!(
            "note: {v1} of {} tampered certificates are schema_version 1 and were checked to be refused as such (not for their stated reason); regenerate certs/bad/ after re-blessing",
            bad.len()
        );
    }
}

/// The version-2 reading of a version-1 certificate (see the module doc).
fn upgrade_v1(p: &Path) -> Certificate {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
    v["schema_version"] = 2.into();
    let x = v["theorem"]["x_eq"].clone();
    let centre: Vec<serde_json::Value> = x
        .as_array()
        .unwrap()
        .iter()
        .map(|e| serde_json::json!([e, e]))
        .collect();
    let t = v["theorem"].as_object_mut().unwrap();
    t.insert("centre".into(), centre.into());
    t.insert("fixed_point".into(), serde_json::json!({"method": "exact"}));
    t.insert("extension_layers".into(), 0.into());
    v["conditions"]["c1"]["local_method"] = "margin".into();
    let claim = v["summary"]["certified_volume_fraction"].clone();
    v["summary"]["omega_volume_fraction"] = claim;
    serde_json::from_value(v).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn version_1_golden_certificates_upgraded_are_accepted() {
    let mut n = 0;
    for p in json_files(&certs_dir()) {
        if header(&p) != Some(("dosverify-certificate".into(), 1)) {
            continue;
        }
        let rep = check(&upgrade_v1(&p));
        assert!(
            rep.accepted,
            "{} (upgraded to v2): REJECTED: {:?}",
            p.display(),
            rep.failure
        );
        n += 1;
    }
    println!(
        "note: {n} version-1 golden certificates upgraded in memory to version 2 and accepted"
    );
}
