//! ONNX import and export: the committed fixtures (made by `tests/data/onnx/make_fixtures.py`
//! with the `onnx` package) import to graphs that match onnx's own reference evaluator, the MLP
//! recogniser maps PyTorch's export patterns (Gemm, MatMul + Add, LeakyRelu, Sub, Neg, Constant,
//! clamps by Clip, Max/Min and Relu) exactly, an exported model imports back bit for bit and
//! certifies to a byte-identical certificate, and bad files are exit-2 errors naming the node.

use dosverify::interval::Interval;
use dosverify::onnx::{model, read};
use dosverify::schema::ModelFile;
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    Path::new("tests/data/onnx").join(format!("{name}.onnx"))
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dosverify-onnx-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn golden() -> ModelFile {
    let t = std::fs::read_to_string("certs/paper_2d.model.json").unwrap();
    serde_json::from_str(&t).unwrap()
}

/// Every fixture computes what onnx's reference evaluator computed (float32 there, reals here),
/// and interval evaluation at the point encloses the graph's f64 value. Counts the points.
#[test]
fn fixtures_match_the_onnx_reference_evaluator() {
    let text = std::fs::read_to_string("tests/data/onnx/reference.json").unwrap();
    let refs: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text).unwrap();
    let mut checked = 0;
    for (name, rows) in &refs {
        let imp = read::read(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        for row in rows.as_array().unwrap() {
            let r: Vec<f64> = row
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let (x, y) = r.split_at(2);
            let got = imp.graph.outputs_f64(x);
            let enc = imp
                .graph
                .outputs_interval(&x.iter().map(|&v| Interval::point(v)).collect::<Vec<_>>());
            assert_eq!(got.len(), y.len(), "{name}");
            for ((g, e), want) in got.iter().zip(&enc).zip(y) {
                assert!(
                    (g - want).abs() <= 1e-5 * (1.0 + want.abs()),
                    "{name}: {g} vs {want}"
                );
                assert!(e.contains(*g), "{name}: {g} outside {e:?}");
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 6 * 20);
}

/// The recogniser's MLP computes the fixture's function (the value networks embedded exactly,
/// the policies with their clamps as ReLU layers).
#[test]
fn recognised_mlps_compute_the_graph() {
    let mut checked = 0;
    for name in ["value_gemm", "value_matmul"] {
        let imp = read::read(&fixture(name)).unwrap();
        let (spec, how) = model::value_network(&imp, 2).unwrap();
        assert!(how.contains("exact"), "{how}");
        // ω(x) = ω̃(x, x): the folded first layer is exactly the file's.
        let direct = dosverify::onnx::mlp::extract(&imp).unwrap();
        for (row, orig) in spec.layers[0].weights.iter().zip(&direct.layers[0].weights) {
            for j in 0..2 {
                assert_eq!(row[j] + row[2 + j], orig[j]);
            }
        }
        let net = dosverify::certify::net::StateNet::new(&spec, 2).unwrap();
        for k in 0..50 {
            let x = [(k as f64 * 0.37).sin(), (k as f64 * 0.91).cos()];
            let a = net.eval(&x);
            let b = imp.graph.outputs_f64(&x)[0];
            assert!(
                (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                "{name}: {a} vs {b}"
            );
            let enc = net.bounds(&[Interval::point(x[0]), Interval::point(x[1])]);
            assert!(enc.contains(b) || (enc.lo - b).abs() < 1e-12, "{name}");
            checked += 1;
        }
    }
    for name in ["policy_clip", "policy_maxmin", "policy_relu_clamp"] {
        let imp = read::read(&fixture(name)).unwrap();
        let spec = model::policy_network(&imp, 2, 1).unwrap();
        // A policy MLP without the embedding: evaluate it layer by layer.
        for k in 0..50 {
            let x = [1.5 * (k as f64 * 0.37).sin(), 1.5 * (k as f64 * 0.91).cos()];
            let mut a = x.to_vec();
            for (l, layer) in spec.layers.iter().enumerate() {
                a = layer
                    .weights
                    .iter()
                    .zip(&layer.biases)
                    .map(|(w, b)| {
                        let z = b + w.iter().zip(&a).map(|(w, v)| w * v).sum::<f64>();
                        if l + 1 < spec.layers.len() {
                            z.max(0.0)
                        } else {
                            z
                        }
                    })
                    .collect();
            }
            let b = imp.graph.outputs_f64(&x)[0];
            assert!((a[0] - b).abs() <= 1e-12, "{name}: {} vs {b}", a[0]);
            assert!((-0.5..=0.5).contains(&a[0]));
            checked += 1;
        }
    }
    assert_eq!(checked, 250);
}

/// export-onnx then import gives the golden model's network bit for bit.
#[test]
fn exported_networks_import_back_bit_for_bit() {
    let m = golden();
    let bytes = model::export_value(&m);
    let imp = read::decode(&bytes, "exported").unwrap();
    let (spec, _) = model::value_network(&imp, 2).unwrap();
    assert_eq!(spec, m.network);
    assert_eq!(
        imp.meta(model::META_KEY),
        Some(model::metadata(&m).as_str())
    );
}

/// The round trip of the issue: export the 2-D golden model's network, import it with the
/// system file, certify both: byte-identical certificates.
#[test]
fn round_trip_certifies_byte_identically() {
    let d = tmp("roundtrip");
    let onnx = d.join("omega.onnx");
    let st = bin()
        .args([
            "export-onnx",
            "certs/paper_2d.model.json",
            "--as",
            "value",
            "-o",
        ])
        .arg(&onnx)
        .status()
        .unwrap();
    assert!(st.success());
    let imported = d.join("imported.model.json");
    let o = bin()
        .args(["import"])
        .arg(&onnx)
        .args([
            "--as",
            "value",
            "--system",
            "certs/paper_2d.system.json",
            "--quiet",
            "-o",
        ])
        .arg(&imported)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (c1, c2) = (d.join("golden.cert.json"), d.join("imported.cert.json"));
    for (m, c) in [
        (Path::new("certs/paper_2d.model.json"), &c1),
        (imported.as_path(), &c2),
    ] {
        let o = bin()
            .arg("certify")
            .arg(m)
            .args(["--quiet", "-o"])
            .arg(c)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (a, b) = (std::fs::read(&c1).unwrap(), std::fs::read(&c2).unwrap());
    assert!(a.len() > 1000);
    assert!(a == b, "the certificates differ");
    std::fs::remove_dir_all(&d).ok();
}

/// An `n`-input value network imported with the tool's own baseline makes a model that
/// certifies and is ACCEPTED by the checker.
#[test]
fn imported_value_network_certifies_and_checks() {
    let d = tmp("value");
    let out = d.join("m.json");
    let o = bin()
        .arg("import")
        .arg(fixture("value_gemm"))
        .args([
            "--as",
            "value",
            "--system",
            "certs/paper_2d.system.json",
            "--quiet",
            "-o",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: ModelFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    // The tool's own baseline, exactly as `dosverify baseline` (and so `train`) computes it.
    let o = bin()
        .args([
            "baseline",
            "certs/paper_2d.system.json",
            "--json",
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let b: dosverify::schema::BaselineSpec = serde_json::from_value(v["baseline"].clone()).unwrap();
    assert_eq!(m.baseline, b);
    assert_eq!(m.training["source"], "onnx");
    assert_eq!(m.network.layers[0].weights[0].len(), 4);
    let cert = d.join("c.json");
    let o = bin()
        .arg("certify")
        .arg(&out)
        .args(["--quiet", "-o"])
        .arg(&cert)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin().arg("check").arg(&cert).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    assert!(String::from_utf8_lossy(&o.stdout).contains("ACCEPTED"));
    std::fs::remove_dir_all(&d).ok();
}

/// `--as policy` adds `π̃` to a model; export-onnx of the policy imports back bit for bit.
#[test]
fn policy_import_and_export() {
    let d = tmp("policy");
    let out = d.join("p.json");
    let o = bin()
        .arg("import")
        .arg(fixture("policy_clip"))
        .args([
            "--as",
            "policy",
            "--model",
            "certs/paper_2d.model.json",
            "--centre",
            "equilibrium",
            "-o",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: ModelFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let p = m.policy.clone().expect("a policy");
    assert_eq!(p.centre, "equilibrium");
    assert_eq!(m.network, golden().network);
    let bytes = model::export_policy(&m).unwrap();
    let imp = read::decode(&bytes, "policy").unwrap();
    assert_eq!(model::policy_network(&imp, 2, 1).unwrap(), p.network);
    std::fs::remove_dir_all(&d).ok();
}

/// Bad files: exit 2, the message names the node and op (or the input, or the size limit);
/// nothing panics. Counts the cases.
#[test]
fn bad_onnx_files_are_named_input_errors() {
    let cases: &[(&str, &[&str])] = &[
        ("bad_op", &["graph.node[0]", "op Tanh", "not supported"]),
        (
            "bad_dynamic_reshape",
            &["graph.node[0]", "op Cast", "cannot be fixed at import"],
        ),
        ("bad_int_input", &["graph.input[0]", "INT64"]),
        ("bad_bool_weight", &["graph.initializer[0]", "BOOL"]),
        ("bad_no_shape", &["graph.input[0]", "no shape"]),
        (
            "bad_huge_constant",
            &["graph.node[0]", "ConstantOfShape", "exceeds the limit"],
        ),
        ("bad_truncated", &["not an ONNX model"]),
        ("bad_skip_connection", &["graph.node[", "skip connection"]),
    ];
    let d = tmp("bad");
    for (name, want) in cases {
        let o = bin()
            .arg("import")
            .arg(fixture(name))
            .args([
                "--as",
                "value",
                "--system",
                "certs/paper_2d.system.json",
                "--quiet",
                "-o",
            ])
            .arg(d.join("m.json"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
        for w in *want {
            assert!(err.contains(w), "{name}: `{w}` not in: {err}");
        }
    }
    // The opset-9 forms (attributes for Slice, Unsqueeze, ReduceSum, Clip) import as a policy.
    let o = bin()
        .arg("import")
        .arg(fixture("old_opset"))
        .args([
            "--as",
            "policy",
            "--model",
            "certs/paper_2d.model.json",
            "-o",
        ])
        .arg(d.join("m.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&d).ok();
}

/// A hostile file: a tensor declaring billions of elements is refused before allocation.
#[test]
fn huge_declared_tensors_are_refused_before_allocation() {
    use dosverify::onnx::proto::{tensor_proto, GraphProto, ModelProto, TensorProto};
    use prost::Message;
    let t = TensorProto {
        name: Some("w".into()),
        dims: vec![1 << 31, 1 << 31],
        data_type: Some(tensor_proto::DataType::Float as i32),
        ..Default::default()
    };
    let m = ModelProto {
        graph: Some(GraphProto {
            initializer: vec![t],
            ..Default::default()
        }),
        ..Default::default()
    };
    let e = read::decode(&m.encode_to_vec(), "hostile").unwrap_err();
    assert!(e.to_string().contains("exceeds the limit"), "{e}");
    assert!(e.field.contains("initializer[0]"), "{e}");
}
