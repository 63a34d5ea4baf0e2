//! The dependency rule: the checker must not depend on the certifier's heavy machinery
//! (clarabel, good_lp/HiGHS, rayon, nalgebra) nor on the main crate. Checked on the manifest
//! (direct dependencies are exactly serde, serde_json, sha2) and on the workspace Cargo.lock
//! (the transitive closure of dosverify-check, dev-dependencies included, avoids the list).
#![allow(clippy::needless_range_loop)]

use std::collections::{BTreeMap, BTreeSet};

const FORBIDDEN: [&str; 7] = [
    "clarabel",
    "good_lp",
    "highs",
    "highs-sys",
    "rayon",
    "nalgebra",
    "dosverify",
];

fn manifest_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Names in the `[section]` table of a TOML manifest (simple `name = ...` lines).
fn section_keys(toml: &str, section: &str) -> Vec<String> {
    let mut keys = Vec::new();
    let mut inside = false;
    for line in toml.lines() {
        let l = line.trim();
        if l.starts_with('[') {
            inside = l == format!("[{section}]");
            continue;
        }
        if inside && !l.is_empty() && !l.starts_with('#') {
            if let Some((k, _)) = l.split_once('=') {
                keys.push(k.trim().to_string());
            }
        }
    }
    keys
}

#[test]
fn direct_dependencies_are_minimal() {
    let toml = std::fs::read_to_string(manifest_dir().join("Cargo.toml")).unwrap();
    let deps: BTreeSet<String> = section_keys(&toml, "dependencies").into_iter().collect();
    let allowed: BTreeSet<String> = ["serde", "serde_json", "sha2"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert!(
        deps.is_subset(&allowed),
        "checker dependencies {deps:?} exceed {allowed:?}"
    );
    let dev = section_keys(&toml, "dev-dependencies");
    assert!(
        dev.iter().all(|d| d == "proptest"),
        "dev-dependencies {dev:?}"
    );
    assert!(!toml.contains("[build-dependencies]"));
}

/// Parse Cargo.lock into name → dependency names (all versions merged: conservative).
fn lock_graph(lock: &str) -> BTreeMap<String, BTreeSet<String>> {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut name = String::new();
    let mut in_deps = false;
    for line in lock.lines() {
        let l = line.trim();
        if l == "[[package]]" {
            name.clear();
            in_deps = false;
        } else if let Some(v) = l.strip_prefix("name = ") {
            name = v.trim_matches('"').to_string();
            g.entry(name.clone()).or_default();
        } else if l.starts_with("dependencies = [") {
            in_deps = !l.ends_with(']');
            let inline = l
                .trim_start_matches("dependencies = [")
                .trim_end_matches(']');
            for d in inline.split(',').filter(|s| !s.trim().is_empty()) {
                let d = d
                    .trim()
                    .trim_matches('"')
                    .split(' ')
                    .next()
                    .unwrap()
                    .to_string();
                g.entry(name.clone()).or_default().insert(d);
            }
        } else if in_deps {
            if l == "]" {
                in_deps = false;
            } else {
                let d = l
                    .trim_end_matches(',')
                    .trim_matches('"')
                    .split(' ')
                    .next()
                    .unwrap()
                    .to_string();
                g.entry(name.clone()).or_default().insert(d);
            }
        }
    }
    g
}

#[test]
fn lockfile_closure_avoids_forbidden_crates() {
    let lock = std::fs::read_to_string(manifest_dir().join("../Cargo.lock")).unwrap();
    let g = lock_graph(&lock);
    assert!(
        g.contains_key("dosverify-check"),
        "Cargo.lock has no dosverify-check"
    );
    // Sanity: the parser sees the main crate's heavy dependencies.
    assert!(g["dosverify"].contains("nalgebra") && g["dosverify"].contains("dosverify-check"));
    let mut seen = BTreeSet::new();
    let mut stack = vec!["dosverify-check".to_string()];
    while let Some(p) = stack.pop() {
        if !seen.insert(p.clone()) {
            continue;
        }
        for d in g.get(&p).into_iter().flatten() {
            stack.push(d.clone());
        }
    }
    for f in FORBIDDEN {
        assert!(
            !seen.contains(f),
            "dosverify-check depends (transitively) on {f}"
        );
    }
}

/// Every `.rs` file under `dir`, recursively.
fn rust_files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn sources_do_not_use_the_main_crate() {
    let mut files = Vec::new();
    rust_files(&manifest_dir().join("src"), &mut files);
    assert!(
        files.iter().any(|p| p.ends_with("verify/mod.rs")),
        "the scan must reach src/verify/: {files:?}"
    );
    for p in &files {
        let s = std::fs::read_to_string(p).unwrap();
        assert!(
            !s.contains("dosverify::"),
            "{} uses the main crate",
            p.display()
        );
        assert!(!s.contains("unsafe {"), "{} has unsafe code", p.display());
    }
    let lib = std::fs::read_to_string(manifest_dir().join("src/lib.rs")).unwrap();
    assert!(lib.contains("#![forbid(unsafe_code)]"));
}

#[test]
fn tampering_code_is_not_in_the_checker() {
    let mut files = Vec::new();
    rust_files(&manifest_dir().join("src"), &mut files);
    for p in &files {
        assert!(
            !p.ends_with("tamper.rs"),
            "{} belongs with the tests",
            p.display()
        );
        let s = std::fs::read_to_string(p).unwrap();
        for banned in ["--make-bad", "check_one_leaf", "pub mod tamper"] {
            assert!(!s.contains(banned), "{} contains {banned}", p.display());
        }
    }
}
