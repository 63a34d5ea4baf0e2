//! A tiny hand-built certificate (1-D linear system, 2-neuron network ω(x) = |x|) that the
//! checker must accept; the tampering tests start from it.
#![allow(dead_code)]
#![allow(clippy::needless_range_loop)]

use dosverify_check::model_sha256;
use dosverify_check::schema::*;
use std::collections::BTreeMap;

fn leaf(t: &str) -> Node {
    Node::Leaf(Leaf {
        t: t.into(),
        u: None,
        d: None,
        m: None,
        why: None,
        x: None,
    })
}
fn s() -> Node {
    Node::Split(0)
}
fn e() -> Node {
    leaf("excluded")
}
fn ed() -> Node {
    let mut n = e();
    if let Node::Leaf(l) = &mut n {
        l.d = Some(true);
    }
    n
}
fn loc() -> Node {
    leaf("local")
}
fn p() -> Node {
    leaf("proved")
}
fn pu(u: f64, d: bool) -> Node {
    Node::Leaf(Leaf {
        t: "proved".into(),
        u: Some(vec![u]),
        d: d.then_some(true),
        m: Some("mean_value".into()),
        why: None,
        x: None,
    })
}

fn cs(proved: u64, excluded: u64) -> ConditionSummary {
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
        network: MlpSpec {
            layers: vec![
                LayerSpec {
                    weights: vec![vec![0.5, 0.5], vec![-0.5, -0.5]],
                    biases: vec![0.0, 0.0],
                },
                LayerSpec {
                    weights: vec![vec![1.0, 1.0]],
                    biases: vec![0.0],
                },
            ],
        },
        training: serde_json::json!({"note": "hand-built"}),
    };
    let c1 = C1Proof {
        local_radius: vec![0.45],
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
    };
    let summary = Summary {
        omega1: 0.85,
        omega2: 0.95,
        c1: 0.25,
        c2: 0.81,
        certified_volume_fraction: 0.9375,
        estimated_volume_fraction: 0.95,
        ellipsoid_volume_fraction: 0.9,
        conditions,
    };
    let mut cert = Certificate {
        format: "dosverify-certificate".into(),
        schema_version: CERT_SCHEMA_VERSION,
        tool_version: "test".into(),
        model_sha256: String::new(),
        model,
        settings: serde_json::json!({}),
        theorem,
        conditions: Conditions { c1, c2, c3, c4 },
        summary,
        unproved: vec![],
    };
    cert.model_sha256 = model_sha256(&cert.model);
    cert
}
