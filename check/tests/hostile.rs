//! Hostile certificates for the checker: dynamics as long as generated ones get, nesting beyond
//! the parser's limit, keys that occur twice. Each is either judged on its merits or a clean
//! exit 2 naming the file, the field and the column or key; never a crash (the checker used to
//! overflow its leaf threads' stacks on a 1 200-term sum).

use dosverify_check::schema::Certificate;
use dosverify_check::{check, check_file, model_sha256};
use std::path::{Path, PathBuf};
use std::process::Command;

fn golden_text() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../certs/paper_2d.cert.json");
    std::fs::read_to_string(p).unwrap()
}

fn golden() -> Certificate {
    serde_json::from_str(&golden_text()).unwrap()
}

fn write(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dosverify-check-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The golden certificate with `dynamics[i]` replaced and the model hash updated, so the
/// change reaches the deep checks.
fn with_dynamics(i: usize, src: String) -> Certificate {
    let mut c = golden();
    c.model.system.dynamics[i] = src;
    c.model_sha256 = model_sha256(&c.model);
    c
}

/// Run the stand-alone checker; (exit code, stdout, stderr).
fn run(p: &Path) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dosverify-check"))
        .arg(p)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_1200_term_sum_of_the_same_function_is_accepted() {
    // `x1 + dt*x2 + 0*x2 + …` is the golden dynamics[0] (0·x2 adds exact zeros to the value
    // and the slopes), so the certificate is still true and must still pass, through the
    // leaf-checking threads that used to overflow their stacks.
    let c = with_dynamics(0, format!("x1 + dt*x2{}", " + 0*x2".repeat(1_198)));
    let t = std::time::Instant::now();
    let rep = check(&c);
    eprintln!(
        "check, 1 200-term dynamics[0]: {:.2} s",
        t.elapsed().as_secs_f64()
    );
    assert!(rep.accepted, "{:?}", rep.failure);
    // And through the binary.
    let p = write("sum1200.json", &serde_json::to_string(&c).unwrap());
    let (code, out, err) = run(&p);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.starts_with("ACCEPTED"));
    std::fs::remove_file(&p).ok();
}

#[test]
fn deep_nesting_is_unreadable_with_file_field_and_column() {
    let src = format!("{}x1 + dt*x2{}", "(".repeat(10_000), ")".repeat(10_000));
    let p = write(
        "nested.json",
        &serde_json::to_string(&with_dynamics(0, src)).unwrap(),
    );
    let e = check_file(&p).unwrap_err();
    for needle in [
        p.to_str().unwrap(),
        "model.system.dynamics[0]",
        "column 1001",
        "nesting deeper than 1000",
    ] {
        assert!(e.contains(needle), "expected '{needle}' in: {e}");
    }
    assert!(
        e.len() < 1000,
        "the message echoes too much: {} bytes",
        e.len()
    );
    let (code, _, err) = run(&p);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("model.system.dynamics[0]") && err.contains("column 1001"),
        "{err}"
    );
    // Within the limit the certificate is judged on its merits (the same function: accepted).
    let ok = format!("{}x1 + dt*x2{}", "(".repeat(1000), ")".repeat(1000));
    assert!(check(&with_dynamics(0, ok)).accepted);
}

#[test]
fn the_cube_as_a_product_is_judged_as_written() {
    // x1^3 and x1*x1*x1 are the same function, but the product's enclosure (and interval
    // Jacobian) is wider, so the checker may refuse what the power passes (certs/SCHEMA.md:
    // the checker evaluates the expressions as written). It must be a verdict, not a crash.
    let c = golden();
    let src = c.model.system.dynamics[1].replace("x1^3", "x1*x1*x1");
    assert_ne!(src, c.model.system.dynamics[1]);
    let rep = check(&with_dynamics(1, src));
    eprintln!("x1*x1*x1: accepted = {}, {:?}", rep.accepted, rep.failure);
    if let Some(f) = &rep.failure {
        assert!(f.contains("C1") || f.contains("condition"), "{f}");
    }
}

/// Insert `extra` right after the first `"{key}":{` of the (compact) certificate text.
fn insert_after(text: &str, key: &str, extra: &str) -> String {
    let pat = format!("\"{key}\":{{");
    let at = text.find(&pat).unwrap_or_else(|| panic!("no {key}")) + pat.len();
    format!("{}{extra}{}", &text[..at], &text[at..])
}

#[test]
fn duplicate_keys_are_unreadable_with_path_and_key() {
    let text = golden_text();
    // The audit's cases: a second omega2 in the theorem (last one would win), and duplicates
    // in the parent object of model.system.dynamics and in the summary.
    let cases = [
        (
            insert_after(&text, "theorem", "\"omega2\":2.5,"),
            "theorem.omega2",
            "omega2",
        ),
        (
            insert_after(&text, "system", "\"dynamics\":[\"x1\",\"x2\"],"),
            "model.system.dynamics",
            "dynamics",
        ),
        (
            insert_after(&text, "summary", "\"conditions\":{},"),
            "summary.conditions",
            "conditions",
        ),
        (
            insert_after(&text, "conditions", "\"c4\":{},"),
            "conditions.c4",
            "c4",
        ),
        (
            insert_after(&text, "training", "\"seed\":1,\"seed\":2,"),
            "model.training.seed",
            "seed",
        ),
    ];
    for (i, (t, path, key)) in cases.iter().enumerate() {
        // The unmodified text must parse, so only the duplicate can be the reason.
        assert!(serde_json::from_str::<serde_json::Value>(t).is_ok());
        let p = write(&format!("dup{i}.json"), t);
        let e = check_file(&p).unwrap_err();
        assert!(
            e.contains(p.to_str().unwrap())
                && e.contains(&format!("`{path}`"))
                && e.contains(&format!("duplicate key `{key}`")),
            "case {i}: {e}"
        );
        let (code, _, err) = run(&p);
        assert_eq!(code, Some(2), "case {i}: {err}");
        assert!(err.contains(path) && err.contains(key), "case {i}: {err}");
        std::fs::remove_file(&p).ok();
    }
}

/// The golden certificate with its only C5 leaf of the top layer moved to layer `k` and the
/// counts that name the layer (theorem, summary.extension) changed to match: every claim stays
/// true.
fn with_top_layer(k: u32) -> Certificate {
    let mut c = golden();
    let top = c.theorem.extension_layers;
    let mut moved = 0;
    for nd in c.conditions.c5.as_mut().unwrap().nodes.iter_mut() {
        if let dosverify_check::schema::Node::Leaf(l) = nd {
            if l.k == Some(top) {
                std::sync::Arc::make_mut(l).k = Some(k);
                moved += 1;
            }
        }
    }
    assert_eq!(
        moved, 1,
        "the golden certificate has one leaf in its top layer"
    );
    c.theorem.extension_layers = k;
    c.summary.extension.as_mut().unwrap().layers = k;
    c
}

/// Run the checker binary under a 1 GB address-space limit (`ulimit -v`): an allocation sized
/// by a count from the file (the old `words()` took 2 GB for layer 2^28, 34 GB for 2^32 − 1)
/// aborts it, which the exit code shows. (exit code, stdout, stderr, seconds).
fn run_limited(p: &Path) -> (Option<i32>, String, String, f64) {
    let t = std::time::Instant::now();
    let out = Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 1000000 && exec \"$0\" \"$1\"")
        .arg(env!("CARGO_BIN_EXE_dosverify-check"))
        .arg(p)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        t.elapsed().as_secs_f64(),
    )
}

#[test]
fn huge_layer_numbers_are_judged_in_bounded_memory_and_time() {
    // The golden file itself must pass under the limit, or the limit proves nothing.
    let golden_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../certs/paper_2d.cert.json");
    let (code, out, err, _) = run_limited(&golden_path);
    assert_eq!(code, Some(0), "golden under 1 GB: {out}{err}");
    let mut checked = 0;
    for k in [1u32 << 28, u32::MAX] {
        let p = write(
            &format!("layer{k}.json"),
            &serde_json::to_string(&with_top_layer(k)).unwrap(),
        );
        let (code, out, err, secs) = run_limited(&p);
        eprintln!("layer {k}: exit {code:?} in {secs:.2} s");
        // Every claim is still true (a layer is only a bound on the steps), so: ACCEPTED.
        assert_eq!(code, Some(0), "layer {k}: {out}{err}");
        assert!(out.contains(&format!("layers 1..{k}")), "{out}");
        assert!(secs < 20.0, "layer {k}: {secs:.1} s");
        std::fs::remove_file(&p).ok();
        checked += 1;
    }
    assert_eq!(checked, 2);
}

/// The golden certificate text with field `f` of C4's fourth leaf set to `v` (raw JSON), and
/// the JSON path of the leaf: row 3 of the leaf table (schema 3), or the fourth leaf of the node
/// list (schema 2).
fn with_leaf_field(f: &str, v: &str) -> (String, String) {
    let mut c: serde_json::Value = serde_json::from_str(&golden_text()).unwrap();
    let c4 = &mut c["conditions"]["c4"];
    let at = if let Some(rows) = c4.get_mut("leaves").and_then(|l| l.as_array_mut()) {
        rows[3][f] = serde_json::from_str(v).unwrap();
        "conditions.c4.leaves[3]".to_string()
    } else {
        let nodes = c4["nodes"].as_array_mut().unwrap();
        let i = (0..nodes.len())
            .filter(|&j| nodes[j].is_object())
            .nth(3)
            .unwrap();
        nodes[i][f] = serde_json::from_str(v).unwrap();
        format!("conditions.c4.nodes[{i}]")
    };
    (serde_json::to_string(&c).unwrap(), at)
}

#[test]
fn mistyped_leaf_fields_are_unreadable_naming_the_leaf_path() {
    let mut checked = 0;
    for (f, v, found) in [
        ("s", "-1", "found -1"),
        ("s", "\"2\"", "found the string \"2\""),
        ("s", "2.0", "found 2.0"),
        ("s", "true", "found true"),
        // SCHEMA: a null is never read as "absent".
        ("s", "null", "found null"),
        ("k", "\"6\"", "found the string \"6\""),
        ("m", "\"magic\"", "found the string \"magic\""),
    ] {
        let (text, leaf) = with_leaf_field(f, v);
        let p = write(&format!("leaf_{f}_{checked}.json"), &text);
        let (code, out, err) = run(&p);
        let at = format!("{leaf}.{f}");
        assert_eq!(code, Some(2), "{f} = {v}: {out}{err}");
        assert!(
            err.contains(&at) && err.contains(found) && err.contains(p.to_str().unwrap()),
            "{f} = {v}: {err}"
        );
        assert!(!err.contains("untagged"), "{err}");
        std::fs::remove_file(&p).ok();
        checked += 1;
    }
    assert_eq!(checked, 7);
}

#[test]
fn a_file_that_is_not_an_object_is_unreadable() {
    let mut checked = 0;
    for (text, what) in [
        ("null", "null"),
        ("[]", "an array"),
        ("3", "a number"),
        ("\"x\"", "a string"),
    ] {
        let p = write(&format!("top{checked}.json"), text);
        let (code, out, err) = run(&p);
        assert_eq!(code, Some(2), "{text}: {out}{err}");
        assert!(
            err.contains(&format!("holds {what}, not an object")),
            "{err}"
        );
        std::fs::remove_file(&p).ok();
        checked += 1;
    }
    assert_eq!(checked, 4);
}

#[test]
fn a_null_witness_entry_is_still_a_non_finite_number() {
    // Where a float belongs, null is how serde_json writes NaN: a rejection naming the path.
    let (text, leaf) = with_leaf_field("u", "[null]");
    let p = write("u_null.json", &text);
    let (code, out, err) = run(&p);
    assert_eq!(code, Some(1), "{out}{err}");
    assert!(
        out.contains(&format!("non-finite number at {leaf}.u[0]")),
        "{out}"
    );
    std::fs::remove_file(&p).ok();
}

#[test]
fn the_golden_certificate_is_checked_without_a_dom_of_the_file() {
    // The checker reads the text straight into its structs (no serde_json::Value of the whole
    // file): peak RSS on paper_2d went from 40 MB to 13 MB. Under 36 MB of address space (one
    // leaf thread, so the figure does not depend on the core count) the DOM reader aborted.
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../certs/paper_2d.cert.json");
    let out = Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 36000 && exec \"$0\" \"$1\"")
        .arg(env!("CARGO_BIN_EXE_dosverify-check"))
        .arg(&p)
        .env("DOSVERIFY_CHECK_THREADS", "1")
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Every partition of a certificate's JSON rewritten as a node list (schema 2's form), with
/// `schema_version` 2; returns how many partitions were rewritten.
fn to_node_lists(v: &mut serde_json::Value) -> usize {
    fn walk(v: &mut serde_json::Value) -> usize {
        let Some(obj) = v.as_object_mut() else {
            return 0;
        };
        if let (Some(l), Some(t)) = (obj.get("leaves"), obj.get("tree")) {
            let table: Vec<dosverify_check::schema::Leaf> =
                serde_json::from_value(l.clone()).unwrap();
            let nodes = dosverify_check::nodes::expand_tree(table, t.as_str().unwrap()).unwrap();
            obj.remove("leaves");
            obj.remove("tree");
            obj.insert("nodes".into(), serde_json::to_value(nodes).unwrap());
            return 1;
        }
        obj.values_mut().map(walk).sum()
    }
    v["schema_version"] = 2.into();
    walk(&mut v["conditions"])
}

#[test]
fn the_compact_form_writes_back_byte_for_byte_and_reads_as_its_node_lists() {
    let text = golden_text();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["schema_version"], 3, "the golden file is schema 3");
    assert!(v["conditions"]["c5"]["tree"].is_string());
    // Read and written again: the same bytes (the table order and the letters are canonical).
    let c: Certificate = serde_json::from_str(&text).unwrap();
    assert_eq!(serde_json::to_string(&c).unwrap(), text.trim_end());
    // The same certificate as schema 2 node lists: the same verdict and the same facts, from a
    // file about ten times larger.
    let mut old = v.clone();
    let rewritten = to_node_lists(&mut old);
    assert!(rewritten >= 5, "{rewritten} partitions");
    let old_text = serde_json::to_string(&old).unwrap();
    assert!(
        old_text.len() > 4 * text.len(),
        "node lists {} B, compact {} B",
        old_text.len(),
        text.len()
    );
    let p = write("as_schema_2.json", &old_text);
    let a = check_file(&p).unwrap();
    let b = check(&c);
    assert!(a.accepted && b.accepted, "{:?} {:?}", a.failure, b.failure);
    let facts = |r: &dosverify_check::Report| {
        r.facts
            .iter()
            .filter(|f| !f.starts_with("certificate schema_version"))
            .cloned()
            .collect::<Vec<_>>()
    };
    assert_eq!(facts(&a), facts(&b));
    let c2: Certificate = serde_json::from_str(&old_text).unwrap();
    assert_eq!(c2.conditions, c.conditions);
    std::fs::remove_file(&p).ok();
}

#[test]
fn malformed_tree_strings_are_unreadable_naming_the_field() {
    let v: serde_json::Value = serde_json::from_str(&golden_text()).unwrap();
    let tree = v["conditions"]["c4"]["tree"].as_str().unwrap().to_string();
    let rows = v["conditions"]["c4"]["leaves"].as_array().unwrap().len();
    let mut checked = 0;
    let (beyond, unused) = (
        format!("but the table has {rows} leaves"),
        format!("conditions.c4.leaves[{rows}]"),
    );
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let set_tree = |t: String| -> Edit { Box::new(move |c4| c4["tree"] = t.clone().into()) };
    let cases: Vec<(&str, Edit, &str, &str)> = vec![
        (
            "a character",
            set_tree(format!("{tree}!")),
            "conditions.c4.tree",
            "is neither a split",
        ),
        (
            "a leading zero",
            set_tree(format!("aB{}", &tree[1..])),
            "conditions.c4.tree",
            "offset 0: a leaf index starts with `a`",
        ),
        (
            "an open index",
            set_tree(format!("{tree}b")),
            "conditions.c4.tree",
            "is not ended by an uppercase letter",
        ),
        (
            "a split inside an index",
            set_tree(format!("b0A{tree}")),
            "conditions.c4.tree",
            "offset 1: a split inside the leaf index",
        ),
        (
            "a row beyond the table",
            set_tree(format!("0{tree}zzZ")),
            "conditions.c4.tree",
            &beyond,
        ),
        (
            "a huge row",
            set_tree(format!("0{tree}zzzzzzzZ")),
            "conditions.c4.tree",
            "leaf index above 4294967295",
        ),
        (
            "an unused row",
            Box::new(|c4| {
                c4["leaves"]
                    .as_array_mut()
                    .unwrap()
                    .push(serde_json::json!({"t": "excluded", "why": "spare"}))
            }),
            &unused,
            "not used by `tree`",
        ),
        (
            "no tree",
            Box::new(|c4| {
                c4.as_object_mut().unwrap().remove("tree");
            }),
            "conditions.c4.tree",
            "missing",
        ),
        (
            "a tree that is not a string",
            Box::new(|c4| c4["tree"] = serde_json::json!([0])),
            "conditions.c4.tree",
            "expected a string",
        ),
    ];
    for (what, edit, at, msg) in cases {
        let mut c = v.clone();
        edit(&mut c["conditions"]["c4"]);
        let p = write(
            &format!("tree_{checked}.json"),
            &serde_json::to_string(&c).unwrap(),
        );
        let (code, out, err) = run(&p);
        assert_eq!(code, Some(2), "{what}: {out}{err}");
        assert!(
            err.contains(&format!("field `{at}`")) && err.contains(msg),
            "{what}: {err}"
        );
        std::fs::remove_file(&p).ok();
        checked += 1;
    }
    // Both forms in one partition.
    let mut c = v.clone();
    c["conditions"]["c4"]["nodes"] = serde_json::json!([]);
    let p = write("both_forms.json", &serde_json::to_string(&c).unwrap());
    let (code, out, err) = run(&p);
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(
        err.contains("either `nodes` or `leaves` and `tree`"),
        "{err}"
    );
    std::fs::remove_file(&p).ok();
    assert_eq!(checked + 1, 10);
}
