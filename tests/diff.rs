//! `dosverify diff` end to end on fresh version-2 certificates of the bundled 2-D model (made
//! once per run: the default one, A, with C5, and B with a lower ω2 and no extension): identical
//! certificates show no differences and pass every gate; B against A lists the lost boxes, whose
//! volume matches the summaries' difference, and the volume gate trips exactly at the measured
//! relative drop; a tampered NEW is refused because the checker rejects it; the JUnit files of
//! `diff` and `check` are well-formed XML with the expected test cases; bad inputs (unreadable
//! files, bad gates, other systems, schema version 1) are explained with the documented exit
//! codes.

mod use_support;

use dosverify::schema::{Certificate, Node};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/certs/paper_2d.model.json");

/// Tests that use the shared certificates; the last one to finish removes them.
const USERS: usize = 8;
static DONE: AtomicUsize = AtomicUsize::new(0);

struct Fixture {
    dir: PathBuf,
    a: PathBuf,
    b: PathBuf,
}

/// Removes the shared directory when the last user is done (also when a test panics).
struct Use(&'static Fixture);

impl Drop for Use {
    fn drop(&mut self) {
        if DONE.fetch_add(1, Ordering::SeqCst) + 1 == USERS {
            std::fs::remove_dir_all(&self.0.dir).ok();
        }
    }
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

fn certify(model: &Path, out: &Path) {
    let o = bin()
        .arg("certify")
        .arg(model)
        .arg("-o")
        .arg(out)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn fixture() -> Use {
    static F: OnceLock<Fixture> = OnceLock::new();
    Use(F.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("dosverify-diff-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut m: Value = serde_json::from_str(&std::fs::read_to_string(MODEL).unwrap()).unwrap();
        m["system"]["certification"] = serde_json::json!({"omega2": 0.5, "extension": false});
        let low = dir.join("low.model.json");
        std::fs::write(&low, serde_json::to_string(&m).unwrap()).unwrap();
        let (a, b) = (dir.join("a.cert.json"), dir.join("b.cert.json"));
        std::thread::scope(|s| {
            s.spawn(|| certify(Path::new(MODEL), &a));
            s.spawn(|| certify(&low, &b));
        });
        Fixture { dir, a, b }
    }))
}

/// A scratch directory of one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dosverify-diff-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn diff(old: &Path, new: &Path, extra: &[&str]) -> Output {
    bin()
        .arg("diff")
        .arg(old)
        .arg(new)
        .args(extra)
        .output()
        .unwrap()
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn diff_json(old: &Path, new: &Path) -> Value {
    let o = diff(old, new, &["--json", "--checked"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn read_cert(p: &Path) -> Certificate {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn identical_certificates_show_no_differences_and_pass_every_gate() {
    let f = fixture();
    let a = &f.0.a;
    let o = diff(a, a, &[]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.contains("no differences"), "{out}");
    assert!(out.contains("NEW ACCEPTED"), "{out}");
    let gates = "volume-drop=0,volume-drop-abs=0,lost-volume=0,status,\
                 level-drop=c1:c2:kappa:delta-nu:omega1:omega2:delta-omega:omega-volume:\
                 certified-volume:extension-volume:ellipsoid-volume";
    let o = diff(a, a, &["--fail-on", gates]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.contains("verdict   PASS (5 gates passed"), "{out}");
    let j = diff_json(a, a);
    assert_eq!(j["identical"], true);
    assert_eq!(j["identity"]["system_changes"].as_array().unwrap().len(), 0);
    let r = &j["regions"];
    assert_eq!(r["lost"]["count"], 0);
    assert_eq!(r["gained"]["count"], 0);
    assert_eq!(r["old_volume_fraction"], r["new_volume_fraction"]);
    for row in j["theorem"].as_array().unwrap() {
        assert_eq!(row["old"], row["new"], "{row}");
    }
}

#[test]
fn a_lower_omega2_lists_the_lost_boxes_and_the_gate_trips_at_the_measured_drop() {
    let f = fixture();
    let (a, b) = (&f.0.a, &f.0.b);
    let (ca, cb) = (read_cert(a), read_cert(b));
    assert!(cb.theorem.omega2 < ca.theorem.omega2);
    let j = diff_json(a, b);
    // Identity: the changed field of the system file by its JSON path.
    let changes = j["identity"]["system_changes"].as_array().unwrap();
    assert!(
        changes.iter().any(|c| c["path"] == "certification"),
        "{changes:?}"
    );
    assert_eq!(j["identity"]["same_system"], true);
    let r = &j["regions"];
    let lost = r["lost"]["volume_fraction"].as_f64().unwrap();
    let gained = r["gained"]["volume_fraction"].as_f64().unwrap();
    assert!(r["lost"]["count"].as_u64().unwrap() > 0);
    assert!(!r["lost"]["largest"].as_array().unwrap().is_empty());
    assert!(lost > 0.01, "lost {lost}");
    // The overlay's totals are consistent with each other …
    let (ov, nv) = (
        r["old_volume_fraction"].as_f64().unwrap(),
        r["new_volume_fraction"].as_f64().unwrap(),
    );
    assert!(((ov - nv) - (lost - gained)).abs() < 1e-9);
    // … with the partitions (each side's boxes are its certified set, at most its claim) …
    for (v, c) in [(ov, &ca), (nv, &cb)] {
        assert!(
            v <= c.summary.certified_volume_fraction + 1e-6,
            "{v} vs {c:?}",
            c = c.summary
        );
    }
    // … and with the summaries' difference, to the resolution of the trees.
    let ds = ca.summary.certified_volume_fraction - cb.summary.certified_volume_fraction;
    assert!(
        ((lost - gained) - ds).abs() < 2e-3,
        "boxes {} vs summaries {ds}",
        lost - gained
    );
    // The largest lost box is certified in A (inside a C5 in_d or reach leaf) and not in B.
    let top = &r["lost"]["largest"][0];
    let centre: Vec<f64> = (0..2)
        .map(|i| 0.5 * (top["lo"][i].as_f64().unwrap() + top["hi"][i].as_f64().unwrap()))
        .collect();
    let ia = dosverify::partition::PartitionIndex::of(ca.conditions.c5.as_ref().unwrap()).unwrap();
    let ib = dosverify::partition::PartitionIndex::of(&cb.conditions.c4).unwrap();
    let (_, la, _) = ia.find(&centre, |_| true).unwrap();
    let (_, lb, _) = ib.find(&centre, |_| true).unwrap();
    assert!(matches!(
        la.t,
        dosverify::schema::LeafKind::InD | dosverify::schema::LeafKind::Reach
    ));
    assert_ne!(lb.d, Some(true));
    // The reverse direction gains what was lost.
    let back = diff_json(b, a);
    assert_eq!(back["regions"]["gained"]["count"], r["lost"]["count"]);
    assert_eq!(
        back["regions"]["gained"]["volume_fraction"],
        r["lost"]["volume_fraction"]
    );
    // The gate: relative drop of certified_volume_fraction.
    let (o_, n_) = (
        ca.summary.certified_volume_fraction,
        cb.summary.certified_volume_fraction,
    );
    let drop = (o_ - n_) / o_;
    assert!(drop > 0.1, "drop {drop}");
    let run = |gate: String| diff(a, b, &["--checked", "--fail-on", &gate]);
    let o = run(format!("volume-drop={}", drop * (1.0 + 1e-9)));
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let o = run(format!("volume-drop={}", drop * (1.0 - 1e-9)));
    assert_eq!(o.status.code(), Some(1), "{:?}", text(&o));
    let (out, err) = text(&o);
    assert!(err.contains("gate tripped: volume-drop="), "{err}");
    assert!(out.contains("FAIL  volume-drop="), "{out}");
    let abs = o_ - n_;
    let o = run(format!("volume-drop-abs={}", abs * (1.0 + 1e-9)));
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let o = run(format!("volume-drop-abs={}", abs * (1.0 - 1e-9)));
    assert_eq!(o.status.code(), Some(1), "{:?}", text(&o));
    let o = run(format!("lost-volume={}", lost * (1.0 + 1e-9)));
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let o = run(format!("lost-volume={}", lost * (1.0 - 1e-9)));
    assert_eq!(o.status.code(), Some(1), "{:?}", text(&o));
    // Levels: ω2 dropped, c2 did not (same P); C5 is missing in B, so `status` trips.
    assert_eq!(run("level-drop=c2:c1".into()).status.code(), Some(0));
    let o = run("level-drop=c2:omega2".into());
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).1.contains("omega2"), "{:?}", text(&o));
    let o = run("status".into());
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).1.contains("C5 proved → missing in NEW"),
        "{:?}",
        text(&o)
    );
    // The reverse direction passes the volume and status gates.
    let o = diff(b, a, &["--fail-on", "volume-drop=0,status"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
}

/// The Markdown report names the verdict, the gates and the lost region.
#[test]
fn markdown_report_shows_verdict_gates_and_regions() {
    let f = fixture();
    let d = scratch("md");
    let md = d.join("diff.md");
    let o = diff(
        &f.0.a,
        &f.0.b,
        &["--checked", "--fail-on", "volume-drop=0.01", "--markdown"],
    );
    assert_eq!(o.status.code(), Some(2), "--markdown needs a file");
    let o = bin()
        .arg("diff")
        .arg(&f.0.a)
        .arg(&f.0.b)
        .args(["--checked", "--fail-on", "volume-drop=0.01", "--markdown"])
        .arg(&md)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let m = std::fs::read_to_string(&md).unwrap();
    assert!(m.starts_with("## dosverify diff: ❌ FAIL"), "{m}");
    assert!(m.contains("| `volume-drop=0.01` | ❌ FAIL |"), "{m}");
    assert!(m.contains("- Lost: "), "{m}");
    assert!(m.contains("| `omega2` |"), "{m}");
    std::fs::remove_dir_all(&d).ok();
}

fn write_cert(c: &Certificate, p: &Path) {
    std::fs::write(p, serde_json::to_string(c).unwrap()).unwrap();
}

#[test]
fn a_tampered_new_is_refused_because_the_checker_rejects_it() {
    let f = fixture();
    let d = scratch("tamper");
    let a = read_cert(&f.0.a);
    // (1) ω2 raised in the theorem and the summary (a claim of a larger D).
    let mut raised = a.clone();
    raised.theorem.omega2 = 0.9;
    raised.summary.omega2 = 0.9;
    // (2) a witness of a C4 proved leaf changed (to a value outside U).
    let mut witness = a.clone();
    let leaf = witness
        .conditions
        .c4
        .nodes
        .iter_mut()
        .find_map(|n| match n {
            Node::Leaf(l) if l.u.is_some() => Some(l),
            _ => None,
        })
        .unwrap();
    std::sync::Arc::make_mut(leaf).u.as_mut().unwrap()[0] = 0.75;
    // (3) a leaf removed from the C5 tree (the tree no longer parses).
    let mut removed = a.clone();
    let c5 = removed.conditions.c5.as_mut().unwrap();
    let last = c5.nodes.len() - 1;
    c5.nodes.remove(last);
    for (name, c) in [
        ("raised", &raised),
        ("witness", &witness),
        ("removed", &removed),
    ] {
        let p = d.join(format!("{name}.json"));
        write_cert(c, &p);
        let failure = dosverify_check::check(c)
            .failure
            .expect("the checker rejects it");
        let junit = d.join(format!("{name}.xml"));
        let o = bin()
            .arg("diff")
            .arg(&f.0.a)
            .arg(&p)
            .args(["--fail-on", "volume-drop=0.5,status", "--junit"])
            .arg(&junit)
            .output()
            .unwrap();
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {out}{err}");
        assert!(err.contains("REJECTED by the checker"), "{name}: {err}");
        assert!(err.contains(&failure), "{name}: {err} lacks {failure}");
        assert!(
            out.contains("verdict   FAIL (NEW REJECTED by the checker"),
            "{out}"
        );
        let cases = junit_cases(&std::fs::read_to_string(&junit).unwrap());
        let checker = cases
            .iter()
            .find(|c| c.name == "NEW passes the checker")
            .unwrap();
        assert!(checker.failed, "{name}");
        // Only `--checked` (the caller vouches for NEW) skips the checker; a tree that does
        // not parse is then unreadable input.
        let o = diff(&f.0.a, &p, &["--checked", "--fail-on", "status"]);
        let want = if name == "removed" { 2 } else { 0 };
        assert_eq!(o.status.code(), Some(want), "{name}: {:?}", text(&o));
    }
    std::fs::remove_dir_all(&d).ok();
}

// ---------------------------------------------------------------------------------------------
// A minimal XML reader for the tests: checks well-formedness (tags nest and close, attributes
// quoted, only the five predefined entities or character references, no raw `<` or `&` in
// text) and returns the elements in document order with their attributes and depth.

#[derive(Debug)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    depth: usize,
}

fn unescape(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        let j = rest[i..].find(';').expect("entity ends with ;") + i;
        let ent = &rest[i + 1..j];
        out.push_str(match ent {
            "amp" => "&",
            "lt" => "<",
            "gt" => ">",
            "quot" => "\"",
            "apos" => "'",
            e if e.starts_with('#') => "?",
            e => panic!("unknown entity &{e};"),
        });
        rest = &rest[j + 1..];
    }
    out.push_str(rest);
    out
}

fn parse_xml(doc: &str) -> Vec<Element> {
    let mut rest = doc.trim_start();
    if rest.starts_with("<?xml") {
        rest = &rest[rest.find("?>").expect("declaration ends") + 2..];
    }
    let mut open: Vec<String> = Vec::new();
    let mut out = Vec::new();
    loop {
        let i = match rest.find('<') {
            Some(i) => i,
            None => {
                assert!(rest.trim().is_empty(), "text after the root: {rest}");
                break;
            }
        };
        let text = &rest[..i];
        assert!(!text.contains('<'));
        if !open.is_empty() {
            unescape(text);
        } else {
            assert!(text.trim().is_empty(), "text outside the root: {text}");
        }
        let j = rest[i..].find('>').expect("tag ends") + i;
        let tag = &rest[i + 1..j];
        rest = &rest[j + 1..];
        if let Some(name) = tag.strip_prefix('/') {
            let top = open.pop().expect("a closing tag without an opening one");
            assert_eq!(top, name.trim(), "tags nest");
            continue;
        }
        let self_closing = tag.ends_with('/');
        let body = tag.trim_end_matches('/');
        let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
        let name = &body[..name_end];
        assert!(
            !name.is_empty() && name.chars().all(|c| c.is_alphanumeric() || c == '-'),
            "tag name {name:?}"
        );
        let mut attrs = Vec::new();
        let mut a = body[name_end..].trim();
        while !a.is_empty() {
            let eq = a.find('=').expect("attribute has =");
            let key = a[..eq].trim().to_string();
            let v = a[eq + 1..].trim_start();
            assert!(v.starts_with('"'), "attribute value quoted: {a}");
            let end = v[1..].find('"').expect("attribute value closed") + 1;
            let raw = &v[1..end];
            assert!(!raw.contains('<'), "raw < in attribute");
            attrs.push((key, unescape(raw)));
            a = v[end + 1..].trim_start();
        }
        out.push(Element {
            name: name.to_string(),
            attrs,
            depth: open.len(),
        });
        if !self_closing {
            open.push(name.to_string());
        }
        if open.is_empty() {
            assert!(rest.trim().is_empty(), "one root element");
            break;
        }
    }
    assert!(open.is_empty(), "unclosed tags {open:?}");
    out
}

#[derive(Debug)]
struct Case {
    classname: String,
    name: String,
    failed: bool,
    skipped: bool,
}

fn junit_cases(doc: &str) -> Vec<Case> {
    let els = parse_xml(doc);
    assert_eq!(els[0].name, "testsuites");
    let attr = |e: &Element, k: &str| {
        e.attrs
            .iter()
            .find(|(a, _)| a == k)
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    };
    let mut cases: Vec<Case> = Vec::new();
    for e in &els {
        match e.name.as_str() {
            "testcase" => cases.push(Case {
                classname: attr(e, "classname"),
                name: attr(e, "name"),
                failed: false,
                skipped: false,
            }),
            "failure" if e.depth == 3 => cases.last_mut().unwrap().failed = true,
            "skipped" if e.depth == 3 => cases.last_mut().unwrap().skipped = true,
            _ => {}
        }
    }
    let suite = els.iter().find(|e| e.name == "testsuite").unwrap();
    assert_eq!(attr(suite, "tests"), cases.len().to_string());
    assert_eq!(
        attr(suite, "failures"),
        cases.iter().filter(|c| c.failed).count().to_string()
    );
    cases
}

#[test]
fn junit_files_are_xml_with_one_case_per_condition_and_per_gate() {
    let f = fixture();
    let d = scratch("junit");
    let j = d.join("diff.xml");
    let o = bin()
        .arg("diff")
        .arg(&f.0.a)
        .arg(&f.0.b)
        .args([
            "--fail-on",
            "volume-drop=0.01,status",
            "--fail-on",
            "level-drop=c2:omega2",
            "--junit",
        ])
        .arg(&j)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{:?}", text(&o));
    let cases = junit_cases(&std::fs::read_to_string(&j).unwrap());
    let names: Vec<&str> = cases.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "NEW passes the checker",
            "C1",
            "C2",
            "C3",
            "C4",
            "C5",
            "volume-drop=0.01",
            "status",
            "level-drop=c2:omega2"
        ]
    );
    let failed: Vec<&str> = cases
        .iter()
        .filter(|c| c.failed)
        .map(|c| c.name.as_str())
        .collect();
    // C5 is missing in B (no extension): its case fails with the status gate.
    assert_eq!(
        failed,
        ["C5", "volume-drop=0.01", "status", "level-drop=c2:omega2"]
    );
    assert!(cases[1..6]
        .iter()
        .all(|c| c.classname == "dosverify.diff.conditions"));
    // --checked: the checker's case is skipped.
    let o = bin()
        .arg("diff")
        .arg(&f.0.a)
        .arg(&f.0.a)
        .args(["--checked", "--junit"])
        .arg(&j)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let cases = junit_cases(&std::fs::read_to_string(&j).unwrap());
    assert!(cases[0].skipped && !cases.iter().any(|c| c.failed));
    // `check --junit`: one case per verified step or condition; a rejection is a failed case.
    let cj = d.join("check.xml");
    let o = bin()
        .arg("check")
        .arg(&f.0.a)
        .arg("--junit")
        .arg(&cj)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("ACCEPTED"));
    let cases = junit_cases(&std::fs::read_to_string(&cj).unwrap());
    let names: Vec<&str> = cases.iter().map(|c| c.name.as_str()).collect();
    for want in [
        "input: format, schema version, finite numbers, model hash",
        "theorem: P positive definite",
        "trees and regions",
        "C1 local argument",
        "condition C1",
        "condition C2",
        "condition C3",
        "condition C4",
        "condition C5",
        "summary",
    ] {
        assert!(names.contains(&want), "{want} not in {names:?}");
    }
    assert!(!cases.iter().any(|c| c.failed));
    let mut bad = read_cert(&f.0.a);
    bad.summary.certified_volume_fraction = 0.9;
    let p = d.join("bad.json");
    write_cert(&bad, &p);
    let o = bin()
        .arg("check")
        .arg(&p)
        .arg("--junit")
        .arg(&cj)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let cases = junit_cases(&std::fs::read_to_string(&cj).unwrap());
    let last = cases.last().unwrap();
    assert!(last.failed && last.name == "REJECTED: summary", "{cases:?}");
    assert!(cases[..cases.len() - 1].iter().all(|c| !c.failed));
    // Unreadable: exit 2, one failed case.
    std::fs::write(&p, "{not json").unwrap();
    let o = bin()
        .arg("check")
        .arg(&p)
        .arg("--junit")
        .arg(&cj)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let cases = junit_cases(&std::fs::read_to_string(&cj).unwrap());
    assert!(cases.len() == 1 && cases[0].failed);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn the_xml_reader_of_these_tests_rejects_malformed_documents() {
    for bad in [
        "<a><b></a></b>",
        "<a x=1/>",
        "<a>&bogus;</a>",
        "<a>",
        "<a/><b/>",
        "<a x=\"<\"/>",
    ] {
        assert!(
            std::panic::catch_unwind(|| parse_xml(bad)).is_err(),
            "{bad} accepted"
        );
    }
    let els = parse_xml("<?xml version=\"1.0\"?>\n<a k=\"&lt;&amp;\"><b/>t &gt; u</a>");
    assert_eq!(els.len(), 2);
    assert_eq!(els[0].attrs[0].1, "<&");
}

#[test]
fn unreadable_inputs_and_bad_gates_exit_2_naming_the_file_or_gate() {
    let f = fixture();
    let d = scratch("bad");
    let missing = d.join("missing.json");
    for (old, new) in [(&missing, &f.0.a), (&f.0.a, &missing)] {
        let o = diff(old, new, &[]);
        assert_eq!(o.status.code(), Some(2));
        assert!(text(&o).1.contains("missing.json"), "{:?}", text(&o));
    }
    let garbage = d.join("garbage.json");
    std::fs::write(&garbage, "{\"format\": ").unwrap();
    let o = diff(&f.0.a, &garbage, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("garbage.json"));
    // A model file is not a certificate.
    let o = diff(Path::new(MODEL), &f.0.a, &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o).1;
    assert!(
        err.contains("field `format`") && err.contains("model file"),
        "{err}"
    );
    // A duplicate key is an error naming its path.
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&f.0.a).unwrap()).unwrap();
    let dup = d.join("dup.json");
    let s = serde_json::to_string(&v).unwrap();
    std::fs::write(
        &dup,
        s.replacen("\"omega2\":", "\"omega2\":0.1,\"omega2\":", 1),
    )
    .unwrap();
    let o = diff(&f.0.a, &dup, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).1.contains("duplicate key `omega2`"),
        "{:?}",
        text(&o)
    );
    // An unknown schema version.
    v["schema_version"] = serde_json::json!(7);
    let v7 = d.join("v7.json");
    std::fs::write(&v7, serde_json::to_string(&v).unwrap()).unwrap();
    let o = diff(&v7, &f.0.a, &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o).1;
    assert!(
        err.contains("field `schema_version`") && err.contains("7"),
        "{err}"
    );
    for gate in [
        "volume-drop=x",
        "speed",
        "level-drop=omega9",
        "volume-drop=-0.1",
    ] {
        let o = diff(&f.0.a, &f.0.a, &["--fail-on", gate]);
        assert_eq!(o.status.code(), Some(2), "{gate}");
        let err = text(&o).1;
        assert!(err.contains("--fail-on") && err.contains(gate), "{err}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn certificates_of_different_systems_are_compared_without_a_region_overlay() {
    let f = fixture();
    let d = scratch("systems");
    // OLD: a (structurally valid, never checked) certificate of the 3-D paper system.
    let other = d.join("3d.json");
    write_cert(&use_support::synthetic_certificate_3d(3), &other);
    let o = diff(&other, &f.0.a, &["--checked"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.contains("different systems: OLD is"), "{out}");
    assert!(out.contains("no region overlay"), "{out}");
    assert!(out.contains("DIFFERENT system"), "{out}");
    let j = diff_json(&other, &f.0.a);
    assert!(j["regions"].is_null());
    assert_eq!(j["identity"]["same_system"], false);
    let paths: Vec<&str> = j["identity"]["system_changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["path"].as_str().unwrap())
        .collect();
    assert!(
        paths.contains(&"states[2]") && paths.contains(&"domain[2]"),
        "{paths:?}"
    );
    // The number gates still compare numbers; a region gate cannot be evaluated, so it fails.
    let o = diff(
        &other,
        &f.0.a,
        &["--checked", "--fail-on", "lost-volume=0.5"],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).1.contains("cannot be evaluated"), "{:?}", text(&o));
    std::fs::remove_dir_all(&d).ok();
}

/// Write certificate `c` as schema version 1 would have: without the centre box, the fixed-point
/// proof, the extension, C1's method and the separate vol(D) bound.
fn as_version_1(c: &Certificate) -> Value {
    let mut v = serde_json::to_value(c).unwrap();
    v["schema_version"] = serde_json::json!(1);
    for k in ["centre", "fixed_point", "extension_layers"] {
        v["theorem"].as_object_mut().unwrap().remove(k);
    }
    v["conditions"]["c1"]
        .as_object_mut()
        .unwrap()
        .remove("local_method");
    v["conditions"].as_object_mut().unwrap().remove("c5");
    let s = v["summary"].as_object_mut().unwrap();
    let d = s.remove("omega_volume_fraction").unwrap();
    s.insert("certified_volume_fraction".into(), d);
    s.remove("extension");
    s["conditions"].as_object_mut().unwrap().remove("c5");
    v
}

#[test]
fn schema_version_1_is_explained() {
    let f = fixture();
    let d = scratch("v1");
    let v1 = d.join("v1.json");
    std::fs::write(
        &v1,
        serde_json::to_string(&as_version_1(&read_cert(&f.0.a))).unwrap(),
    )
    .unwrap();
    // As OLD: read by migration, with a note saying so and what to do.
    let o = diff(
        &v1,
        &f.0.a,
        &["--fail-on", "volume-drop=0,status,level-drop=omega2"],
    );
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.contains("schema 1"), "{out}");
    assert!(
        out.contains("is schema version 1") && out.contains("re-certify its model"),
        "{out}"
    );
    // Its certified set is D (C4 d leaves), which the extension of NEW contains.
    let j = diff_json(&v1, &f.0.a);
    assert_eq!(j["old"]["certified_set"], "C4 d leaves");
    assert_eq!(j["regions"]["lost"]["count"], 0);
    assert!(j["regions"]["gained"]["volume_fraction"].as_f64().unwrap() > 0.0);
    // As NEW: rejected (exit 1), explained.
    let o = diff(&f.0.a, &v1, &[]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o).1;
    assert!(
        err.contains("NEW is schema version 1") && err.contains("re-certify"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).ok();
}
