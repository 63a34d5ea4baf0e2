//! `dosverify export-controller CERT.json --format c|rust|json -o DIR`: the certified switching
//! controller of `crate::controller` as tables for a device — C99 with no heap (`c.rs`), a
//! `no_std` Rust file (`rust.rs`), or compact JSON tables (this file). Guarantee: the tables are
//! read off the tool's own `Controller` (its trees, witnesses, `ν` centre, gains, networks, and
//! `π̃(x*)` computed by the same code), and the generated code performs the same f64 operations
//! in the same order as `Controller::input`, so with IEEE double arithmetic and no FMA
//! contraction its output is bit-identical (tests/export_controller.rs compares them).

mod c;
mod rust;

use crate::controller::{ControlError, Controller, Mode};
use crate::error::{CliError, InputError};
use crate::partition::PartitionIndex;
use crate::schema::{Certificate, LayerSpec, LeafKind, Node};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Status codes of the generated `dosverify_control` (and of [`status`]): which branch of the
/// switching rule gave the input (`>= 0`), or why there is none (`< 0`).
pub const LINEAR: i32 = 0;
pub const SATURATED: i32 = 1;
pub const C2_WITNESS: i32 = 2;
pub const C4_WITNESS: i32 = 3;
pub const C5_WITNESS: i32 = 4;
pub const C5_POLICY: i32 = 5;
pub const BAD_STATE: i32 = -1;
pub const OUTSIDE: i32 = -2;
pub const NO_WITNESS: i32 = -3;

/// The status code of a result of `Controller::input`, with the C5 layer and hold (0, 0 inside
/// D or on error).
pub fn status(r: &Result<(Vec<f64>, Mode), ControlError>) -> (i32, u32, u32) {
    match r {
        Ok((_, Mode::Linear)) => (LINEAR, 0, 0),
        Ok((_, Mode::Saturated)) => (SATURATED, 0, 0),
        Ok((_, Mode::EllipsoidWitness)) => (C2_WITNESS, 0, 0),
        Ok((_, Mode::ValueWitness)) => (C4_WITNESS, 0, 0),
        Ok((_, Mode::Extension { layer, hold })) => (C5_WITNESS, *layer, *hold),
        Ok((_, Mode::ExtensionPolicy { layer, hold })) => (C5_POLICY, *layer, *hold),
        Err(ControlError::BadState { .. }) => (BAD_STATE, 0, 0),
        Err(ControlError::OutsideD { .. }) => (OUTSIDE, 0, 0),
        Err(ControlError::NoWitness { .. }) => (NO_WITNESS, 0, 0),
    }
}

/// Leaf flags: the leaf's witness may be used (C2/C4 `proved`, C5 `reach`), the C4 leaf is
/// marked `d`, the C5 leaf's witness is the policy.
pub const USABLE: u8 = 1;
pub const IN_D: u8 = 2;
pub const POLICY: u8 = 4;

/// One partition as the generated code walks it: per node its split dimension (`-1`: leaf),
/// the split's midpoint `0.5*(lo + hi)` (as `PartitionIndex::find` computes it) and `next`
/// (a split's upper child; a leaf's row in [`Tables::leaves`]); `compact` is the preorder with
/// `d` for a split and `-(1 + row)` for a leaf (the JSON form: midpoints follow from `region`).
#[derive(Clone, Debug)]
pub struct Tree {
    pub name: &'static str,
    pub region: Vec<[f64; 2]>,
    pub dim: Vec<i8>,
    pub mid: Vec<f64>,
    pub next: Vec<u32>,
    pub compact: Vec<i64>,
    /// Longest root-to-leaf path (splits); the walk's stack needs `depth + 1` entries.
    pub depth: usize,
}

/// A leaf's data: flags, witness row (in [`Tables::witnesses`], `m` entries per row), C5 layer
/// and hold (0 elsewhere).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LeafRow {
    pub flags: u8,
    pub witness: u32,
    pub layer: u32,
    pub hold: u32,
}

/// A dense layer, weights `out × in` row-major.
#[derive(Clone, Debug)]
pub struct Layer {
    pub fin: usize,
    pub fout: usize,
    pub w: Vec<f64>,
    pub b: Vec<f64>,
}

/// The policy `π`: its network, whether it is centred (`u* + π̃(x) − π̃(x*)`), and `π̃(x*)`.
#[derive(Clone, Debug)]
pub struct PolicyTab {
    pub layers: Vec<Layer>,
    pub centred: bool,
    pub at_eq: Vec<f64>,
}

/// Everything the generated controller needs, read off a `Controller`.
#[derive(Clone, Debug)]
pub struct Tables {
    pub n: usize,
    pub m: usize,
    pub x_box: Vec<[f64; 2]>,
    pub u_box: Vec<[f64; 2]>,
    pub x_eq: Vec<f64>,
    pub u_eq: Vec<f64>,
    /// `ν`'s f64 centre (the midpoints of the certificate's centre box).
    pub nu_mid: Vec<f64>,
    pub p: Vec<f64>,
    pub k: Vec<f64>,
    pub c1: f64,
    pub cm: f64,
    pub c2: f64,
    pub omega2: f64,
    /// The start of the feedback's sum: what this toolchain's `Iterator::sum::<f64>` starts
    /// from (`-0.0` since Rust 1.81, `0.0` before), so the C code adds the same zeros.
    pub sum0: f64,
    pub omega: Vec<Layer>,
    pub policy: Option<PolicyTab>,
    pub witnesses: Vec<f64>,
    pub leaves: Vec<LeafRow>,
    pub c2_tree: Tree,
    pub c4_tree: Tree,
    pub c5_tree: Option<Tree>,
    pub cert_sha256: String,
    pub model_sha256: String,
    pub system_name: String,
}

impl Tables {
    /// The widest layer of either network (the generated code's activation buffers).
    pub fn wmax(&self) -> usize {
        let nets = std::iter::once(&self.omega).chain(self.policy.as_ref().map(|p| &p.layers));
        nets.flat_map(|ls| ls.iter().flat_map(|l| [l.fin, l.fout]))
            .max()
            .unwrap_or(1)
    }

    /// The walk's stack size: the deepest tree plus one.
    pub fn stack(&self) -> usize {
        self.trees().map(|t| t.depth + 1).max().unwrap_or(1)
    }

    pub fn trees(&self) -> impl Iterator<Item = &Tree> {
        [&self.c2_tree, &self.c4_tree]
            .into_iter()
            .chain(self.c5_tree.as_ref())
    }
}

fn layers(spec: &[LayerSpec]) -> Vec<Layer> {
    spec.iter()
        .map(|l| Layer {
            fin: l.weights.first().map_or(0, |r| r.len()),
            fout: l.weights.len(),
            w: l.weights.iter().flatten().copied().collect(),
            b: l.biases.clone(),
        })
        .collect()
}

/// Build a tree's tables; `row` gives a leaf's row in the leaf table (`None`: not usable).
fn tree(
    name: &'static str,
    idx: &PartitionIndex,
    mut row: impl FnMut(&crate::schema::Leaf) -> u32,
) -> Tree {
    let nodes = idx.nodes();
    let len = nodes.len();
    let mut t = Tree {
        name,
        region: idx.region.clone(),
        dim: vec![-1; len],
        mid: vec![0.0; len],
        next: vec![0; len],
        compact: vec![0; len],
        depth: 0,
    };
    // Preorder with the boxes, exactly as PartitionIndex builds them.
    let mut stack = vec![(0usize, idx.region.clone(), 0usize)];
    while let Some((pos, bx, depth)) = stack.pop() {
        t.depth = t.depth.max(depth);
        match &nodes[pos] {
            Node::Leaf(l) => {
                let r = row(l);
                t.next[pos] = r;
                t.compact[pos] = -1 - i64::from(r);
            }
            Node::Split(d) => {
                let d = *d;
                let [lo, hi] = bx[d];
                let mid = 0.5 * (lo + hi);
                let (lower, upper) = idx.children(pos).expect("a split has children");
                t.dim[pos] = d as i8;
                t.mid[pos] = mid;
                t.next[pos] = upper as u32;
                t.compact[pos] = d as i64;
                let mut up = bx.clone();
                up[d] = [mid, hi];
                let mut low = bx;
                low[d] = [lo, mid];
                stack.push((upper, up, depth + 1));
                stack.push((lower, low, depth + 1));
            }
        }
    }
    t
}

/// Read the controller's tables. `text` is the certificate file's bytes (for its SHA-256).
pub fn tables(cert: &Certificate, ctrl: &Controller, text: &[u8]) -> Tables {
    let (n, m) = (ctrl.n, ctrl.m);
    let mut witnesses: Vec<f64> = Vec::new();
    let mut wrow: HashMap<Vec<u64>, u32> = HashMap::new();
    let mut leaves: Vec<LeafRow> = Vec::new();
    let mut lrow: HashMap<LeafRow, u32> = HashMap::new();
    let mut add = |flags: u8, u: Option<&Vec<f64>>, layer: u32, hold: u32| -> u32 {
        let witness = match u {
            Some(u) if m > 0 => {
                let key: Vec<u64> = u.iter().map(|v| v.to_bits()).collect();
                *wrow.entry(key).or_insert_with(|| {
                    witnesses.extend_from_slice(u);
                    (witnesses.len() / m - 1) as u32
                })
            }
            _ => 0,
        };
        let r = LeafRow {
            flags,
            witness,
            layer,
            hold,
        };
        *lrow.entry(r).or_insert_with(|| {
            leaves.push(r);
            (leaves.len() - 1) as u32
        })
    };
    let usable = |l: &crate::schema::Leaf| l.t == LeafKind::Proved;
    let c2_tree = tree("c2", &ctrl.c2_index, |l| {
        if usable(l) {
            add(USABLE, l.u.as_ref(), 0, 0)
        } else {
            add(0, None, 0, 0)
        }
    });
    let c4_tree = tree("c4", &ctrl.c4_index, |l| {
        let d = if l.d == Some(true) { IN_D } else { 0 };
        if usable(l) {
            add(USABLE | d, l.u.as_ref(), 0, 0)
        } else {
            add(d, None, 0, 0)
        }
    });
    let c5_tree = ctrl.c5_index.as_ref().map(|idx| {
        tree("c5", idx, |l| {
            if l.t == LeafKind::Reach {
                let hold = l.s.unwrap_or(1);
                let layer = l.k.unwrap_or(u32::MAX);
                if l.w.is_some() {
                    add(USABLE | POLICY, None, layer, hold)
                } else {
                    add(USABLE, l.u.as_ref(), layer, hold)
                }
            } else {
                add(0, None, 0, 0)
            }
        })
    });
    let policy = ctrl.policy.as_ref().map(|p| {
        let centred = p.centre == crate::policy::Centre::Equilibrium;
        // π̃(x*) by the same call as `Policy::from_spec`, so the same bits.
        let at_eq = if centred {
            let mut ws = p.net.workspace();
            p.net.forward_vec_ws(&p.x_eq, &mut ws).to_vec()
        } else {
            vec![0.0; m]
        };
        PolicyTab {
            layers: layers(&p.net.to_spec().layers),
            centred,
            at_eq,
        }
    });
    let sum0: f64 = [-0.0f64].iter().sum();
    let hex = |d: &[u8]| d.iter().map(|b| format!("{b:02x}")).collect::<String>();
    Tables {
        n,
        m,
        x_box: ctrl.system.domain.iter().map(|i| [i.lo, i.hi]).collect(),
        u_box: ctrl.system.input_box.iter().map(|i| [i.lo, i.hi]).collect(),
        x_eq: ctrl.feedback.x_eq.clone(),
        u_eq: ctrl.feedback.u_eq.clone(),
        nu_mid: ctrl.nu.centre_point().to_vec(),
        p: ctrl.nu.p.iter().flatten().copied().collect(),
        k: ctrl.feedback.k.iter().flatten().copied().collect(),
        c1: ctrl.c1,
        cm: ctrl.cm,
        c2: ctrl.c2,
        omega2: ctrl.omega2,
        // `-0.0` if the sum starts there (then `-0.0 + -0.0` stays `-0.0`).
        sum0: if sum0.is_sign_negative() { -0.0 } else { 0.0 },
        omega: layers(&cert.model.network.layers),
        policy,
        witnesses,
        leaves,
        c2_tree,
        c4_tree,
        c5_tree,
        cert_sha256: hex(&Sha256::digest(text)),
        model_sha256: cert.model_sha256.clone(),
        system_name: cert.model.system.name.clone(),
    }
}

/// The JSON form: the compact tables (trees as the certificate writes them, leaves and
/// witnesses deduplicated; the C1 and C3 trees, which the controller never reads, left out).
pub fn to_json(t: &Tables) -> serde_json::Value {
    use serde_json::json;
    let net = |ls: &[Layer]| -> serde_json::Value {
        ls.iter()
            .map(|l| {
                let rows: Vec<&[f64]> = l.w.chunks(l.fin.max(1)).collect();
                json!({"weights": rows, "biases": l.b})
            })
            .collect()
    };
    let trees: serde_json::Map<String, serde_json::Value> = t
        .trees()
        .map(|tr| {
            (
                tr.name.to_string(),
                json!({"region": tr.region, "nodes": tr.compact}),
            )
        })
        .collect();
    let witnesses: Vec<&[f64]> = if t.m == 0 {
        Vec::new()
    } else {
        t.witnesses.chunks(t.m).collect()
    };
    json!({
        "format": "dosverify-controller-tables",
        "version": 1,
        "certificate_sha256": t.cert_sha256,
        "model_sha256": t.model_sha256,
        "system": t.system_name,
        "rule": RULE,
        "n": t.n,
        "m": t.m,
        "x_box": t.x_box,
        "u_box": t.u_box,
        "x_eq": t.x_eq,
        "u_eq": t.u_eq,
        "nu_centre": t.nu_mid,
        "p": t.p,
        "k": t.k,
        "c1": t.c1,
        "cm": t.cm,
        "c2": t.c2,
        "omega2": t.omega2,
        "sum0": t.sum0,
        "omega_network": net(&t.omega),
        "policy": t.policy.as_ref().map(|p| json!({
            "network": net(&p.layers), "centred": p.centred, "at_eq": p.at_eq})),
        "witnesses": witnesses,
        "leaves": t.leaves.iter().map(|r| [u64::from(r.flags), u64::from(r.witness),
            u64::from(r.layer), u64::from(r.hold)]).collect::<Vec<_>>(),
        "trees": trees,
    })
}

/// The rule, in words, for the generated files' headers and the JSON.
pub const RULE: &str = "x must be finite (else BAD_STATE) and in X (else OUTSIDE). \
nu = sum_i (x_i - c_i) * sum_j P_ij (x_j - c_j), c = nu_centre. If nu <= c1: u = u_eq + K(x - x_eq) \
(LINEAR); else if nu <= cm: the same clamped to U (SATURATED); else if nu <= c2 and a usable C2 \
leaf contains x: its witness (C2_WITNESS); else omega = the value network at (x, x), and a usable C4 \
leaf containing x that is marked d or has omega <= omega2 gives its witness (C4_WITNESS). Otherwise \
the C5 reach leaf of lowest layer (then lowest node index) containing x gives its witness, or the \
policy clamp_U(u_eq + pi(x) - pi(x_eq)) (clamp_U(pi(x)) when not centred), to be held for its \
hold steps (C5_WITNESS, C5_POLICY); else NO_WITNESS if nu <= c2, OUTSIDE otherwise. Trees: a \
node is a split dimension d (lower half [lo, 0.5*(lo+hi)] first) or a leaf -(1 + row) of \
leaves = [flags (1 usable, 2 d, 4 policy), witness row, layer, hold]; the first qualifying leaf in \
this order whose closed box contains x is used. Sums run left to right from sum0; the networks' \
dot products use four partial sums (lane k: terms k, k+4, ...), then ((s0+s1)+(s2+s3)), then the \
remaining terms, then bias + dot, ReLU = (s > 0 ? s : 0).";

/// `dosverify export-controller`.
#[derive(clap::Args, Debug)]
pub struct ExportControllerArgs {
    /// The certificate (JSON).
    pub file: PathBuf,
    /// `c` (C99, no heap: dosverify_controller.h/.c), `rust` (no_std: dosverify_controller.rs)
    /// or `json` (compact tables: controller.json).
    #[arg(long, default_value = "c", value_name = "c|rust|json")]
    pub format: String,
    /// Output directory (created if missing).
    #[arg(short = 'o', long = "out", default_value = "controller")]
    pub out: PathBuf,
    /// Run the independent checker first and refuse a certificate it rejects.
    #[arg(long)]
    pub check: bool,
}

/// The files one format writes: (name, contents).
pub fn render(t: &Tables, format: &str) -> Result<Vec<(String, String)>, CliError> {
    Ok(match format {
        "c" => vec![
            ("dosverify_controller.h".into(), c::header(t)),
            ("dosverify_controller.c".into(), c::source(t)),
        ],
        "rust" => vec![("dosverify_controller.rs".into(), rust::source(t))],
        "json" => vec![(
            "controller.json".into(),
            serde_json::to_string(&to_json(t)).expect("json"),
        )],
        other => {
            return Err(InputError::new(
                "command line",
                "--format",
                format!("\"{other}\" is not c, rust or json"),
            )
            .into())
        }
    })
}

pub fn run(args: &ExportControllerArgs) -> Result<(), CliError> {
    let t0 = std::time::Instant::now();
    let file = args.file.display().to_string();
    // Refuse a bad format before reading anything.
    if !matches!(args.format.as_str(), "c" | "rust" | "json") {
        return render_err(&args.format);
    }
    let text = std::fs::read(&args.file)
        .map_err(|e| InputError::new(&file, "", format!("cannot read: {e}")))?;
    let text_s = String::from_utf8(text.clone())
        .map_err(|_| InputError::new(&file, "", "not UTF-8 text"))?;
    let cert: Certificate = crate::error::parse_json(&text_s, &file)?;
    if args.check {
        let rep = dosverify_check::check(&cert);
        if !rep.accepted {
            return Err(CliError::Failed(format!(
                "{file}: the checker REJECTS the certificate, so its controller is not exported: {}",
                rep.failure.unwrap_or_default()
            )));
        }
    }
    let ctrl = Controller::from_certificate_named(&cert, &file)?;
    let t = tables(&cert, &ctrl, &text);
    let files = render(&t, &args.format)?;
    write_all(&args.out, &files)?;
    for (name, body) in &files {
        println!(
            "wrote {} ({} bytes)",
            args.out.join(name).display(),
            body.len()
        );
    }
    println!(
        "certificate {} ({} bytes, SHA-256 {}); {} leaf rows, {} witnesses; {:.2} s{}",
        file,
        text.len(),
        t.cert_sha256,
        t.leaves.len(),
        t.witnesses.len() / t.m.max(1),
        t0.elapsed().as_secs_f64(),
        if args.check {
            ", checker ACCEPTED"
        } else {
            " (not checked: the controller is certified once `dosverify check` accepts the file)"
        }
    );
    Ok(())
}

fn render_err(format: &str) -> Result<(), CliError> {
    Err(InputError::new(
        "command line",
        "--format",
        format!("\"{format}\" is not c, rust or json"),
    )
    .into())
}

fn write_all(dir: &Path, files: &[(String, String)]) -> Result<(), CliError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| CliError::Failed(format!("cannot create {}: {e}", dir.display())))?;
    for (name, body) in files {
        crate::error::write_atomic(&dir.join(name), body)?;
    }
    Ok(())
}
