//! The VNN-LIB verifier and exporter: one sampling soundness test per graph op (each ONNX op
//! lowered, its IBP and CROWN bounds checked against an independent f64 evaluation), answers
//! known both ways on an LSNC-kind instance (the property made false by raising ρ never comes
//! back `unsat`, and its counterexample is proved in interval arithmetic), the exported
//! obligations of the 2-D golden certificate answered `unsat`, the VNN-COMP result format, and
//! bad properties as exit-2 errors naming the line.

use dosverify::graph::crown::{output_sup, refined_bounds, Plan, Scratch};
use dosverify::interval::Interval;
use dosverify::onnx::read;
use dosverify::onnx::write::{attr_float, attr_int, Builder};
use dosverify::vnnlib::verify::{proves_violation, verify, Answer, Settings};
use dosverify::vnnlib::{self, lsnc};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dosverify-vnnlib-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

type Reference = fn(&[f64]) -> Vec<f64>;

/// One graph per op (input `[1, 3]`), with its reference semantics written out here.
fn op_graphs() -> Vec<(&'static str, Vec<u8>, Reference)> {
    let mut out: Vec<(&'static str, Vec<u8>, Reference)> = Vec::new();
    let mut mk =
        |name: &'static str, f: &dyn Fn(&mut Builder) -> String, n_out: usize, r: Reference| {
            let mut b = Builder::new();
            f(&mut b);
            b.rename_last("y");
            out.push((
                name,
                b.finish(&[("x", vec![1, 3])], &[("y", vec![1, n_out])], &[]),
                r,
            ));
        };
    mk(
        "MatMul",
        &|b| {
            let w = b.constant(&[3, 2], &[0.5, -1.0, 2.0, 0.25, -0.75, 1.5]);
            b.op("MatMul", &["x", &w], vec![])
        },
        2,
        |x| {
            vec![
                0.5 * x[0] + 2.0 * x[1] - 0.75 * x[2],
                -x[0] + 0.25 * x[1] + 1.5 * x[2],
            ]
        },
    );
    mk(
        "Gemm",
        &|b| {
            let w = b.constant(&[2, 3], &[0.5, -1.0, 2.0, 0.25, -0.75, 1.5]);
            let c = b.constant(&[2], &[0.1, -0.2]);
            b.op(
                "Gemm",
                &["x", &w, &c],
                vec![attr_int("transB", 1), attr_float("alpha", 2.0)],
            )
        },
        2,
        |x| {
            vec![
                2.0 * (0.5 * x[0] - x[1] + 2.0 * x[2]) + 0.1,
                2.0 * (0.25 * x[0] - 0.75 * x[1] + 1.5 * x[2]) - 0.2,
            ]
        },
    );
    mk(
        "Add",
        &|b| {
            let c = b.constant(&[3], &[1.0, 2.0, 3.0]);
            b.op("Add", &["x", &c], vec![])
        },
        3,
        |x| vec![x[0] + 1.0, x[1] + 2.0, x[2] + 3.0],
    );
    mk(
        "Sub",
        &|b| {
            let s = b.cols("x", 1, 2);
            b.op("Sub", &["x", &s], vec![])
        },
        3,
        |x| vec![x[0] - x[1], 0.0, x[2] - x[1]],
    );
    mk(
        "Mul",
        &|b| {
            let s = b.cols("x", 0, 1);
            b.op("Mul", &["x", &s], vec![])
        },
        3,
        |x| vec![x[0] * x[0], x[1] * x[0], x[2] * x[0]],
    );
    mk(
        "Div",
        &|b| {
            let c = b.constant(&[1], &[0.486]);
            b.op("Div", &["x", &c], vec![])
        },
        3,
        |x| vec![x[0] / 0.486, x[1] / 0.486, x[2] / 0.486],
    );
    mk("Neg", &|b| b.op("Neg", &["x"], vec![]), 3, |x| {
        vec![-x[0], -x[1], -x[2]]
    });
    mk("Sin", &|b| b.op("Sin", &["x"], vec![]), 3, |x| {
        vec![x[0].sin(), x[1].sin(), x[2].sin()]
    });
    mk("Cos", &|b| b.op("Cos", &["x"], vec![]), 3, |x| {
        vec![x[0].cos(), x[1].cos(), x[2].cos()]
    });
    mk("Relu", &|b| b.op("Relu", &["x"], vec![]), 3, |x| {
        x.iter().map(|v| v.max(0.0)).collect()
    });
    mk(
        "LeakyRelu",
        &|b| b.op("LeakyRelu", &["x"], vec![attr_float("alpha", 0.1)]),
        3,
        |x| {
            x.iter()
                .map(|&v| if v >= 0.0 { v } else { 0.1f32 as f64 * v })
                .collect()
        },
    );
    mk("Slice", &|b| b.cols("x", 1, 3), 2, |x| vec![x[1], x[2]]);
    mk(
        "Concat",
        &|b| {
            let s = b.cols("x", 2, 3);
            b.concat(&["x", &s])
        },
        4,
        |x| vec![x[0], x[1], x[2], x[2]],
    );
    mk(
        "ReduceSum",
        &|b| {
            let a = b.ints(&[1]);
            b.op("ReduceSum", &["x", &a], vec![attr_int("keepdims", 1)])
        },
        1,
        |x| vec![x[0] + x[1] + x[2]],
    );
    mk(
        "Constant+Shape+Gather+Unsqueeze+Reshape",
        &|b| {
            let s = b.op("Shape", &["x"], vec![]);
            let i = b.ints(&[1]);
            let g = b.op("Gather", &[&s, &i], vec![attr_int("axis", 0)]);
            let one = b.ints(&[1]);
            let t = b.op("Concat", &[&one, &g], vec![attr_int("axis", 0)]);
            let r = b.op("Reshape", &["x", &t], vec![]);
            let z = b.ints(&[0]);
            let u = b.op("Unsqueeze", &[&r, &z], vec![]);
            let r = b.op("Reshape", &[&u, &t], vec![]);
            // The shapes are fixed at import; the values pass through.
            b.op("Sin", &[&r], vec![])
        },
        3,
        |x| vec![x[0].sin(), x[1].sin(), x[2].sin()],
    );
    mk(
        "ConstantOfShape",
        &|b| {
            let s = b.op("Shape", &["x"], vec![]);
            let z = b.op("ConstantOfShape", &[&s], vec![]);
            let c = b.op("Cos", &[&z], vec![]);
            b.op("Mul", &["x", &c], vec![])
        },
        3,
        |x| x.to_vec(),
    );
    mk(
        "Sqr and products",
        &|b| {
            let p = b.op("Mul", &["x", "x"], vec![]);
            let s = b.cols("x", 2, 3);
            let q = b.op("Mul", &[&p, &s], vec![]);
            b.op("Cos", &[&q], vec![])
        },
        3,
        |x| {
            vec![
                (x[0] * x[0] * x[2]).cos(),
                (x[1] * x[1] * x[2]).cos(),
                (x[2] * x[2] * x[2]).cos(),
            ]
        },
    );
    out
}

/// Per op: IBP and CROWN (refined intermediates, output bounds in random directions) contain
/// the reference values at sampled points of random boxes. Counts the samples per op.
#[test]
fn every_op_bounds_contain_sampled_values() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(26);
    let mut s = Scratch::default();
    let graphs = op_graphs();
    assert_eq!(graphs.len(), 17);
    for (name, bytes, reference) in &graphs {
        let imp = read::decode(bytes, name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let g = &imp.graph;
        let plan = Plan::new(g);
        let mut checked = 0;
        for _ in 0..100 {
            let w = 10f64.powf(rng.gen_range(-4.0..0.5));
            let x: Vec<Interval> = (0..3)
                .map(|_| {
                    let c = rng.gen_range(-2.0..2.0);
                    Interval::new(c - w, c + w)
                })
                .collect();
            let ibp = g.outputs_interval(&x);
            let v = refined_bounds(g, &plan, &x, &mut s);
            let dirs: Vec<Vec<(usize, f64)>> = (0..2)
                .map(|_| {
                    (0..g.outputs.len())
                        .map(|j| (j, rng.gen_range(-1.0..1.0)))
                        .collect()
                })
                .collect();
            let sups: Vec<f64> = dirs
                .iter()
                .map(|a| output_sup(g, &v, &x, a, &mut s).0)
                .collect();
            for _ in 0..20 {
                let p: Vec<f64> = x.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
                let want = reference(&p);
                assert_eq!(want.len(), g.outputs.len(), "{name}");
                let tol = |v: f64| 1e-9 * (1.0 + v.abs());
                for (j, &y) in want.iter().enumerate() {
                    assert!(
                        ibp[j].lo - tol(y) <= y && y <= ibp[j].hi + tol(y),
                        "{name}: IBP {:?} misses {y}",
                        ibp[j]
                    );
                    let o = v[g.outputs[j] as usize];
                    assert!(
                        o.lo - tol(y) <= y && y <= o.hi + tol(y),
                        "{name}: refined {o:?} misses {y}"
                    );
                }
                for (a, sup) in dirs.iter().zip(&sups) {
                    let val: f64 = a.iter().map(|&(j, c)| c * want[j]).sum();
                    assert!(val <= sup + tol(val), "{name}: CROWN sup {sup} below {val}");
                }
                checked += 1;
            }
        }
        assert_eq!(checked, 2000, "{name}");
    }
}

/// The LSNC-kind instance at a small ρ is `unsat`; with ρ raised past a sampled violation (on a
/// box around it) it is `sat`, never `unsat`, and the counterexample is proved by interval
/// evaluation and written in VNN-COMP's format.
#[test]
fn lsnc_instance_known_both_ways() {
    let design = lsnc::design([0.02; 6], 0.02);
    let imp = read::decode(&lsnc::onnx(&design), "lsnc").unwrap();
    let g = &imp.graph;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut crit, mut at) = (f64::INFINITY, vec![0.0; 6]);
    for _ in 0..100_000 {
        let x: Vec<f64> = lsnc::LIMITS
            .iter()
            .map(|&l| rng.gen_range(-l..=l))
            .collect();
        let y = g.outputs_f64(&x);
        let out = (0..6).any(|i| y[2 + i].abs() > lsnc::LIMITS[i] + lsnc::TOLERANCE);
        if (y[0] <= -lsnc::TOLERANCE || out) && y[1] < crit {
            crit = y[1];
            at = x;
        }
    }
    assert!(
        crit.is_finite() && crit > 0.1,
        "sampled violation level {crit}"
    );
    let st = Settings {
        timeout: Some(std::time::Duration::from_secs(120)),
        ..Default::default()
    };
    // True: a small level on a sub-box.
    let (lo, hi) = lsnc::sub_box(2024, 1);
    let text = lsnc::property(&lo, &hi, 0.1 * crit);
    let prop = vnnlib::parse(&text, "true", 6, 8).unwrap();
    let (ans, stats) = verify(g, &prop, &st);
    assert_eq!(ans, Answer::Unsat, "{stats:?}");
    assert!(stats.boxes > 1, "the instance must not be trivial");
    // False: a half-width box around the violation, ρ above its level.
    let lo: Vec<f64> = (0..6)
        .map(|i| (at[i] - lsnc::LIMITS[i] / 2.0).clamp(-lsnc::LIMITS[i], 0.0))
        .collect();
    let hi: Vec<f64> = (0..6).map(|i| lo[i] + lsnc::LIMITS[i]).collect();
    let text = lsnc::property(&lo, &hi, 2.0 * crit);
    let prop = vnnlib::parse(&text, "false", 6, 8).unwrap();
    let (ans, _) = verify(g, &prop, &st);
    match &ans {
        Answer::Sat { x, y } => {
            assert!(prop.terms.iter().any(|t| proves_violation(g, &prop, t, x)));
            assert_eq!(y, &g.outputs_f64(x));
            let f = ans.result_file();
            assert!(f.starts_with("sat\n((X_0 "), "{f}");
            assert!(f.trim_end().ends_with("))") && f.contains("(Y_7 "), "{f}");
        }
        other => panic!("a false property answered {other:?}"),
    }
}

/// The 2-D golden certificate's obligations exported as VNN-COMP instances: our own verifier
/// answers `unsat` on a sample of each condition's instances (through the CLI, result files).
#[test]
fn exported_golden_obligations_are_unsat() {
    let d = tmp("export");
    let o = bin()
        .args([
            "export-vnnlib",
            "certs/paper_2d.cert.json",
            "--group",
            "8",
            "-o",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(d.join("instances.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    let mut checked = 0;
    for cond in ["c2_", "c3_", "c4_0", "c4_excluded"] {
        let of: Vec<&Vec<&str>> = rows.iter().filter(|r| r[1].contains(cond)).collect();
        assert!(!of.is_empty(), "no {cond} instances");
        // The first, the middle and the last instance of the condition.
        let picks = [0, of.len() / 2, of.len() - 1];
        for &k in &picks {
            let r = of[k];
            let res = d.join(format!("result_{checked}.txt"));
            let o = bin()
                .arg("vnnlib")
                .arg(d.join(r[0]))
                .arg(d.join(r[1]))
                .args(["--timeout", "60", "--quiet", "-o"])
                .arg(&res)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            assert_eq!(
                std::fs::read_to_string(&res).unwrap(),
                "unsat\n",
                "{}",
                r[1]
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 12);
    std::fs::remove_dir_all(&d).ok();
}

/// Bad properties: exit 2, the message names the line; nothing panics. Counts the cases.
#[test]
fn bad_properties_name_the_line() {
    let d = tmp("bad");
    let mut b = Builder::new();
    b.op("Relu", &["x"], vec![]);
    b.rename_last("y");
    let onnx = d.join("relu.onnx");
    std::fs::write(
        &onnx,
        b.finish(&[("x", vec![1, 2])], &[("y", vec![1, 2])], &[]),
    )
    .unwrap();
    let decl = "(declare-const X_0 Real)\n(declare-const X_1 Real)\n(declare-const Y_0 Real)\n";
    let bounds =
        "(assert (>= X_0 -1))\n(assert (<= X_0 1))\n(assert (>= X_1 -1))\n(assert (<= X_1 1))\n";
    let cases: Vec<(String, &[&str])> = vec![
        (
            format!("{decl}{bounds}(assert (<= Y_1 0))\n"),
            &["line 8", "`Y_1` is not declared"],
        ),
        (
            format!("{decl}{bounds}(assert (<= Z 0))\n"),
            &["line 8", "`Z`"],
        ),
        (
            format!("{decl}(declare-const Y_5 Real)\n"),
            &["line 4", "outputs"],
        ),
        (
            format!("{decl}(declare-const foo Real)\n"),
            &["line 4", "neither"],
        ),
        (
            format!("{decl}{bounds}(assert (< Y_0 0))\n"),
            &["line 8", "unknown operator `<`"],
        ),
        (
            format!("{decl}{bounds}(assert (<= Y_0 (+ X_0 1)))\n"),
            &["line 8", "no arithmetic"],
        ),
        (format!("{decl}{bounds}(assert (<= Y_0 0)\n"), &["unclosed"]),
        (format!("{decl}(assert (<= Y_0 0))\n"), &["X_0", "bound"]),
        (
            format!("{decl}(check-sat)\n"),
            &["line 4", "unknown command"],
        ),
    ];
    let mut checked = 0;
    for (text, want) in &cases {
        let p = d.join("p.vnnlib");
        std::fs::write(&p, text).unwrap();
        let o = bin()
            .arg("vnnlib")
            .arg(&onnx)
            .arg(&p)
            .arg("--quiet")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{text}: {err}");
        assert!(!err.contains("panicked"));
        for w in *want {
            assert!(err.contains(w), "`{w}` not in: {err}");
        }
        checked += 1;
    }
    assert_eq!(checked, 9);
    // A valid property answers through the CLI: relu(x) ≤ -0.5 is impossible.
    let p = d.join("ok.vnnlib");
    std::fs::write(&p, format!("{decl}{bounds}(assert (<= Y_0 -0.5))\n")).unwrap();
    let o = bin()
        .arg("vnnlib")
        .arg(&onnx)
        .arg(&p)
        .arg("--quiet")
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "unsat");
    std::fs::remove_dir_all(&d).ok();
}
