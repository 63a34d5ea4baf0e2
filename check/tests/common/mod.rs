//! Test support: the tiny hand-built certificate (1-D linear system, 2-neuron network
//! ω(x) = |x|), helpers to walk trees and fill in summaries, the tree builder (`build`), the
//! small certificates exercising the version-2 features (`certs`) and the tampering helper
//! shared with the `make_bad` example (`tamper`).
#![allow(dead_code)]
#![allow(clippy::needless_range_loop)]

pub mod build;
pub mod certs;
pub mod tamper;

use dosverify_check::model_sha256;
use dosverify_check::schema::*;
use std::collections::BTreeMap;

pub fn leaf(t: LeafKind) -> Leaf {
    Leaf::bare(t)
}
fn s() -> Node {
    Node::Split(0)
}
fn e() -> Node {
    Node::leaf(leaf(LeafKind::Excluded))
}
fn ed() -> Node {
    let mut l = leaf(LeafKind::Excluded);
    l.d = Some(true);
    Node::leaf(l)
}
fn loc() -> Node {
    Node::leaf(leaf(LeafKind::Local))
}
fn p() -> Node {
    Node::leaf(leaf(LeafKind::Proved))
}
fn pu(u: f64, d: bool) -> Node {
    let mut l = leaf(LeafKind::Proved);
    l.u = Some(vec![u]);
    l.d = d.then_some(true);
    l.m = Some(Method::MeanValue);
    Node::leaf(l)
}

pub fn cs(proved: u64, excluded: u64) -> ConditionSummary {
    ConditionSummary {
        status: "proved".into(),
        proved,
        excluded,
        unknown: 0,
        refuted: 0,
        target_level: 0.0,
        certified_level: 0.0,
    }
}

/// The network `ω(x) = |x_dim|` on the hyper-interval embedding of an `n`-dimensional state.
pub fn abs_net(n: usize, dim: usize) -> MlpSpec {
    let mut a = vec![0.0; 2 * n];
    a[dim] = 0.5;
    a[n + dim] = 0.5;
    let b: Vec<f64> = a.iter().map(|v| -v).collect();
    MlpSpec {
        layers: vec![
            LayerSpec {
                weights: vec![a, b],
                biases: vec![0.0, 0.0],
            },
            LayerSpec {
                weights: vec![vec![1.0, 1.0]],
                biases: vec![0.0],
            },
        ],
    }
}

/// `x+ = x + 0.5u`, `U = X = [-1, 1]`, `P = 1`, `K = -1`, `ω(x) = |x|`.
pub fn tiny_cert() -> Certificate {
    let system = SystemSpec {
        name: "tiny-1d".into(),
        states: vec!["x".into()],
        inputs: vec!["u".into()],
        params: BTreeMap::new(),
        dynamics: vec!["x + 0.5*u".into()],
        input_box: vec![[-1.0, 1.0]],
        domain: vec![[-1.0, 1.0]],
        equilibrium: Some(EquilibriumSpec {
            x: vec![0.0],
            u: vec![0.0],
        }),
        time_budget_s: None,
        training: None,
        baseline: None,
        certification: None,
    };
    let model = ModelFile {
        format: "dosverify-model".into(),
        schema_version: MODEL_SCHEMA_VERSION,
        tool_version: "test".into(),
        system,
        alpha: AlphaSpec {
            kind: "nu".into(),
            scale: 1.0,
        },
        baseline: BaselineSpec {
            design: "lqr".into(),
            p: vec![vec![1.0]],
            k: vec![vec![-1.0]],
            c1: 0.25,
            kappa: 0.5,
            c2: 0.81,
            delta_nu: 0.1,
            c2_grid: None,
        },
        embedding: "hyper-interval".into(),
        network: abs_net(1, 0),
        policy: None,
        training: serde_json::json!({"note": "hand-built"}),
    };
    let c1 = C1Proof {
        local_radius: vec![0.45],
        local_method: LocalMethod::Margin,
        partition: Partition {
            region: vec![[-0.6, 0.6]],
            nodes: vec![
                s(),
                s(),
                s(),
                p(),
                loc(),
                loc(),
                s(),
                loc(),
                s(),
                loc(),
                p(),
            ],
        },
    };
    let c2 = Partition {
        region: vec![[-0.95, 0.95]],
        nodes: vec![
            s(),
            s(),
            s(),
            pu(1.0, false),
            pu(1.0, false),
            e(),
            s(),
            e(),
            s(),
            pu(-1.0, false),
            pu(-1.0, false),
        ],
    };
    let c3 = Partition {
        region: vec![[-1.0, 1.0]],
        nodes: vec![
            s(),
            s(),
            s(),
            s(),
            e(),
            p(),
            p(),
            p(),
            s(),
            p(),
            s(),
            p(),
            s(),
            p(),
            e(),
        ],
    };
    let c4 = Partition {
        region: vec![[-1.0, 1.0]],
        nodes: vec![
            s(),
            s(),
            s(),
            s(),
            s(),
            s(),
            e(),
            pu(1.0, false),
            pu(1.0, true),
            pu(1.0, true),
            ed(),
            ed(),
            s(),
            ed(),
            s(),
            ed(),
            s(),
            pu(-1.0, true),
            s(),
            pu(-1.0, true),
            s(),
            pu(-1.0, false),
            e(),
        ],
    };
    let mut conditions = BTreeMap::new();
    conditions.insert("c1".to_string(), cs(6, 0));
    conditions.insert("c2".to_string(), cs(4, 2));
    conditions.insert("c3".to_string(), cs(6, 2));
    conditions.insert("c4".to_string(), cs(6, 6));
    let theorem = Theorem {
        x_eq: vec![0.0],
        u_eq: vec![0.0],
        p: vec![vec![1.0]],
        k: vec![vec![-1.0]],
        c1: 0.25,
        kappa: 0.5,
        c2: 0.81,
        delta_nu: 0.1,
        omega1: 0.85,
        omega2: 0.95,
        delta_omega: 0.1,
        centre: vec![[0.0, 0.0]],
        fixed_point: FixedPoint::Exact,
        extension_layers: 0,
    };
    let summary = Summary {
        omega1: 0.85,
        omega2: 0.95,
        c1: 0.25,
        c2: 0.81,
        omega_volume_fraction: 0.9375,
        certified_volume_fraction: 0.9375,
        estimated_volume_fraction: 0.95,
        ellipsoid_volume_fraction: 0.9,
        conditions,
        extension: None,
    };
    let mut cert = Certificate {
        format: "dosverify-certificate".into(),
        schema_version: CERT_SCHEMA_VERSION,
        tool_version: "test".into(),
        model_sha256: String::new(),
        model,
        settings: serde_json::json!({}),
        theorem,
        conditions: Conditions {
            c1,
            c2,
            c2_matrix: None,
            c3,
            c4,
            c5: None,
        },
        summary,
        unproved: vec![],
    };
    cert.model_sha256 = model_sha256(&cert.model);
    cert
}

/// A leaf of a walked tree: its node index, its box and the leaf.
pub struct WLeaf<'a> {
    pub node: usize,
    pub bx: Vec<[f64; 2]>,
    pub leaf: &'a Leaf,
}

/// The leaves of a partition in tree order (preorder bisection at `0.5*(lo+hi)`); panics on a
/// malformed tree (test data only).
pub fn walk(p: &Partition) -> Vec<WLeaf<'_>> {
    let mut out = Vec::new();
    let mut stack = vec![p.region.clone()];
    let mut i = 0;
    while let Some(bx) = stack.pop() {
        match &p.nodes[i] {
            Node::Split(d) => {
                let m = 0.5 * (bx[*d][0] + bx[*d][1]);
                let mut lo = bx.clone();
                lo[*d][1] = m;
                let mut hi = bx;
                hi[*d][0] = m;
                stack.push(hi);
                stack.push(lo);
            }
            Node::Leaf(l) => out.push(WLeaf {
                node: i,
                bx,
                leaf: l,
            }),
        }
        i += 1;
    }
    out
}

/// Summary counts, statuses, keys and the extension's facts from the trees (volume claims are
/// left as they are).
pub fn fill_summary(c: &mut Certificate) {
    let mut parts: Vec<(&str, &Partition)> = vec![
        ("c1", &c.conditions.c1.partition),
        ("c2", &c.conditions.c2),
        ("c3", &c.conditions.c3),
        ("c4", &c.conditions.c4),
    ];
    if let Some(p5) = &c.conditions.c5 {
        parts.push(("c5", p5));
    }
    let mut conditions = BTreeMap::new();
    for (key, p) in parts {
        let mut s = cs(0, 0);
        for l in walk(p) {
            match l.leaf.t {
                LeafKind::Proved | LeafKind::Local | LeafKind::InD | LeafKind::Reach => {
                    s.proved += 1
                }
                LeafKind::Excluded | LeafKind::None => s.excluded += 1,
                LeafKind::Unknown => s.unknown += 1,
                LeafKind::Refuted => s.refuted += 1,
            }
        }
        s.status = if s.refuted > 0 {
            "refuted"
        } else if s.unknown > 0 {
            "partial"
        } else {
            "proved"
        }
        .into();
        conditions.insert(key.to_string(), s);
    }
    c.summary.conditions = conditions;
    c.summary.omega1 = c.theorem.omega1;
    c.summary.omega2 = c.theorem.omega2;
    c.summary.c1 = c.theorem.c1;
    c.summary.c2 = c.theorem.c2;
    let layers = c
        .conditions
        .c5
        .as_ref()
        .map(|p| {
            walk(p)
                .iter()
                .filter(|l| l.leaf.t == LeafKind::Reach)
                .map(|l| l.leaf.k.unwrap_or(0))
                .max()
                .unwrap_or(0)
        })
        .unwrap_or(0);
    c.theorem.extension_layers = layers;
    c.summary.extension = c.conditions.c5.as_ref().map(|p| {
        let mut per = vec![0u64; layers as usize];
        for l in walk(p) {
            if let (LeafKind::Reach, Some(k)) = (l.leaf.t, l.leaf.k) {
                if k >= 1 && k <= layers {
                    per[k as usize - 1] += 1;
                }
            }
        }
        ExtensionSummary {
            layers,
            reach_per_layer: per,
            reach_volume_fraction: 0.0,
            stop: "test".into(),
        }
    });
}

/// The first failure of a report names a leaf of condition `cond` ("C1" … "C5"): its index.
pub fn failing_leaf(failure: &str, cond: &str) -> Option<usize> {
    let rest = failure.strip_prefix(&format!("condition {cond}, leaf "))?;
    let end = rest.find(' ')?;
    rest[..end].parse().ok()
}

/// The verified volume bounds the checker states in its summary fact: (vol(D), vol(D⁺)).
pub fn volume_bounds(facts: &[String]) -> Option<(f64, f64)> {
    let f = facts.iter().find(|f| f.starts_with("summary: "))?;
    let a = f.split("omega_volume_fraction ").nth(1)?;
    let d: f64 = a.split(" ≤ ").nth(1)?.split(',').next()?.parse().ok()?;
    let b = f.split("certified_volume_fraction ").nth(1)?;
    let dp: f64 = b.split(" ≤ ").nth(1)?.trim().parse().ok()?;
    Some((d, dp))
}
