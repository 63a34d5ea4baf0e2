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
use crate::partition::{NodeRef, PartitionIndex};
use crate::schema::{Certificate, LayerSpec, LeafKind};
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
pub const C4_POLICY: i32 = 6;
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
        Ok((_, Mode::ValuePolicy)) => (C4_POLICY, 0, 0),
        Ok((_, Mode::Extension { layer, hold })) => (C5_WITNESS, *layer, *hold),
        Ok((_, Mode::ExtensionPolicy { layer, hold })) => (C5_POLICY, *layer, *hold),
        Err(ControlError::BadState { .. }) => (BAD_STATE, 0, 0),
        Err(ControlError::OutsideD { .. }) => (OUTSIDE, 0, 0),
        Err(ControlError::NoWitness { .. }) => (NO_WITNESS, 0, 0),
    }
}

/// Append `items` to `out` separated by commas (no string per element: the trees' arrays have a
/// few million entries).
pub(crate) fn join_into<T: std::fmt::Display>(out: &mut Sink, items: impl Iterator<Item = T>) {
    use std::fmt::Write;
    for (i, x) in items.enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{x}");
    }
}

/// Generated source text, handed to a writer in pieces of about 1 MiB: the C and Rust of a
/// large tree are far larger than the certificate (156 MB of C, 302 MB of Rust for the VdP
/// run's 9.4 MB one), so they are never held whole.
pub struct Sink<'w> {
    buf: String,
    w: &'w mut dyn std::io::Write,
    err: Option<std::io::Error>,
    written: u64,
}

impl<'w> Sink<'w> {
    const SPILL: usize = 1 << 20;

    /// Text to `w`; `finish` reports the first write error.
    pub fn to(w: &'w mut dyn std::io::Write) -> Sink<'w> {
        Sink {
            buf: String::with_capacity(Self::SPILL + 4096),
            w,
            err: None,
            written: 0,
        }
    }

    pub fn push_str(&mut self, s: &str) {
        self.buf.push_str(s);
        if self.buf.len() >= Self::SPILL {
            self.spill();
        }
    }

    pub fn push(&mut self, c: char) {
        self.buf.push(c);
        if self.buf.len() >= Self::SPILL {
            self.spill();
        }
    }

    fn spill(&mut self) {
        if self.err.is_none() {
            if let Err(e) = self.w.write_all(self.buf.as_bytes()) {
                self.err = Some(e);
            }
        }
        self.written += self.buf.len() as u64;
        self.buf.clear();
    }

    /// Write what is left; the bytes written, or the first write error.
    pub fn finish(mut self) -> std::io::Result<u64> {
        self.spill();
        match self.err {
            Some(e) => Err(e),
            None => Ok(self.written),
        }
    }
}

impl std::fmt::Write for Sink<'_> {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.push_str(s);
        Ok(())
    }
}

/// Leaf flags: the leaf's witness may be used (C2/C4 `proved`, C5 `reach`), the C4 leaf is
/// marked `d`, the C4 or C5 leaf's witness is the policy.
pub const USABLE: u8 = 1;
pub const IN_D: u8 = 2;
pub const POLICY: u8 = 4;

/// One partition as the generated code walks it: per node its split dimension (`-1`: leaf),
/// the split's midpoint `0.5*(lo + hi)` (as `PartitionIndex::find` computes it) and `next`
/// (a split's upper child; a leaf's row in [`Tables::leaves`]). The JSON form writes the preorder
/// as one string in the certificate's tree symbols (`dosverify_check::nodes`: a digit `d` for a
/// split, the row in base-26 letters for a leaf; midpoints follow from `region`).
#[derive(Clone, Debug)]
pub struct Tree {
    pub name: &'static str,
    pub region: Vec<[f64; 2]>,
    pub dim: Vec<i8>,
    pub mid: Vec<f64>,
    pub next: Vec<u32>,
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

    /// The system's and the baseline's arrays, named in lower case; each emitter writes them
    /// in this order under its own naming (C `dv_x_lo`, Rust `X_LO`).
    pub fn vectors(&self) -> [(&'static str, Vec<f64>); 9] {
        let col = |i: usize, v: &[[f64; 2]]| -> Vec<f64> { v.iter().map(|r| r[i]).collect() };
        [
            ("x_lo", col(0, &self.x_box)),
            ("x_hi", col(1, &self.x_box)),
            ("u_lo", col(0, &self.u_box)),
            ("u_hi", col(1, &self.u_box)),
            ("x_eq", self.x_eq.clone()),
            ("u_eq", self.u_eq.clone()),
            ("nu_mid", self.nu_mid.clone()),
            ("p", self.p.clone()),
            ("k", self.k.clone()),
        ]
    }

    /// The levels and the certified constants, in lower case (C `DV_C1`, Rust `C1`).
    pub fn scalars(&self) -> [(&'static str, f64); 5] {
        [
            ("c1", self.c1),
            ("cm", self.cm),
            ("c2", self.c2),
            ("omega2", self.omega2),
            ("sum0", self.sum0),
        ]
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
    let len = idx.node_count();
    let mut t = Tree {
        name,
        region: idx.region.clone(),
        dim: vec![-1; len],
        mid: vec![0.0; len],
        next: vec![0; len],
        depth: 0,
    };
    // Preorder with the boxes, exactly as PartitionIndex builds them.
    let mut stack = vec![(0usize, idx.region.clone(), 0usize)];
    while let Some((pos, bx, depth)) = stack.pop() {
        t.depth = t.depth.max(depth);
        match idx.node(pos) {
            NodeRef::Leaf(l) => t.next[pos] = row(l),
            NodeRef::Split(d) => {
                let [lo, hi] = bx[d];
                let mid = 0.5 * (lo + hi);
                let (lower, upper) = idx.children(pos).expect("a split has children");
                t.dim[pos] = d as i8;
                t.mid[pos] = mid;
                t.next[pos] = upper as u32;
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

/// The leaf rows renumbered most used first (ties: first use), so the JSON tree strings spell
/// the common rows with one letter; the trees' leaf nodes follow.
fn by_use<'a>(rows: Vec<LeafRow>, trees: impl Iterator<Item = &'a mut Tree>) -> Vec<LeafRow> {
    let trees: Vec<&mut Tree> = trees.collect();
    let mut count = vec![0u64; rows.len()];
    for t in &trees {
        for (d, r) in t.dim.iter().zip(&t.next) {
            if *d < 0 {
                count[*r as usize] += 1;
            }
        }
    }
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(count[i]), i));
    let mut rank = vec![0u32; rows.len()];
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r as u32;
    }
    for t in trees {
        for (d, r) in t.dim.iter().zip(t.next.iter_mut()) {
            if *d < 0 {
                *r = rank[*r as usize];
            }
        }
    }
    order.into_iter().map(|i| rows[i]).collect()
}

pub use crate::certify::shard::sha256_hex;

/// Lower-case hex SHA-256 of a file, read in pieces.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let k = f.read(&mut buf)?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
    }
    Ok(crate::certify::shard::hex(&h.finalize()))
}

/// Read the controller's tables. `cert_sha256` is the certificate file's SHA-256 (hex).
pub fn tables<P>(cert: &Certificate<P>, ctrl: &Controller, cert_sha256: String) -> Tables {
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
        if usable(l) && l.w.is_some() {
            add(USABLE | POLICY | d, None, 0, 0)
        } else if usable(l) {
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
    let (mut c2_tree, mut c4_tree, mut c5_tree) = (c2_tree, c4_tree, c5_tree);
    let leaves = by_use(
        leaves,
        [&mut c2_tree, &mut c4_tree]
            .into_iter()
            .chain(c5_tree.as_mut()),
    );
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
        cert_sha256,
        model_sha256: cert.model_sha256.clone(),
        system_name: cert.model.system.name.clone(),
    }
}

/// The JSON form: the compact tables (trees as the certificate writes them, leaves and
/// witnesses deduplicated; the C1 and C3 trees, which the controller never reads, left out),
/// written straight to `w` (no JSON value of the whole is built: it is as large as the tables).
pub fn write_json(t: &Tables, w: impl std::io::Write) -> serde_json::Result<()> {
    use serde::ser::{SerializeMap, SerializeSeq};
    use serde::{Serialize, Serializer};
    use serde_json::json;
    /// Rows of `w` (`width` per row; none when `width` is 0), as nested arrays.
    struct Rows<'a>(&'a [f64], usize);
    impl Serialize for Rows<'_> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let rows: Vec<&[f64]> = if self.1 == 0 {
                Vec::new()
            } else {
                self.0.chunks(self.1).collect()
            };
            rows.serialize(s)
        }
    }
    /// A tree's preorder in the certificate's tree symbols (a split `d`, a leaf its row).
    struct Nodes<'a>(&'a Tree);
    impl Serialize for Nodes<'_> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            use dosverify_check::nodes::{push_token, Token};
            let t = self.0;
            let mut out = String::with_capacity(2 * t.dim.len());
            for (d, next) in t.dim.iter().zip(&t.next) {
                let tok = if *d >= 0 {
                    Token::Split(*d as usize)
                } else {
                    Token::Leaf(*next as usize)
                };
                push_token(&mut out, tok).map_err(serde::ser::Error::custom)?;
            }
            s.serialize_str(&out)
        }
    }
    struct Trees<'a>(&'a Tables);
    impl Serialize for Trees<'_> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let mut map = s.serialize_map(None)?;
            for tr in self.0.trees() {
                #[derive(Serialize)]
                struct T<'a> {
                    region: &'a [[f64; 2]],
                    tree: Nodes<'a>,
                }
                map.serialize_entry(
                    tr.name,
                    &T {
                        region: &tr.region,
                        tree: Nodes(tr),
                    },
                )?;
            }
            map.end()
        }
    }
    struct Leaves<'a>(&'a [LeafRow]);
    impl Serialize for Leaves<'_> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let mut seq = s.serialize_seq(Some(self.0.len()))?;
            for r in self.0 {
                seq.serialize_element(&[
                    u64::from(r.flags),
                    u64::from(r.witness),
                    u64::from(r.layer),
                    u64::from(r.hold),
                ])?;
            }
            seq.end()
        }
    }
    let net = |ls: &[Layer]| -> serde_json::Value {
        ls.iter()
            .map(|l| {
                let rows: Vec<&[f64]> = l.w.chunks(l.fin.max(1)).collect();
                json!({"weights": rows, "biases": l.b})
            })
            .collect()
    };
    // The small parts as values (the networks are copies of the certificate's), then the
    // witnesses, leaf rows and trees, element by element, in this order.
    let mut ser = serde_json::Serializer::new(w);
    let mut map = ser.serialize_map(None)?;
    let head: [(&str, serde_json::Value); 19] = [
        ("format", json!("dosverify-controller-tables")),
        ("version", json!(2)),
        ("certificate_sha256", json!(t.cert_sha256)),
        ("model_sha256", json!(t.model_sha256)),
        ("system", json!(t.system_name)),
        ("rule", json!(RULE)),
        ("n", json!(t.n)),
        ("m", json!(t.m)),
        ("x_box", json!(t.x_box)),
        ("u_box", json!(t.u_box)),
        ("x_eq", json!(t.x_eq)),
        ("u_eq", json!(t.u_eq)),
        ("nu_centre", json!(t.nu_mid)),
        ("p", json!(t.p)),
        ("k", json!(t.k)),
        ("c1", json!(t.c1)),
        ("cm", json!(t.cm)),
        ("c2", json!(t.c2)),
        ("omega2", json!(t.omega2)),
    ];
    for (k, v) in &head {
        map.serialize_entry(k, v)?;
    }
    map.serialize_entry("sum0", &t.sum0)?;
    map.serialize_entry("omega_network", &net(&t.omega))?;
    map.serialize_entry(
        "policy",
        &t.policy
            .as_ref()
            .map(|p| json!({"network": net(&p.layers), "centred": p.centred, "at_eq": p.at_eq})),
    )?;
    map.serialize_entry("witnesses", &Rows(&t.witnesses, t.m))?;
    map.serialize_entry("leaves", &Leaves(&t.leaves))?;
    map.serialize_entry("trees", &Trees(t))?;
    SerializeMap::end(map)
}

/// Write `controller.json` (the compact tables) to `path`, atomically, streaming.
pub fn write_json_file(t: &Tables, path: &Path) -> Result<u64, CliError> {
    crate::error::write_atomic_with(path, |w| write_json(t, w).map_err(std::io::Error::other))
}

/// The rule, in words, for the generated files' headers and the JSON.
pub const RULE: &str = "x must be finite (else BAD_STATE) and in X (else OUTSIDE). \
nu = sum_i (x_i - c_i) * sum_j P_ij (x_j - c_j), c = nu_centre. If nu <= c1: u = u_eq + K(x - x_eq) \
(LINEAR); else if nu <= cm: the same clamped to U (SATURATED); else if nu <= c2 and a usable C2 \
leaf contains x: its witness (C2_WITNESS); else omega = the value network at (x, x), and a usable C4 \
leaf containing x that is marked d or has omega <= omega2 gives its witness (C4_WITNESS), or the \
policy when the leaf's flags say so (C4_POLICY). Otherwise the C5 reach leaf of lowest layer (then lowest node index) containing x gives its witness, or the \
policy clamp_U(u_eq + pi(x) - pi(x_eq)) (clamp_U(pi(x)) when not centred), to be held for its \
hold steps (C5_WITNESS, C5_POLICY); else NO_WITNESS if nu <= c2, OUTSIDE otherwise. Trees: a \
node is a split dimension d (lower half [lo, 0.5*(lo+hi)] first) or a leaf, a row of leaves = \
[flags (1 usable, 2 d, 4 policy), witness row, layer, hold] (in the JSON tree string: a digit d \
is a split, a row is written in base 26, lowercase letters a-z for the leading digits and an \
uppercase letter A-Z for the last: A = 0, Z = 25, bA = 26); the first qualifying leaf in \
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

/// Write the files of one format into `dir` (created if missing), each streamed. Returns
/// (path, bytes) per file.
pub fn write_format(t: &Tables, format: &str, dir: &Path) -> Result<Vec<(PathBuf, u64)>, CliError> {
    type Gen = fn(&Tables, &mut Sink);
    let files: Vec<(&str, Gen)> = match format {
        "c" => vec![
            ("dosverify_controller.h", c::header),
            ("dosverify_controller.c", c::source),
        ],
        "rust" => vec![("dosverify_controller.rs", rust::source)],
        "json" => Vec::new(),
        other => return render_err(other).map(|_| Vec::new()),
    };
    std::fs::create_dir_all(dir)
        .map_err(|e| CliError::Failed(format!("cannot create {}: {e}", dir.display())))?;
    if format == "json" {
        let p = dir.join("controller.json");
        let len = write_json_file(t, &p)?;
        return Ok(vec![(p, len)]);
    }
    let mut out = Vec::new();
    for (name, gen) in files {
        let p = dir.join(name);
        let len = crate::error::write_atomic_with(&p, |w| {
            let mut s = Sink::to(w);
            gen(t, &mut s);
            s.finish().map(|_| ())
        })?;
        out.push((p, len));
    }
    Ok(out)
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
    let text = String::from_utf8(text).map_err(|_| InputError::new(&file, "", "not UTF-8 text"))?;
    let cert: crate::partition::Cert = crate::error::parse_json(&text, &file)?;
    if args.check {
        // The checker reads the file itself (its own structures, not the tool's).
        let rep =
            dosverify_check::check_file(&args.file).map_err(|e| InputError::new(&file, "", e))?;
        if !rep.accepted {
            return Err(CliError::Failed(format!(
                "{file}: the checker REJECTS the certificate, so its controller is not exported: {}",
                rep.failure.unwrap_or_default()
            )));
        }
    }
    let ctrl = Controller::from_certificate_named(&cert, &file)?;
    let t = tables(&cert, &ctrl, sha256_hex(text.as_bytes()));
    let len = text.len();
    drop(text);
    for (p, bytes) in write_format(&t, &args.format, &args.out)? {
        println!("wrote {} ({bytes} bytes)", p.display());
    }
    println!(
        "certificate {} ({} bytes, SHA-256 {}); {} leaf rows, {} witnesses; {:.2} s{}",
        file,
        len,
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
