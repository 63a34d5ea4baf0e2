//! `dosverify export-vnnlib`: a certificate's proof obligations of C2, C3 and C4 as ONNX graphs
//! and VNN-LIB properties (one instance per group of leaves, the leaves as disjuncts), with an
//! `instances.csv` as VNN-COMP uses, so that any VNN-COMP verifier can cross-check the
//! certificate. Guarantees: each instance is at least as strong as the leaves' obligations
//! (VNN-LIB comparisons are non-strict, so a violation on a boundary counts), the graphs compute
//! the certificate's `ω`, `ν` and `f` exactly over the reals (DOUBLE weights, the dynamics
//! operation by operation, `ν(x) = Σ_ij P_ij·e_i·e_j`), and every number is written as its exact
//! decimal expansion; an unknown centre `x̂ ∈ B̂` becomes extra inputs ranging over `B̂`.

use super::exact_decimal;
use crate::error::{CliError, InputError};
use crate::expr::{BinOp, Func, Node};
use crate::onnx::write::{attr_int, Builder};
use crate::partition::PartitionIndex;
use crate::schema::{Certificate, LeafKind};
use crate::system::System;
use std::fmt::Write as _;
use std::path::Path;

/// One written instance.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    pub onnx: String,
    pub vnnlib: String,
    /// `C2`, `C3`, `C4` or `C4-excluded`.
    pub condition: String,
    pub leaves: usize,
}

/// The graphs' input layout: `x` (n), then `u` (m) for step graphs, then `x̂` (n) when the
/// centre is a box.
struct Layout {
    m: usize,
    centre_box: bool,
}

fn num(v: f64) -> String {
    exact_decimal(v)
}

/// `ν(x) = Σ_ij P_ij e_i e_j`, `e = x − x̂`, as a `[1, 1]` tensor.
fn nu(b: &mut Builder, x: &str, xhat: &str, p: &[Vec<f64>]) -> String {
    let n = p.len();
    let e = b.op("Sub", &[x, xhat], vec![]);
    let col = b.ints(&[n as i64, 1]);
    let ec = b.op("Reshape", &[&e, &col], vec![]);
    let outer = b.op("Mul", &[&ec, &e], vec![]);
    let pc = b.constant(&[n, n], &p.iter().flatten().copied().collect::<Vec<_>>());
    let w = b.op("Mul", &[&outer, &pc], vec![]);
    let axes = b.ints(&[0, 1]);
    b.op("ReduceSum", &[&w, &axes], vec![attr_int("keepdims", 1)])
}

/// `ω(x) = ω̃(x, x)` as a `[1, 1]` tensor.
fn omega(b: &mut Builder, x: &str, net: &crate::schema::MlpSpec) -> String {
    let xx = b.concat(&[x, x]);
    b.mlp(&xx, net)
}

/// The dynamics `f(x, u)` as a `[1, n]` tensor, operation by operation.
fn dynamics(b: &mut Builder, sys: &System, x: &str, u: Option<&str>) -> Result<String, String> {
    let mut vars = Vec::new();
    for i in 0..sys.n {
        vars.push(b.cols(x, i, i + 1));
    }
    if let Some(u) = u {
        for j in 0..sys.m {
            vars.push(b.cols(u, j, j + 1));
        }
    }
    let mut comps = Vec::new();
    for (i, e) in sys.exprs.iter().enumerate() {
        let mut slot: Vec<String> = Vec::with_capacity(e.nodes().len());
        for node in e.nodes() {
            let s = match *node {
                Node::Num(v) => b.constant(&[1, 1], &[v]),
                Node::Var(k) => vars[k].clone(),
                Node::Neg(a) => b.op("Neg", &[&slot[a]], vec![]),
                Node::Bin(op, a, c) => {
                    let name = match op {
                        BinOp::Add => "Add",
                        BinOp::Sub => "Sub",
                        BinOp::Mul => "Mul",
                        BinOp::Div => "Div",
                    };
                    b.op(name, &[&slot[a], &slot[c]], vec![])
                }
                Node::PowI(a, k) if (0..=16).contains(&k) => {
                    if k == 0 {
                        b.constant(&[1, 1], &[1.0])
                    } else {
                        let mut acc = slot[a].clone();
                        for _ in 1..k {
                            acc = b.op("Mul", &[&acc, &slot[a]], vec![]);
                        }
                        acc
                    }
                }
                Node::Call1(Func::Sin, a) => b.op("Sin", &[&slot[a]], vec![]),
                Node::Call1(Func::Cos, a) => b.op("Cos", &[&slot[a]], vec![]),
                Node::Call1(Func::Abs, a) => {
                    // |z| = relu(z) + relu(−z)
                    let p = b.op("Relu", &[&slot[a]], vec![]);
                    let nz = b.op("Neg", &[&slot[a]], vec![]);
                    let q = b.op("Relu", &[&nz], vec![]);
                    b.op("Add", &[&p, &q], vec![])
                }
                Node::Call2(f @ (Func::Min | Func::Max), a, c) => {
                    // max(a, c) = a + relu(c − a); min(a, c) = a − relu(a − c)
                    let (l, r) = if f == Func::Max { (c, a) } else { (a, c) };
                    let d = b.op("Sub", &[&slot[l], &slot[r]], vec![]);
                    let rl = b.op("Relu", &[&d], vec![]);
                    let op = if f == Func::Max { "Add" } else { "Sub" };
                    b.op(op, &[&slot[a], &rl], vec![])
                }
                other => {
                    return Err(format!(
                        "dynamics[{i}] uses {other:?}, which the exported graphs do not support \
                         (+ − × ÷, integer powers 0..16, sin, cos, abs, min, max)"
                    ))
                }
            };
            slot.push(s);
        }
        comps.push(slot.pop().expect("an expression has a root"));
    }
    let refs: Vec<&str> = comps.iter().map(|s| s.as_str()).collect();
    Ok(b.concat(&refs))
}

fn bounds_of(layout: &Layout, b: &[[f64; 2]], u: Option<&[f64]>, centre: &[[f64; 2]]) -> String {
    let mut s = String::new();
    let mut k = 0;
    let mut bound = |s: &mut String, lo: f64, hi: f64| {
        let _ = write!(s, " (>= X_{k} {}) (<= X_{k} {})", num(lo), num(hi));
        k += 1;
    };
    for iv in b {
        bound(&mut s, iv[0], iv[1]);
    }
    if let Some(u) = u {
        for &v in u.iter().take(layout.m) {
            bound(&mut s, v, v);
        }
    }
    if layout.centre_box {
        for c in centre {
            bound(&mut s, c[0], c[1]);
        }
    }
    s
}

fn header(n_in: usize, n_out: usize, what: &str) -> String {
    let mut s = format!("; dosverify export-vnnlib: {what}\n");
    for i in 0..n_in {
        let _ = writeln!(s, "(declare-const X_{i} Real)");
    }
    for j in 0..n_out {
        let _ = writeln!(s, "(declare-const Y_{j} Real)");
    }
    s
}

/// Write the instances of `cert` into `dir` (groups of at most `group` leaves); returns them.
pub fn export(
    cert: &Certificate,
    file: &str,
    dir: &Path,
    group: usize,
    timeout: f64,
) -> Result<Vec<Instance>, CliError> {
    let model = &cert.model;
    let sys = System::from_spec(model.system.clone(), &format!("{file}: model.system"))?;
    let th = &cert.theorem;
    let (n, m) = (sys.n, sys.m);
    let centre_box = th.centre.iter().any(|c| c[0] != c[1]);
    let layout = Layout { m, centre_box };
    let group = group.max(1);
    let fail =
        |e: std::io::Error| CliError::Failed(format!("cannot write into {}: {e}", dir.display()));
    std::fs::create_dir_all(dir.join("onnx")).map_err(fail)?;
    std::fs::create_dir_all(dir.join("vnnlib")).map_err(fail)?;
    let meta = vec![(
        "dosverify.certificate.model_sha256".to_string(),
        cert.model_sha256.clone(),
    )];

    // The centre input or constant.
    let xhat_of = |b: &mut Builder, input: &str, offset: usize| -> String {
        if centre_box {
            b.cols(input, offset, offset + n)
        } else {
            let c: Vec<f64> = th.centre.iter().map(|c| c[0]).collect();
            b.constant(&[1, n], &c)
        }
    };

    // value.onnx: [ω(x), ν(x)].
    let n_val_in = n + if centre_box { n } else { 0 };
    {
        let mut b = Builder::new();
        let x = if centre_box {
            b.cols("input", 0, n)
        } else {
            "input".to_string()
        };
        let xh = xhat_of(&mut b, "input", n);
        let w = omega(&mut b, &x, &model.network);
        let v = nu(&mut b, &x, &xh, &th.p);
        b.concat(&[&w, &v]);
        b.rename_last("output");
        let bytes = b.finish(
            &[("input", vec![1, n_val_in])],
            &[("output", vec![1, 2])],
            &meta,
        );
        std::fs::write(dir.join("onnx/value.onnx"), bytes).map_err(fail)?;
    }
    // step.onnx: [ω(f) − ω(x), f]; nu_step.onnx: [ν(f) − ν(x), f].
    let n_step_in = n + m + if centre_box { n } else { 0 };
    for (name, use_nu) in [("step", false), ("nu_step", true)] {
        let mut b = Builder::new();
        let x = b.cols("input", 0, n);
        let u = (m > 0).then(|| b.cols("input", n, n + m));
        let y = dynamics(&mut b, &sys, &x, u.as_deref())
            .map_err(|e| InputError::new(file, "model.system.dynamics", e))?;
        let d = if use_nu {
            let xh = xhat_of(&mut b, "input", n + m);
            let a = nu(&mut b, &y, &xh, &th.p);
            let c = nu(&mut b, &x, &xh, &th.p);
            b.op("Sub", &[&a, &c], vec![])
        } else {
            let a = omega(&mut b, &y, &model.network);
            let c = omega(&mut b, &x, &model.network);
            b.op("Sub", &[&a, &c], vec![])
        };
        b.concat(&[&d, &y]);
        b.rename_last("output");
        let bytes = b.finish(
            &[("input", vec![1, n_step_in])],
            &[("output", vec![1, 1 + n])],
            &meta,
        );
        std::fs::write(dir.join(format!("onnx/{name}.onnx")), bytes).map_err(fail)?;
    }

    // Leaves as disjuncts.
    struct Job {
        condition: &'static str,
        onnx: &'static str,
        n_in: usize,
        n_out: usize,
        disjuncts: Vec<String>,
        leaves: usize,
    }
    let mut jobs: Vec<Job> = Vec::new();
    let tree = |p: &crate::schema::Partition, field: &str| {
        PartitionIndex::of(p).map_err(|e| InputError::new(file, field, e))
    };
    let xdom: Vec<[f64; 2]> = model.system.domain.clone();
    let step_violations = |lead: &str, bound: f64| -> Vec<String> {
        let mut v = vec![format!("{lead} (>= Y_0 {})", num(bound))];
        for (i, d) in xdom.iter().enumerate() {
            v.push(format!("{lead} (<= Y_{} {})", i + 1, num(d[0])));
            v.push(format!("{lead} (>= Y_{} {})", i + 1, num(d[1])));
        }
        v
    };
    // C3: ω(x) ≤ ω1 ∧ ν(x) ≥ c2 is impossible on every excluded or proved leaf.
    {
        let idx = tree(&cert.conditions.c3, "conditions.c3")?;
        let mut chunk = Vec::new();
        for (bx, leaf) in idx.leaves() {
            if !matches!(leaf.t, LeafKind::Excluded | LeafKind::Proved) {
                continue;
            }
            chunk.push(format!(
                "(and{} (<= Y_0 {}) (>= Y_1 {}))",
                bounds_of(&layout, &bx, None, &th.centre),
                num(th.omega1),
                num(th.c2)
            ));
        }
        push_groups(
            &mut jobs,
            "C3",
            "value",
            n_val_in,
            2,
            chunk,
            group,
            |c, o, ni, no, d, l| Job {
                condition: c,
                onnx: o,
                n_in: ni,
                n_out: no,
                disjuncts: d,
                leaves: l,
            },
        );
    }
    // C4: excluded leaves have no point of the band outside E_c2; proved leaves decrease ω.
    {
        let idx = tree(&cert.conditions.c4, "conditions.c4")?;
        let (mut ex, mut pr) = (Vec::new(), Vec::new());
        for (bx, leaf) in idx.leaves() {
            match (leaf.t, &leaf.u) {
                (LeafKind::Excluded, _) => ex.push(format!(
                    "(and{} (>= Y_0 {}) (<= Y_0 {}) (>= Y_1 {}))",
                    bounds_of(&layout, &bx, None, &th.centre),
                    num(th.omega1),
                    num(th.omega2),
                    num(th.c2)
                )),
                // The step graph takes a constant input: a leaf whose witness is the policy is
                // not exported (`run_export_vnnlib` says how many).
                (LeafKind::Proved, _) if leaf.w.is_some() => {}
                (LeafKind::Proved, u) => {
                    let u = u.clone().unwrap_or_default();
                    let lead = format!("(and{}", bounds_of(&layout, &bx, Some(&u), &th.centre));
                    let vs = step_violations(&lead, -th.delta_omega);
                    pr.push(
                        vs.iter()
                            .map(|v| format!("{v})"))
                            .collect::<Vec<_>>()
                            .join("\n  "),
                    );
                }
                _ => {}
            }
        }
        let mk = |c, o, ni, no, d, l| Job {
            condition: c,
            onnx: o,
            n_in: ni,
            n_out: no,
            disjuncts: d,
            leaves: l,
        };
        push_groups(
            &mut jobs,
            "C4-excluded",
            "value",
            n_val_in,
            2,
            ex,
            group,
            mk,
        );
        push_groups(&mut jobs, "C4", "step", n_step_in, 1 + n, pr, group, mk);
    }
    // C2: proved leaves decrease ν by δν and stay in X.
    {
        let idx = tree(&cert.conditions.c2, "conditions.c2")?;
        let mut pr = Vec::new();
        for (bx, leaf) in idx.leaves() {
            if leaf.t == LeafKind::Proved {
                let u = leaf.u.clone().unwrap_or_default();
                let lead = format!("(and{}", bounds_of(&layout, &bx, Some(&u), &th.centre));
                let vs = step_violations(&lead, -th.delta_nu);
                pr.push(
                    vs.iter()
                        .map(|v| format!("{v})"))
                        .collect::<Vec<_>>()
                        .join("\n  "),
                );
            }
        }
        push_groups(
            &mut jobs,
            "C2",
            "nu_step",
            n_step_in,
            1 + n,
            pr,
            group,
            |c, o, ni, no, d, l| Job {
                condition: c,
                onnx: o,
                n_in: ni,
                n_out: no,
                disjuncts: d,
                leaves: l,
            },
        );
    }
    let mut out = Vec::new();
    let mut csv = String::new();
    for (k, job) in jobs.iter().enumerate() {
        let name = format!(
            "vnnlib/{}_{k:05}.vnnlib",
            job.condition.to_lowercase().replace('-', "_")
        );
        let mut text = header(
            job.n_in,
            job.n_out,
            &format!("{} ({} leaves)", job.condition, job.leaves),
        );
        let _ = writeln!(text, "(assert (or\n  {}\n))", job.disjuncts.join("\n  "));
        std::fs::write(dir.join(&name), text).map_err(fail)?;
        let onnx = format!("onnx/{}.onnx", job.onnx);
        let _ = writeln!(csv, "{onnx},{name},{timeout}");
        out.push(Instance {
            onnx,
            vnnlib: name,
            condition: job.condition.to_string(),
            leaves: job.leaves,
        });
    }
    std::fs::write(dir.join("instances.csv"), csv).map_err(fail)?;
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn push_groups<J>(
    jobs: &mut Vec<J>,
    condition: &'static str,
    onnx: &'static str,
    n_in: usize,
    n_out: usize,
    disjuncts: Vec<String>,
    group: usize,
    mk: impl Fn(&'static str, &'static str, usize, usize, Vec<String>, usize) -> J,
) {
    for c in disjuncts.chunks(group) {
        jobs.push(mk(condition, onnx, n_in, n_out, c.to_vec(), c.len()));
    }
}
