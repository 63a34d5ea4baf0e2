//! Mutational fuzzer over the readers and the checker (proptest, stable Rust). It starts from
//! the golden files (`certs/paper_2d.{system,model,cert}.json`, `examples/*.json`, and the
//! checker tests' tiny certificate) and applies byte-level and structure-aware mutations
//! (numbers nudged by an ulp or scaled, keys dropped / duplicated / renamed, arrays truncated,
//! values swapped, deep nesting, huge numbers, non-ASCII, long or deeply nested expressions,
//! NaN-like `null`s, and for certificates leaf edits and levels moved in theorem and summary
//! together). Structure-aware certificate mutations usually re-hash `model_sha256`, so they
//! reach the deep checks.
//!
//! Properties: every case runs in its own thread with a time box, so a panic, a hang or an
//! abort (a stack overflow kills the whole test) is a failure; a sample of cases also runs the
//! real binaries, whose exit codes must be exactly what the README documents (0/1/2) and match
//! the in-process outcome; and every certificate the checker ACCEPTS after a mutation must still
//! satisfy the theorem at sampled points, evaluated here in plain f64 with a margin on the
//! strict side (see `Oracle` and the `prop_*` functions: one small function per claim). The
//! number of points checked is counted and must be non-zero.
//!
//! Budget: `make test` fixes the seed (`PROPTEST_RNG_SEED`); `DOSVERIFY_FUZZ_CASES` (default
//! 300) sets the number of certificate cases, and the reader cases are 10× that. For a longer
//! run: `DOSVERIFY_FUZZ_CASES=20000 cargo test --release --test fuzz -- --nocapture`.
//! Findings become named regression tests at the end of this file.
#![allow(clippy::needless_range_loop)]

#[path = "../check/tests/common/mod.rs"]
mod tiny;

use dosverify::expr::{self, BinOp, Expr, Func, Node as ENode};
use dosverify::schema::{Certificate, Leaf, LeafKind, ModelFile, Node, Partition, SystemSpec};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use serde_json::Value;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

// ---------------------------------------------------------------------------------------------
// Seeds and budget

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn read(p: &str) -> String {
    std::fs::read_to_string(repo(p)).unwrap_or_else(|e| panic!("{p}: {e}"))
}

/// Certificate cases (the reader cases are 10× as many).
fn budget() -> u32 {
    std::env::var("DOSVERIFY_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300)
}

/// What a file is, and so which readers it goes to.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    System,
    Model,
    Certificate,
}

fn reader_seeds() -> Vec<(Kind, String, String)> {
    let mut v = vec![
        (
            Kind::System,
            "paper_2d.system".into(),
            read("certs/paper_2d.system.json"),
        ),
        (
            Kind::Model,
            "paper_2d.model".into(),
            read("certs/paper_2d.model.json"),
        ),
    ];
    for name in ["paper_2d", "paper_3d", "pendulum"] {
        v.push((
            Kind::System,
            name.into(),
            read(&format!("examples/{name}.json")),
        ));
    }
    v
}

fn cert_seeds() -> Vec<(String, String)> {
    vec![
        ("paper_2d.cert".into(), read("certs/paper_2d.cert.json")),
        (
            "tiny.cert".into(),
            serde_json::to_string(&tiny::tiny_cert()).unwrap(),
        ),
    ]
}

fn scratch_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("dosverify-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

static FILE_NO: AtomicUsize = AtomicUsize::new(0);

fn write_case(bytes: &[u8]) -> PathBuf {
    let p = scratch_dir().join(format!(
        "case{}.json",
        FILE_NO.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::write(&p, bytes).unwrap();
    p
}

// ---------------------------------------------------------------------------------------------
// Mutations

/// A deterministic stream of numbers from a case's seed (splitmix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

#[derive(Clone, Copy, Debug)]
enum Op {
    // Byte level (on the text).
    FlipByte,
    DeleteSpan,
    DuplicateSpan,
    InsertJunk,
    Truncate,
    // Structure aware (on the parsed JSON).
    NudgeNumber,
    ScaleNumber,
    HugeNumber,
    NullNumber,
    DropKey,
    DuplicateKey,
    RenameKey,
    TruncateArray,
    DuplicateElement,
    SwapValues,
    DeepNesting,
    NonAscii,
    ChangeType,
    LongExpression,
    NestedExpression,
    RewriteExpression,
    // Certificate aware: a leaf's kind, flag or witness; a level moved consistently.
    EditLeaf,
    MoveLevel,
}

/// One case: which seed file, the mutations in order, the seed of their parameters, and
/// whether structure-aware certificate mutations re-hash the model.
#[derive(Clone, Debug)]
struct Plan {
    file: usize,
    ops: Vec<Op>,
    seed: u64,
    rehash: bool,
}

/// Mutations weighted so that most cases stay readable (and so reach the deep checks): small
/// numeric changes are the most frequent, byte-level damage the rarest.
fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        2 => Just(Op::FlipByte),
        1 => Just(Op::DeleteSpan),
        1 => Just(Op::DuplicateSpan),
        2 => Just(Op::InsertJunk),
        1 => Just(Op::Truncate),
        14 => Just(Op::NudgeNumber),
        10 => Just(Op::ScaleNumber),
        4 => Just(Op::HugeNumber),
        2 => Just(Op::NullNumber),
        2 => Just(Op::DropKey),
        3 => Just(Op::DuplicateKey),
        2 => Just(Op::RenameKey),
        3 => Just(Op::TruncateArray),
        2 => Just(Op::DuplicateElement),
        3 => Just(Op::SwapValues),
        2 => Just(Op::DeepNesting),
        2 => Just(Op::NonAscii),
        2 => Just(Op::ChangeType),
        3 => Just(Op::LongExpression),
        2 => Just(Op::NestedExpression),
        4 => Just(Op::RewriteExpression),
        8 => Just(Op::EditLeaf),
        6 => Just(Op::MoveLevel),
    ]
}

fn plan(nfiles: usize) -> impl Strategy<Value = Plan> {
    (
        0..nfiles,
        prop_oneof![
            3 => proptest::collection::vec(op(), 1..2),
            1 => proptest::collection::vec(op(), 2..4),
        ],
        any::<u64>(),
        prop::bool::weighted(0.85),
    )
        .prop_map(|(file, ops, seed, rehash)| Plan {
            file,
            ops,
            seed,
            rehash,
        })
}

#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Idx(usize),
}

/// Every node of `v` with its path (iterative: the fuzzer builds deep values itself).
fn paths(v: &Value) -> Vec<(Vec<Seg>, &Value)> {
    let mut out = Vec::new();
    let mut stack = vec![(Vec::new(), v)];
    while let Some((p, v)) = stack.pop() {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    let mut q = p.clone();
                    q.push(Seg::Key(k.clone()));
                    stack.push((q, x));
                }
            }
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    let mut q = p.clone();
                    q.push(Seg::Idx(i));
                    stack.push((q, x));
                }
            }
            _ => {}
        }
        out.push((p, v));
    }
    out
}

fn get_mut<'a>(mut v: &'a mut Value, path: &[Seg]) -> Option<&'a mut Value> {
    for s in path {
        v = match (s, v) {
            (Seg::Key(k), Value::Object(m)) => m.get_mut(k)?,
            (Seg::Idx(i), Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

fn in_tree_nodes(p: &[Seg]) -> bool {
    p.iter()
        .any(|s| matches!(s, Seg::Key(k) if k == "nodes" || k == "leaves" || k == "tree"))
}

/// A node path for which `want` holds. Half the time the partition trees' nodes are avoided,
/// since they are most of a certificate's bulk and the rest is where the theorem lives.
fn choose(v: &Value, rng: &mut Rng, want: impl Fn(&[Seg], &Value) -> bool) -> Option<Vec<Seg>> {
    let focus = rng.below(2) == 0;
    let all: Vec<Vec<Seg>> = paths(v)
        .into_iter()
        .filter(|(p, x)| want(p, x) && !(focus && in_tree_nodes(p)))
        .map(|(p, _)| p)
        .collect();
    if all.is_empty() {
        None
    } else {
        Some(all[rng.below(all.len())].clone())
    }
}

const JUNK: [&str; 24] = [
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "\"",
    "null",
    "1e999",
    "-0",
    "NaN",
    "\"é\"",
    "\u{0}",
    "\\u0000",
    "\u{feff}",
    "😀",
    "\\ud800",
    "\u{202e}",
    "true",
    "1e-400",
    "18446744073709551616",
    "-1",
    "\"a\":1,",
    "  \n\t",
];

const NON_ASCII: [&str; 8] = [
    "x₁",
    "θ",
    "é",
    "😀",
    "\u{0}",
    "\u{202e}x1",
    "x1\u{200b}",
    "ｘ1",
];

/// The system spec inside `v` (itself, or `model.system`, or `system`).
fn dynamics_path(v: &Value) -> Option<Vec<Seg>> {
    let base: Vec<Seg> = if v.get("dynamics").is_some() {
        vec![]
    } else if v.get("model").is_some() {
        vec![Seg::Key("model".into()), Seg::Key("system".into())]
    } else {
        vec![Seg::Key("system".into())]
    };
    let mut p = base;
    p.push(Seg::Key("dynamics".into()));
    Some(p)
}

fn last_state(v: &Value, dyn_path: &[Seg]) -> String {
    let mut sys = v;
    for s in &dyn_path[..dyn_path.len() - 1] {
        if let Seg::Key(k) = s {
            sys = sys.get(k).unwrap_or(&Value::Null);
        }
    }
    sys.get("states")
        .and_then(|s| s.as_array())
        .and_then(|a| a.last())
        .and_then(|s| s.as_str())
        .unwrap_or("x1")
        .to_string()
}

/// Apply one structure-aware mutation (nothing if it does not apply, e.g. no such node).
fn mutate_value(v: &mut Value, op: Op, rng: &mut Rng, kind: Kind, dup: &mut Vec<(String, String)>) {
    let num = |_: &[Seg], x: &Value| x.is_number();
    match op {
        Op::NudgeNumber | Op::ScaleNumber | Op::HugeNumber | Op::NullNumber => {
            let Some(p) = choose(v, rng, num) else { return };
            let x = get_mut(v, &p).unwrap();
            let f = x.as_f64().unwrap_or(0.0);
            // Integers (dimensions, counts, versions) move as integers: a float there only
            // tests serde's type check.
            if let (Some(i), Op::NudgeNumber | Op::ScaleNumber) = (x.as_i64(), op) {
                *x = match (op, rng.below(3)) {
                    (Op::NudgeNumber, 0) => serde_json::json!(i.saturating_sub(1)),
                    (Op::NudgeNumber, _) => serde_json::json!(i.saturating_add(1)),
                    (_, 0) => serde_json::json!(0),
                    (_, 1) => serde_json::json!(i.saturating_mul(2)),
                    _ => serde_json::json!(-i),
                };
                return;
            }
            *x = match op {
                Op::NudgeNumber => {
                    let g = if rng.below(2) == 0 {
                        f.next_up()
                    } else {
                        f.next_down()
                    };
                    serde_json::json!(g)
                }
                Op::ScaleNumber => {
                    let s = *rng.pick(&[2.0, 0.5, -1.0, 0.0, 1.0 + 1e-9, 1.0 - 1e-9, 10.0, 1e-3]);
                    serde_json::json!(f * s)
                }
                Op::HugeNumber => match rng.below(8) {
                    0 => serde_json::json!(f64::MAX),
                    1 => serde_json::json!(-1e308),
                    2 => serde_json::json!(5e-324),
                    3 => serde_json::json!(u64::MAX),
                    4 => serde_json::json!(-1),
                    5 => serde_json::json!(4294967296u64),
                    6 => serde_json::json!(9007199254740993u64),
                    _ => serde_json::json!(1e300),
                },
                _ => Value::Null,
            };
        }
        Op::DropKey | Op::RenameKey | Op::DuplicateKey => {
            let Some(p) = choose(v, rng, |p, _| matches!(p.last(), Some(Seg::Key(_)))) else {
                return;
            };
            let (parent, last) = p.split_at(p.len() - 1);
            let Seg::Key(k) = &last[0] else { return };
            let Some(Value::Object(m)) = get_mut(v, parent) else {
                return;
            };
            let x = m.remove(k).unwrap();
            match op {
                Op::DropKey => {}
                Op::RenameKey => {
                    let nk = match rng.below(3) {
                        0 => format!("{k}_"),
                        1 => k.to_uppercase(),
                        _ => format!("{k}é"),
                    };
                    m.insert(nk, x);
                }
                _ => {
                    // Written twice at serialization (see `serialize`): the last one as is,
                    // the first (sometimes) with a different value, so "last one wins" would
                    // go unnoticed.
                    let marker = format!("__dup_{}__", rng.next());
                    let other = match (&x, rng.below(2)) {
                        (Value::Number(n), 0) => {
                            serde_json::json!(n.as_f64().unwrap_or(0.0) * 0.5)
                        }
                        _ => x.clone(),
                    };
                    let key = serde_json::to_string(k).unwrap();
                    dup.push((
                        serde_json::to_string(&marker).unwrap(),
                        format!(
                            "{key}:{},{key}:{}",
                            serde_json::to_string(&other).unwrap(),
                            serde_json::to_string(&x).unwrap()
                        ),
                    ));
                    m.insert(marker, Value::Null);
                }
            }
        }
        Op::TruncateArray | Op::DuplicateElement => {
            let Some(p) = choose(v, rng, |_, x| x.as_array().is_some_and(|a| !a.is_empty())) else {
                return;
            };
            let a = get_mut(v, &p).unwrap().as_array_mut().unwrap();
            if let Op::TruncateArray = op {
                let keep = rng.below(a.len());
                a.truncate(keep);
            } else {
                let i = rng.below(a.len());
                let x = a[i].clone();
                a.insert(i, x);
            }
        }
        Op::SwapValues => {
            let Some(p) = choose(v, rng, |p, _| !p.is_empty()) else {
                return;
            };
            let Some(q) = choose(v, rng, |q, _| !q.is_empty()) else {
                return;
            };
            let prefix = |a: &[Seg], b: &[Seg]| {
                a.len() <= b.len()
                    && a.iter().zip(b).all(|(x, y)| match (x, y) {
                        (Seg::Key(x), Seg::Key(y)) => x == y,
                        (Seg::Idx(x), Seg::Idx(y)) => x == y,
                        _ => false,
                    })
            };
            if prefix(&p, &q) || prefix(&q, &p) {
                return;
            }
            let a = std::mem::take(get_mut(v, &p).unwrap());
            let b = std::mem::replace(get_mut(v, &q).unwrap(), a);
            *get_mut(v, &p).unwrap() = b;
        }
        Op::DeepNesting => {
            let Some(p) = choose(v, rng, |_, _| true) else {
                return;
            };
            let depth = *rng.pick(&[3usize, 100, 127, 129, 200, 2000]);
            let x = get_mut(v, &p).unwrap();
            let mut inner = std::mem::take(x);
            for _ in 0..depth {
                inner = if rng.below(2) == 0 {
                    Value::Array(vec![inner])
                } else {
                    serde_json::json!({ "k": inner })
                };
            }
            *x = inner;
        }
        Op::NonAscii => {
            let Some(p) = choose(v, rng, |_, x| x.is_string()) else {
                return;
            };
            let s = *rng.pick(&NON_ASCII);
            let x = get_mut(v, &p).unwrap();
            let old = x.as_str().unwrap_or("").to_string();
            *x = Value::String(if rng.below(2) == 0 {
                s.to_string()
            } else {
                format!("{old}{s}")
            });
        }
        Op::ChangeType => {
            let Some(p) = choose(v, rng, |p, _| !p.is_empty()) else {
                return;
            };
            let x = get_mut(v, &p).unwrap();
            *x = match rng.below(5) {
                0 => Value::String("1".into()),
                1 => serde_json::json!(1),
                2 => serde_json::json!([]),
                3 => serde_json::json!({}),
                _ => serde_json::json!(true),
            };
        }
        Op::LongExpression | Op::NestedExpression | Op::RewriteExpression => {
            let Some(dp) = dynamics_path(v) else { return };
            let state = last_state(v, &dp);
            let Some(Value::Array(dynv)) = get_mut(v, &dp) else {
                return;
            };
            if dynv.is_empty() {
                return;
            }
            let i = rng.below(dynv.len());
            let old = dynv[i].as_str().unwrap_or("0").to_string();
            dynv[i] = Value::String(match op {
                Op::LongExpression => {
                    // The same function as a long sum. Checking costs ~4 ms per term on the
                    // 2-D certificate, so certificates get shorter ones than readers.
                    let terms = if kind == Kind::Certificate {
                        *rng.pick(&[10usize, 100, 300])
                    } else {
                        *rng.pick(&[1_200usize, 20_000, 100_000])
                    };
                    format!("{old}{}", format!(" + 0*{state}").repeat(terms))
                }
                Op::NestedExpression => {
                    let d = *rng.pick(&[10usize, 999, 1000, 1001, 10_000]);
                    match rng.below(3) {
                        0 => format!("{}{old}{}", "(".repeat(d), ")".repeat(d)),
                        1 => format!("{}({old}){}", "abs(".repeat(d), ")".repeat(d)),
                        _ => format!("{}{old}", "-".repeat(2 * (d / 2))),
                    }
                }
                _ => match rng.below(6) {
                    // x^3 as a product (the same function, a wider enclosure).
                    0 => old.replace("x1^3", "x1*x1*x1"),
                    1 => format!("{old} + {state}^2^2^2"),
                    2 => format!("min({old}, 1e300) + max(-1e300, 0*{state})"),
                    3 => format!("sqrt({state}) + {old}"),
                    4 => old.replacen('+', "+*", 1),
                    _ => {
                        let toks = ["(", ")", "+", "*", "^", "-", "sin(", ",", "1e308", "pi"];
                        let mut s = old;
                        for _ in 0..1 + rng.below(4) {
                            let at = rng.below(s.len() + 1);
                            if s.is_char_boundary(at) {
                                let tok = toks[rng.below(toks.len())];
                                s.insert_str(at, tok);
                            }
                        }
                        s
                    }
                },
            });
        }
        Op::EditLeaf => {
            let Some(p) = choose(v, rng, |p, x| in_tree_nodes(p) && x.get("t").is_some()) else {
                return;
            };
            let ubox: Vec<[f64; 2]> = v
                .pointer("/model/system/input_box")
                .and_then(|b| serde_json::from_value(b.clone()).ok())
                .unwrap_or_default();
            let Some(Value::Object(leaf)) = get_mut(v, &p) else {
                return;
            };
            match rng.below(5) {
                0 => {
                    let t = *rng.pick(&["excluded", "local", "proved", "unknown", "refuted"]);
                    leaf.insert("t".into(), t.into());
                }
                1 => {
                    match rng.below(3) {
                        0 => leaf.insert("d".into(), true.into()),
                        1 => leaf.insert("d".into(), false.into()),
                        _ => leaf.remove("d"),
                    };
                }
                2 => {
                    // A witness somewhere in U, at a corner, or just outside.
                    let u: Vec<f64> = ubox
                        .iter()
                        .map(|r| match rng.below(4) {
                            0 => r[0],
                            1 => r[1],
                            2 => r[1].next_up(),
                            _ => r[0] + rng.unit() * (r[1] - r[0]),
                        })
                        .collect();
                    leaf.insert("u".into(), serde_json::json!(u));
                }
                3 => {
                    let m = *rng.pick(&["ibp", "mean_value", "crown", "magic"]);
                    leaf.insert("m".into(), m.into());
                }
                _ => {
                    leaf.remove("u");
                }
            }
        }
        Op::MoveLevel => {
            // Theorem and summary together, so the certificate stays consistent and the
            // change reaches the leaf checks.
            let key = *rng.pick(&[
                "omega1",
                "omega2",
                "c1",
                "c2",
                "delta_nu",
                "delta_omega",
                "kappa",
            ]);
            let s = *rng.pick(&[1.0 + 1e-12, 1.0 - 1e-12, 1.001, 0.999, 1.1, 0.9, 0.5, 2.0]);
            for obj in ["theorem", "summary"] {
                if let Some(x) = v.get_mut(obj).and_then(|o| o.get_mut(key)) {
                    if let Some(f) = x.as_f64() {
                        *x = serde_json::json!(f * s);
                    }
                }
            }
        }
        _ => {}
    }
}

/// Byte-level mutation of the serialized text (may leave invalid JSON or invalid UTF-8).
fn mutate_bytes(b: &mut Vec<u8>, op: Op, rng: &mut Rng) {
    let len = b.len();
    if len == 0 {
        return;
    }
    let at = rng.below(len);
    let span = 1 + rng.below(64.min(len - at));
    match op {
        Op::FlipByte => b[at] = (rng.next() & 0xff) as u8,
        Op::DeleteSpan => {
            b.drain(at..at + span);
        }
        Op::DuplicateSpan => {
            let s: Vec<u8> = b[at..at + span].to_vec();
            b.splice(at..at, s);
        }
        Op::InsertJunk => {
            let j = rng.pick(&JUNK).as_bytes().to_vec();
            b.splice(at..at, j);
        }
        Op::Truncate => b.truncate(at),
        _ => {}
    }
}

/// Serialize, writing each duplicated member twice where its marker is.
fn serialize(v: &Value, dup: &[(String, String)]) -> Vec<u8> {
    let mut text = serde_json::to_string(v).expect("values serialize");
    for (marker, members) in dup {
        text = text.replacen(&format!("{marker}:null"), members, 1);
    }
    text.into_bytes()
}

/// The mutated file: structure-aware mutations on the parsed seed (then re-hashed when asked),
/// byte-level ones on the text.
fn apply(seed_text: &str, kind: Kind, plan: &Plan) -> Vec<u8> {
    let mut rng = Rng(plan.seed);
    let structural = |op: &Op| {
        !matches!(
            op,
            Op::FlipByte | Op::DeleteSpan | Op::DuplicateSpan | Op::InsertJunk | Op::Truncate
        )
    };
    let mut v: Value = serde_json::from_str(seed_text).expect("seed parses");
    let mut dup = Vec::new();
    for op in plan.ops.iter().filter(|o| structural(o)) {
        mutate_value(&mut v, *op, &mut rng, kind, &mut dup);
    }
    if kind == Kind::Certificate && plan.rehash {
        if let Some(model) = v
            .get("model")
            .and_then(|m| serde_json::from_value::<ModelFile>(m.clone()).ok())
        {
            v["model_sha256"] = dosverify_check::model_sha256(&model).into();
        }
    }
    let mut bytes = if plan.ops.iter().any(structural) {
        serialize(&v, &dup)
    } else {
        seed_text.as_bytes().to_vec()
    };
    for op in plan.ops.iter().filter(|o| !structural(o)) {
        mutate_bytes(&mut bytes, *op, &mut rng);
    }
    bytes
}

// ---------------------------------------------------------------------------------------------
// Running a case: its own thread, a time box, panics caught

const TIME_BOX: Duration = Duration::from_secs(120);

/// Run `f` in a fresh thread (default stack, like the checker's leaf threads); a panic or a
/// run longer than `TIME_BOX` is an error. A hung thread is left behind (the test fails).
fn guarded<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T, String> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("fuzz-case".into())
        .spawn(move || {
            let r = catch_unwind(AssertUnwindSafe(f)).map_err(|e| {
                e.downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "non-string panic".into())
            });
            let _ = tx.send(r);
        })
        .expect("spawn");
    match rx.recv_timeout(TIME_BOX) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(msg)) => Err(format!("panic: {msg}")),
        Err(_) => Err(format!("no result within {TIME_BOX:?} (hang)")),
    }
}

/// The readers of a system or model file, as the CLI uses them. `Ok` = readable.
fn read_system_or_model(path: &Path, kind: Kind) -> Result<(), String> {
    use dosverify::system::{eigenvalues, stabilizable, System};
    let file = path.display().to_string();
    let (sys, spec) = match kind {
        Kind::System => {
            let sys = System::load(path).map_err(|e| e.to_string())?;
            let spec = sys.spec.clone();
            (sys, spec)
        }
        _ => {
            let model: ModelFile = dosverify::error::read_json(path).map_err(|e| e.to_string())?;
            let sys = System::from_spec(model.system.clone(), &file).map_err(|e| e.to_string())?;
            let (cs, _) =
                dosverify::settings::from_model(&model, &file).map_err(|e| e.to_string())?;
            cs.validate(&file).map_err(|e| e.to_string())?;
            // The certifier's and the trainer's views of the network (errors are fine).
            let _ = dosverify::certify::net::StateNet::new(&model.network, sys.n);
            let _ = dosverify::nn::Mlp::from_spec(&model.network);
            (sys, model.system)
        }
    };
    // What `dosverify system` computes, plus the settings sections of the file.
    let (a, b) = sys.linearization();
    let _ = eigenvalues(&a);
    let _ = stabilizable(&a, &b);
    let _ = dosverify::baseline::BaselineSettings::from_spec(&spec, &file);
    if let Ok(t) = dosverify::train::TrainSettings::from_system(&sys) {
        let _ = t.validate(&file);
    }
    let mut out = vec![dosverify::interval::Interval::ZERO; sys.n];
    sys.step_interval(&sys.domain.clone(), &sys.input_box.clone(), &mut out);
    let _ = sys.jacobian_interval(&sys.domain.clone(), &sys.input_box.clone());
    Ok(())
}

/// The checker's verdict on a file: 0 accepted, 1 rejected, 2 unreadable.
fn check_code(r: &Result<dosverify_check::Report, String>) -> i32 {
    match r {
        Ok(rep) if rep.accepted => 0,
        Ok(_) => 1,
        Err(_) => 2,
    }
}

static BINARY_RUNS: AtomicUsize = AtomicUsize::new(0);

fn exit_code(bin: &Path, args: &[&std::ffi::OsStr]) -> Option<i32> {
    let out = std::process::Command::new(bin).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("panicked"),
        "{bin:?} {args:?} panicked: {err}"
    );
    BINARY_RUNS.fetch_add(1, Ordering::Relaxed);
    out.status.code()
}

fn tool_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_dosverify"))
}

/// The stand-alone checker, built next to the tool by `cargo test --workspace`.
fn checker_bin() -> Option<PathBuf> {
    let p = tool_bin().with_file_name(format!("dosverify-check{}", std::env::consts::EXE_SUFFIX));
    p.exists().then_some(p)
}

// ---------------------------------------------------------------------------------------------
// The theorem at sampled points, in plain f64

/// Plain f64 evaluation of an expression (the test's own, independent of tape and checker).
fn eval_f64(e: &Expr, vars: &[f64]) -> f64 {
    let mut v: Vec<f64> = Vec::with_capacity(e.nodes().len());
    for n in e.nodes() {
        let r = match *n {
            ENode::Num(c) => c,
            ENode::Var(i) => vars[i],
            ENode::Neg(a) => -v[a],
            ENode::Bin(op, a, b) => match op {
                BinOp::Add => v[a] + v[b],
                BinOp::Sub => v[a] - v[b],
                BinOp::Mul => v[a] * v[b],
                BinOp::Div => v[a] / v[b],
            },
            ENode::PowI(a, k) => v[a].powi(k),
            ENode::Pow(a, b) => v[a].powf(v[b]),
            ENode::Call1(f, a) => {
                let x = v[a];
                match f {
                    Func::Sin => x.sin(),
                    Func::Cos => x.cos(),
                    Func::Tan => x.tan(),
                    Func::Exp => x.exp(),
                    Func::Log => x.ln(),
                    Func::Sqrt => x.sqrt(),
                    Func::Tanh => x.tanh(),
                    Func::Abs => x.abs(),
                    Func::Min | Func::Max => f64::NAN,
                }
            }
            ENode::Call2(f, a, b) => {
                let (x, y) = (v[a], v[b]);
                if x.is_nan() || y.is_nan() {
                    f64::NAN
                } else if f == Func::Min {
                    x.min(y)
                } else {
                    x.max(y)
                }
            }
        };
        v.push(r);
    }
    v[v.len() - 1]
}

/// An accepted certificate's mathematics in f64: `f`, `ν`, `ω`, the boxes, a tolerance.
struct Oracle<'a> {
    c: &'a Certificate,
    n: usize,
    m: usize,
    exprs: Vec<Expr>,
    /// The C5 leaves with their boxes (empty without an extension).
    c5: Vec<(Vec<[f64; 2]>, Leaf)>,
}

/// Slack on the strict side: the checker proves its claims with outward rounding; f64 here
/// rounds to nearest, so equalities at the last bits are not violations.
fn tol(v: f64) -> f64 {
    1e-9 * (1.0 + v.abs())
}

impl<'a> Oracle<'a> {
    fn new(c: &'a Certificate) -> Result<Oracle<'a>, String> {
        let s = &c.model.system;
        let vars: Vec<String> = s.states.iter().chain(&s.inputs).cloned().collect();
        let exprs = s
            .dynamics
            .iter()
            .map(|d| expr::parse(d, &vars, &s.params).map_err(|e| e.to_string()))
            .collect::<Result<Vec<_>, _>>()?;
        let c5 = c
            .conditions
            .c5
            .as_ref()
            .map(|p| leaves(p).into_iter().map(|(b, l)| (b, l.clone())).collect())
            .unwrap_or_default();
        Ok(Oracle {
            c,
            n: s.states.len(),
            m: s.inputs.len(),
            exprs,
            c5,
        })
    }
    fn f(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
        let v: Vec<f64> = x.iter().chain(u).copied().collect();
        self.exprs.iter().map(|e| eval_f64(e, &v)).collect()
    }
    fn nu(&self, x: &[f64]) -> f64 {
        let t = &self.c.theorem;
        let e: Vec<f64> = x.iter().zip(&t.x_eq).map(|(a, b)| a - b).collect();
        let mut s = 0.0;
        for i in 0..self.n {
            for j in 0..self.n {
                s += e[i] * t.p[i][j] * e[j];
            }
        }
        s
    }
    fn omega(&self, x: &[f64]) -> f64 {
        let mut z: Vec<f64> = x.iter().chain(x).copied().collect();
        let layers = &self.c.model.network.layers;
        for (l, layer) in layers.iter().enumerate() {
            z = layer
                .weights
                .iter()
                .zip(&layer.biases)
                .map(|(w, b)| {
                    let s = w.iter().zip(&z).map(|(a, b)| a * b).sum::<f64>() + b;
                    if l + 1 < layers.len() {
                        s.max(0.0)
                    } else {
                        s
                    }
                })
                .collect();
        }
        z[0]
    }
    fn in_box(b: &[[f64; 2]], y: &[f64]) -> bool {
        b.len() == y.len()
            && b.iter()
                .zip(y)
                .all(|(r, v)| r[0] - tol(r[0]) <= *v && *v <= r[1] + tol(r[1]))
    }
    fn in_x(&self, y: &[f64]) -> bool {
        Self::in_box(&self.c.model.system.domain, y)
    }
    fn in_u(&self, u: &[f64]) -> bool {
        Self::in_box(&self.c.model.system.input_box, u)
    }
    fn linear_u(&self, x: &[f64]) -> Vec<f64> {
        let t = &self.c.theorem;
        (0..self.m)
            .map(|j| {
                t.u_eq[j]
                    + (0..self.n)
                        .map(|k| t.k[j][k] * (x[k] - t.x_eq[k]))
                        .sum::<f64>()
            })
            .collect()
    }
}

/// The leaves of a partition with their boxes (preorder bisection, iterative).
fn leaves(p: &Partition) -> Vec<(Vec<[f64; 2]>, &Leaf)> {
    let mut out = Vec::new();
    let mut stack = vec![p.region.clone()];
    for node in &p.nodes {
        let Some(b) = stack.pop() else { break };
        match node {
            Node::Split(d) => {
                let mid = 0.5 * (b[*d][0] + b[*d][1]);
                let (mut lo, mut hi) = (b.clone(), b);
                lo[*d][1] = mid;
                hi[*d][0] = mid;
                stack.push(hi);
                stack.push(lo);
            }
            Node::Leaf(l) => out.push((b, &**l)),
        }
    }
    out
}

type Claim = Result<(), String>;

/// One claim of the theorem at a point `x` of a leaf's box.
type PointClaim = fn(&Oracle, &Leaf, &[f64]) -> Claim;

fn claim(ok: bool, what: impl FnOnce() -> String) -> Claim {
    if ok {
        Ok(())
    } else {
        Err(what())
    }
}

// One small function per claim of the theorem at a point x of a leaf (certs/SCHEMA.md).

/// C1 proved and local leaves: the linear feedback stays in U and contracts ν by (1−κ).
fn prop_c1_contracts(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
    let t = &o.c.theorem;
    let u = o.linear_u(x);
    let (v, vf) = (o.nu(x), o.nu(&o.f(x, &u)));
    // The claim of C1 is for E_c1 (inputs by the ellipsoidal bound, contraction on it).
    if v > t.c1 {
        return Ok(());
    }
    claim(o.in_u(&u), || format!("C1: u*+K(x−x*) = {u:?} ∉ U"))?;
    claim(vf <= (1.0 - t.kappa) * v + tol(v), || {
        format!("C1: ν(f) = {vf} > (1−κ)ν = {}", (1.0 - t.kappa) * v)
    })
}

/// C2 proved leaves: the witness is in U, keeps f in X and decreases ν by δν.
fn prop_c2_decreases(o: &Oracle, l: &Leaf, x: &[f64]) -> Claim {
    let t = &o.c.theorem;
    let u = l.u.clone().ok_or("C2 proved leaf without a witness")?;
    let y = o.f(x, &u);
    let (v, vy) = (o.nu(x), o.nu(&y));
    claim(o.in_u(&u), || format!("C2: witness {u:?} ∉ U"))?;
    claim(o.in_x(&y), || format!("C2: f(x,u) = {y:?} ∉ X"))?;
    claim(vy - v <= -t.delta_nu + tol(v), || {
        format!("C2: ν(f) − ν = {} > −δν = {}", vy - v, -t.delta_nu)
    })
}

/// C3 proved leaves: ν ≤ c2.
fn prop_c3_inside(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
    let (v, c2) = (o.nu(x), o.c.theorem.c2);
    claim(v <= c2 + tol(c2), || format!("C3: ν = {v} > c2 = {c2}"))
}

/// C4 proved leaves: the witness is in U, keeps f in X and decreases ω by δω.
fn prop_c4_decreases(o: &Oracle, l: &Leaf, x: &[f64]) -> Claim {
    let t = &o.c.theorem;
    let u = l.u.clone().ok_or("C4 proved leaf without a witness")?;
    let y = o.f(x, &u);
    let (w, wy) = (o.omega(x), o.omega(&y));
    claim(o.in_u(&u), || format!("C4: witness {u:?} ∉ U"))?;
    claim(o.in_x(&y), || format!("C4: f(x,u) = {y:?} ∉ X"))?;
    claim(wy - w <= -t.delta_omega + tol(w), || {
        format!("C4: ω(f) − ω = {} > −δω = {}", wy - w, -t.delta_omega)
    })
}

/// C4 leaves marked d: inside D = {ω ≤ ω2} ∪ E_c2.
fn prop_c4_in_d(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
    let t = &o.c.theorem;
    let (v, w) = (o.nu(x), o.omega(x));
    claim(
        v <= t.c2 + tol(t.c2) || w <= t.omega2 + tol(t.omega2),
        || format!("d leaf: ν = {v} > c2 and ω = {w} > ω2"),
    )
}

/// A point of `D = {ω ≤ ω2} ∪ E_c2` (with the strict-side slack).
fn in_d(o: &Oracle, x: &[f64]) -> bool {
    let t = &o.c.theorem;
    o.nu(x) <= t.c2 + tol(t.c2) || o.omega(x) <= t.omega2 + tol(t.omega2)
}

/// C5 `in_d` leaves lie in D.
fn prop_c5_in_d(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
    claim(in_d(o, x), || "C5 in_d leaf: the point is not in D".into())
}

/// C5 `reach` leaves: the witness, held for the leaf's `s` steps, keeps the point in X and maps
/// it into D or a leaf of a lower layer.
fn prop_c5_reach(o: &Oracle, l: &Leaf, x: &[f64]) -> Claim {
    let k = l.k.ok_or("reach leaf without a layer")?;
    let u = l.u.clone().unwrap_or_default();
    claim(o.in_u(&u), || format!("C5: witness {u:?} ∉ U"))?;
    let mut y = x.to_vec();
    for step in 1..=l.s.unwrap_or(1) {
        y = o.f(&y, &u);
        claim(o.in_x(&y), || {
            format!("C5: step {step} of the hold, {y:?} ∉ X")
        })?;
    }
    let lower = o.c5.iter().any(|(b, m)| {
        b.iter().zip(&y).all(|(r, v)| r[0] <= *v && *v <= r[1])
            && match m.t {
                LeafKind::InD => true,
                LeafKind::Reach => m.k.is_some_and(|j| j < k),
                _ => false,
            }
    });
    claim(in_d(o, &y) || lower, || {
        format!("C5: f(x,u) = {y:?} is neither in D nor in a leaf of layer < {k}")
    })
}

/// Excluded (and unknown, refuted) leaves lie outside the condition's set.
fn prop_excluded(cond: usize) -> PointClaim {
    fn c1(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
        let (v, c1) = (o.nu(x), o.c.theorem.c1);
        claim(v > c1 - tol(c1), || {
            format!("C1 excluded: ν = {v} ≤ c1 = {c1}")
        })
    }
    fn c2(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
        let (v, t) = (o.nu(x), &o.c.theorem);
        claim(v > t.c2 - tol(t.c2) || v < t.c1 + tol(t.c1), || {
            format!("C2 excluded: c1 ≤ ν = {v} ≤ c2")
        })
    }
    fn c3(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
        let (w, w1) = (o.omega(x), o.c.theorem.omega1);
        claim(w > w1 - tol(w1), || {
            format!("C3 excluded: ω = {w} ≤ ω1 = {w1}")
        })
    }
    // C4 is needed outside E_c2 only (inside it the ν-controller drives).
    fn c4(o: &Oracle, _: &Leaf, x: &[f64]) -> Claim {
        let (w, v, t) = (o.omega(x), o.nu(x), &o.c.theorem);
        claim(
            w > t.omega2 - tol(t.omega2) || w < t.omega1 + tol(t.omega1) || v <= t.c2 + tol(t.c2),
            || format!("C4 excluded: ω1 ≤ ω = {w} ≤ ω2 and ν = {v} > c2"),
        )
    }
    [c1, c2, c3, c4][cond]
}

/// The claims a leaf of condition `cond` (0-based) makes at every point of its box.
fn leaf_claims(cond: usize, l: &Leaf) -> Vec<PointClaim> {
    use LeafKind::*;
    let mut v = match (cond, l.t) {
        (4, None) => vec![],
        (4, InD) => vec![prop_c5_in_d as PointClaim],
        (4, Reach) => vec![prop_c5_reach as PointClaim],
        (_, Excluded | Unknown | Refuted) => vec![prop_excluded(cond)],
        (0, Proved | Local) => vec![prop_c1_contracts as PointClaim],
        (1, Proved) => vec![prop_c2_decreases as _],
        (2, Proved) => vec![prop_c3_inside as _],
        (3, Proved) => vec![prop_c4_decreases as _],
        _ => vec![],
    };
    if cond == 3 && l.d == Some(true) {
        v.push(prop_c4_in_d);
    }
    v
}

static POINTS_CHECKED: AtomicUsize = AtomicUsize::new(0);
/// Accepted certificates the tool's controller still refuses (informational).
static CONTROLLER_REFUSED: AtomicUsize = AtomicUsize::new(0);
static ACCEPTED_MUTANTS: AtomicUsize = AtomicUsize::new(0);

/// Sample an accepted certificate's claims: the theorem's requirements, then points in a
/// sample of each condition's leaves (centre, a corner, random points) and uniform points of
/// each region located in their leaves. Returns the number of (point, claim) pairs checked.
fn theorem_holds(c: &Certificate, rng: &mut Rng) -> Result<usize, String> {
    let o = Oracle::new(c)?;
    let t = &c.theorem;
    let mut checked = 0;
    // The theorem's own numbers and the equilibrium.
    claim(
        0.0 < t.kappa && t.kappa < 1.0 && 0.0 < t.c1 && t.c1 <= t.c2,
        || "κ / c1 / c2 requirements".into(),
    )?;
    claim(
        t.delta_nu > 0.0 && t.delta_omega > 0.0 && t.omega1 <= t.omega2,
        || "δν / δω / ω1 ≤ ω2 requirements".into(),
    )?;
    claim(o.in_x(&t.x_eq) && o.in_u(&t.u_eq), || {
        "x* ∈ X, u* ∈ U".into()
    })?;
    let fe = o.f(&t.x_eq, &t.u_eq);
    claim(
        fe.iter()
            .zip(&t.x_eq)
            .all(|(a, b)| (a - b).abs() <= tol(*b)),
        || format!("f(x*, u*) = {fe:?} ≠ x*"),
    )?;
    checked += 4;
    // C3 and C4 cover X.
    let dom = &c.model.system.domain;
    for p in [&c.conditions.c3, &c.conditions.c4] {
        claim(&p.region == dom, || "C3/C4 region ≠ X".into())?;
    }
    let mut parts = vec![
        &c.conditions.c1.partition,
        &c.conditions.c2,
        &c.conditions.c3,
        &c.conditions.c4,
    ];
    if let Some(c5) = &c.conditions.c5 {
        claim(&c5.region == dom, || "C5 region ≠ X".into())?;
        parts.push(c5);
    }
    for (cond, part) in parts.iter().enumerate() {
        let ls = leaves(part);
        claim(!ls.is_empty(), || format!("C{}: no leaves", cond + 1))?;
        // Leaf-directed samples.
        for _ in 0..40.min(ls.len()) {
            let (b, l) = &ls[rng.below(ls.len())];
            for s in 0..3 {
                let x: Vec<f64> = b
                    .iter()
                    .map(|r| match s {
                        0 => 0.5 * (r[0] + r[1]),
                        1 => r[0],
                        _ => r[0] + rng.unit() * (r[1] - r[0]),
                    })
                    .collect();
                let x: Vec<f64> = x
                    .iter()
                    .zip(b)
                    .map(|(v, r)| v.min(r[1]).max(r[0]))
                    .collect();
                for p in leaf_claims(cond, l) {
                    p(&o, l, &x).map_err(|e| format!("{e} at x = {x:?} (leaf {b:?})"))?;
                    checked += 1;
                }
            }
        }
        // Uniform samples of the region, each against every leaf containing it.
        for _ in 0..20 {
            let x: Vec<f64> = part
                .region
                .iter()
                .map(|r| r[0] + rng.unit() * (r[1] - r[0]))
                .collect();
            for (b, l) in ls
                .iter()
                .filter(|(b, _)| b.iter().zip(&x).all(|(r, v)| r[0] <= *v && *v <= r[1]))
            {
                for p in leaf_claims(cond, l) {
                    p(&o, l, &x).map_err(|e| format!("{e} at x = {x:?} (leaf {b:?})"))?;
                    checked += 1;
                }
            }
        }
    }
    // Regions listed as unproved lie outside the certified sets.
    for (i, r) in c.unproved.iter().enumerate().take(50) {
        let cond = ["C1", "C2", "C3", "C4"]
            .iter()
            .position(|s| *s == r.condition)
            .ok_or(format!("unproved[{i}]: condition {}", r.condition))?;
        let x: Vec<f64> =
            r.lo.iter()
                .zip(&r.hi)
                .map(|(a, b)| a + rng.unit() * (b - a))
                .collect();
        let dummy = Leaf::bare(LeafKind::Unknown);
        prop_excluded(cond)(&o, &dummy, &x).map_err(|e| format!("unproved[{i}]: {e}"))?;
        checked += 1;
    }
    // The volume claim against a Monte Carlo estimate of vol(D)/vol(X) (5σ slack).
    let k = 4000;
    let inside = (0..k)
        .filter(|_| {
            let x: Vec<f64> = dom
                .iter()
                .map(|r| r[0] + rng.unit() * (r[1] - r[0]))
                .collect();
            o.omega(&x) <= t.omega2
                || o.nu(&x) <= t.c2
                || o.c5.iter().any(|(b, l)| {
                    matches!(l.t, LeafKind::InD | LeafKind::Reach)
                        && b.iter().zip(&x).all(|(r, v)| r[0] <= *v && *v <= r[1])
                })
        })
        .count() as f64
        / k as f64;
    let slack = 5.0 * (inside * (1.0 - inside) / k as f64).sqrt() + 2.0 / k as f64;
    let claimed = c.summary.certified_volume_fraction;
    claim(claimed <= inside + slack, || {
        format!("certified volume fraction {claimed} > sampled {inside} + {slack}")
    })?;
    Ok(checked + 1)
}

// ---------------------------------------------------------------------------------------------
// The fuzz targets

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        max_shrink_iters: 32,
        failure_persistence: None,
        ..Config::default()
    })
}

#[test]
fn fuzz_system_and_model_readers() {
    let seeds = reader_seeds();
    let cases = 10 * budget();
    let t0 = Instant::now();
    let counts = std::sync::Mutex::new([0usize; 2]);
    let res = runner(cases).run(&plan(seeds.len()), |plan| {
        let (kind, name, text) = &seeds[plan.file];
        let bytes = apply(text, *kind, &plan);
        let path = write_case(&bytes);
        let kind = *kind;
        let p = path.clone();
        let r = guarded(move || read_system_or_model(&p, kind))
            .map_err(|e| TestCaseError::fail(format!("{name}: {e} ({plan:?}, {path:?})")))?;
        counts.lock().unwrap()[usize::from(r.is_ok())] += 1;
        // A sample through the real binary: exactly 0 (readable) or 2 (bad input).
        if kind == Kind::System && plan.seed % 16 == 0 {
            let code = exit_code(&tool_bin(), &["system".as_ref(), path.as_os_str()]);
            let want = if r.is_ok() { 0 } else { 2 };
            prop_assert_eq!(
                code,
                Some(want),
                "{}: `dosverify system` on {:?}",
                name,
                plan
            );
        }
        std::fs::remove_file(&path).ok();
        Ok(())
    });
    let [bad, good] = *counts.lock().unwrap();
    eprintln!(
        "fuzz readers: {cases} cases in {:.1} s ({good} readable, {bad} errors)",
        t0.elapsed().as_secs_f64()
    );
    if let Err(e) = res {
        panic!("{e}");
    }
    assert!(good > 0 && bad > 0, "readable {good}, errors {bad}");
    // Failing cases stay for inspection; an empty directory goes (the other target may still
    // be using it, then this does nothing).
    std::fs::remove_dir(scratch_dir()).ok();
}

#[test]
fn fuzz_certificates() {
    let seeds = cert_seeds();
    // The goldens are true: the oracle must agree (and this makes the count non-vacuous).
    let mut rng = Rng(1);
    for (name, text) in &seeds {
        let c: Certificate = serde_json::from_str(text).unwrap();
        theorem_holds(&c, &mut rng).unwrap_or_else(|e| panic!("{name}: oracle: {e}"));
    }
    let cases = budget();
    let t0 = Instant::now();
    let verdicts = std::sync::Mutex::new([0usize; 3]);
    let res = runner(cases).run(&plan(seeds.len()), |plan| {
        let (name, text) = &seeds[plan.file];
        let bytes = apply(text, Kind::Certificate, &plan);
        let path = write_case(&bytes);
        let p = path.clone();
        let (rep, tool_ok) = guarded(move || {
            let rep = dosverify_check::check_file(&p);
            // The tool's own readers of a certificate (simulate, report, controller).
            let tool_ok = dosverify::error::read_json::<Certificate>(&p)
                .ok()
                .map(|c| dosverify::controller::Controller::from_certificate(&c).is_ok());
            (rep, tool_ok)
        })
        .map_err(|e| TestCaseError::fail(format!("{name}: {e} ({plan:?}, {path:?})")))?;
        let code = check_code(&rep);
        if std::env::var("DOSVERIFY_FUZZ_VERBOSE").is_ok() {
            let what = match &rep {
                Ok(r) => r.failure.clone().unwrap_or_else(|| "ACCEPTED".into()),
                Err(e) => e.clone(),
            };
            let what: String = what.chars().take(150).collect();
            eprintln!("case {name} {:?}: {what}", plan.ops);
        }
        verdicts.lock().unwrap()[code as usize] += 1;
        if let Ok(r) = &rep {
            if r.accepted {
                // Both sides read files the same strict way.
                prop_assert!(
                    tool_ok.is_some(),
                    "{}: accepted but the tool cannot read it",
                    name
                );
                if tool_ok == Some(false) {
                    CONTROLLER_REFUSED.fetch_add(1, Ordering::Relaxed);
                }
                // Accepted after a mutation: the theorem must still hold where we look.
                let c: Certificate = serde_json::from_slice(&bytes)
                    .map_err(|e| TestCaseError::fail(format!("accepted but unreadable: {e}")))?;
                let mut rng = Rng(plan.seed ^ 0xA5A5);
                let n = theorem_holds(&c, &mut rng).map_err(|e| {
                    TestCaseError::fail(format!("{name}: ACCEPTED after {plan:?} but false: {e}"))
                })?;
                POINTS_CHECKED.fetch_add(n, Ordering::Relaxed);
                ACCEPTED_MUTANTS.fetch_add(1, Ordering::Relaxed);
            }
        }
        // A sample through the real binaries: the documented exit codes, and the same verdict.
        if plan.seed % 8 == 0 {
            let args = ["check".as_ref(), path.as_os_str()];
            prop_assert_eq!(exit_code(&tool_bin(), &args), Some(code), "dosverify check");
            if let Some(b) = checker_bin() {
                prop_assert_eq!(
                    exit_code(&b, &[path.as_os_str()]),
                    Some(code),
                    "dosverify-check"
                );
            }
        }
        std::fs::remove_file(&path).ok();
        Ok(())
    });
    let v = *verdicts.lock().unwrap();
    eprintln!(
        "fuzz certificates: {cases} cases in {:.1} s (accepted {}, rejected {}, unreadable {}); \
         {} accepted mutants re-verified at {} sampled claims ({} refused by the controller); \
         {} binary runs",
        t0.elapsed().as_secs_f64(),
        v[0],
        v[1],
        v[2],
        ACCEPTED_MUTANTS.load(Ordering::Relaxed),
        POINTS_CHECKED.load(Ordering::Relaxed),
        CONTROLLER_REFUSED.load(Ordering::Relaxed),
        BINARY_RUNS.load(Ordering::Relaxed),
    );
    if let Err(e) = res {
        panic!("{e}");
    }
    assert!(
        POINTS_CHECKED.load(Ordering::Relaxed) > 0,
        "no accepted mutant was re-verified: the property is vacuous"
    );
    assert!(v[1] > 0 && v[2] > 0, "verdicts {v:?}");
    std::fs::remove_dir(scratch_dir()).ok();
}

/// The oracle has teeth: false claims the checker rejects are false by its sampling too.
#[test]
fn oracle_refutes_false_certificates() {
    let mut rng = Rng(7);
    let good = tiny::tiny_cert();
    assert!(theorem_holds(&good, &mut rng).unwrap() > 100);
    // A decrease the witnesses cannot deliver.
    let mut c = good.clone();
    c.theorem.delta_omega = 0.6;
    assert!(!dosverify_check::check(&c).accepted);
    let e = theorem_holds(&c, &mut rng).unwrap_err();
    assert!(e.contains("C4"), "{e}");
    // A band raised over leaves that were excluded only above it, outside E_c2 ([0.96875, 1]:
    // ω = |x| > 0.95, ν = x² > c2 = 0.81). (Lowering ω1 instead is no longer false: the leaves
    // it brings into the band lie inside E_c2, where C4 is not needed.)
    let mut c = good.clone();
    c.theorem.omega2 = 1.0;
    c.summary.omega2 = 1.0;
    let e = theorem_holds(&c, &mut rng).unwrap_err();
    assert!(e.contains("C4"), "{e}");
    // A volume claim beyond D.
    let mut c = good.clone();
    c.summary.certified_volume_fraction = 1.0;
    c.theorem.omega2 = 0.5;
    assert!(theorem_holds(&c, &mut rng).is_err());
    // The dynamics changed under the certificate.
    let mut c = good;
    c.model.system.dynamics = vec!["x + 0.5*u + 0.3".into()];
    assert!(theorem_holds(&c, &mut rng).is_err());
}

// ---------------------------------------------------------------------------------------------
// Regression tests: one per finding of the fuzzer (see the report in git history).

/// Finding 1: `dosverify system` panicked in nalgebra's SVD ("Singular value was NaN", exit
/// 101) when the linearization at x* was not finite (here ∂sqrt(x2)/∂x2 = ∞ at x2 = 0). Now
/// the system is refused at load, naming the component: exit 2.
#[test]
fn finding_infinite_jacobian_at_the_equilibrium() {
    let text =
        read("certs/paper_2d.system.json").replace("\"x1 + dt*x2\"", "\"sqrt(x2) + x1 + dt*x2\"");
    let spec: SystemSpec = serde_json::from_str(&text).unwrap();
    let e = dosverify::system::System::from_spec(spec, "f.json").unwrap_err();
    assert_eq!(e.field, "dynamics[0]");
    assert!(e.message.contains("no finite Jacobian"), "{e}");
    let p = write_case(text.as_bytes());
    assert_eq!(
        exit_code(&tool_bin(), &["system".as_ref(), p.as_os_str()]),
        Some(2)
    );
    // The same function written without the singular term still loads.
    let ok = text.replace("sqrt(x2) + ", "");
    assert!(dosverify::system::System::from_spec(serde_json::from_str(&ok).unwrap(), "f").is_ok());
}

/// Finding 2: huge but finite parameters (`"b": 1e300` in the pendulum) gave a finite
/// linearization whose SVD overflowed inside nalgebra ("Singular value was NaN", exit 101).
/// `stabilizable` and `eigenvalues` now scale by a power of two first and bound the
/// iterations (nalgebra's default is unbounded), so `dosverify system` answers: exit 0.
#[test]
fn finding_huge_parameters_overflow_the_svd() {
    let text = read("examples/pendulum.json").replace("\"b\": 0.1", "\"b\": 1e300");
    assert!(text.contains("1e300"));
    let sys =
        dosverify::system::System::from_spec(serde_json::from_str(&text).unwrap(), "p").unwrap();
    let (a, b) = sys.linearization();
    let eig = dosverify::system::eigenvalues(&a);
    assert!(eig.iter().all(|l| l.norm().is_finite()), "{eig:?}");
    let _ = dosverify::system::stabilizable(&a, &b);
    let p = write_case(text.as_bytes());
    assert_eq!(
        exit_code(&tool_bin(), &["system".as_ref(), p.as_os_str()]),
        Some(0)
    );
    // Non-finite matrices give NaN eigenvalues and "not stabilizable", not a hang or a panic.
    let mut bad = a.clone();
    bad[(0, 0)] = f64::NAN;
    assert!(dosverify::system::eigenvalues(&bad)[0].re.is_nan());
    assert!(!dosverify::system::stabilizable(&bad, &b));
    // The ordinary answers are unchanged.
    let sys = dosverify::system::System::load(&repo("examples/paper_2d.json")).unwrap();
    let (a, b) = sys.linearization();
    assert!(dosverify::system::stabilizable(&a, &b));
}
