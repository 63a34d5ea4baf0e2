//! Synthetic certificates for the `use_*` tests and `examples/bench_use.rs`: the paper's 2-D
//! system with `P = I`, a hand-made network `ω(x) = |x1| + |x2|` (a diamond level set) and uniform
//! partitions. They are structurally valid but NOT meant to pass the checker: witnesses are the
//! clipped linear feedback at the leaf centre, never proved.
#![allow(dead_code)]

use dosverify::schema::*;
use serde_json::json;
use std::collections::BTreeMap;

pub const C1: f64 = 0.004;
pub const C2: f64 = 0.04;
pub const OMEGA1: f64 = 0.2;
pub const OMEGA2: f64 = 0.8;
pub const K: [f64; 2] = [-4.0, -6.0];

pub fn paper_2d_spec() -> SystemSpec {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper_2d.json"
    ))
    .expect("examples/paper_2d.json");
    serde_json::from_str(&text).expect("paper_2d.json parses")
}

/// `ω(l, u) = A·|s1| + B·|s2|` with `s1, s2` the averages of `(l+u)/2` along `(1, 1)` and
/// `(1, −1)`, so `ω(x) = A|x1 + x2| + B|x1 − x2|`: a rhombus along the paper system's DOS band.
pub const WA: f64 = 2.0;
pub const WB: f64 = 0.6;

pub fn diamond_network() -> MlpSpec {
    let h = |a: f64, b: f64| vec![0.5 * a, 0.5 * b, 0.5 * a, 0.5 * b];
    MlpSpec {
        layers: vec![
            LayerSpec {
                weights: vec![h(1.0, 1.0), h(-1.0, -1.0), h(1.0, -1.0), h(-1.0, 1.0)],
                biases: vec![0.0; 4],
            },
            LayerSpec {
                weights: vec![vec![WA, WA, WB, WB]],
                biases: vec![0.0],
            },
        ],
    }
}

/// `ω` of the synthetic network at a point.
pub fn omega_of(x: &[f64]) -> f64 {
    WA * (x[0] + x[1]).abs() + WB * (x[0] - x[1]).abs()
}

/// A uniform bisection tree of `depth` levels (dimensions cycled), leaves from `leaf(box)`.
pub fn uniform(
    region: Vec<[f64; 2]>,
    depth: usize,
    leaf: &dyn Fn(&[[f64; 2]]) -> Leaf,
) -> Partition {
    fn rec(
        b: &mut Vec<[f64; 2]>,
        level: usize,
        depth: usize,
        leaf: &dyn Fn(&[[f64; 2]]) -> Leaf,
        out: &mut Vec<Node>,
    ) {
        if level == depth {
            out.push(Node::leaf(leaf(b)));
            return;
        }
        let d = level % b.len();
        let [lo, hi] = b[d];
        let mid = 0.5 * (lo + hi);
        out.push(Node::Split(d));
        b[d] = [lo, mid];
        rec(b, level + 1, depth, leaf, out);
        b[d] = [mid, hi];
        rec(b, level + 1, depth, leaf, out);
        b[d] = [lo, hi];
    }
    let mut nodes = Vec::new();
    let mut b = region.clone();
    rec(&mut b, 0, depth, leaf, &mut nodes);
    Partition { region, nodes }
}

pub fn leaf(t: &str) -> Leaf {
    Leaf::bare(kind(t))
}

/// The leaf kind of its file name (`"proved"`, `"in_d"`, …).
pub fn kind(t: &str) -> LeafKind {
    serde_json::from_value(json!(t)).expect("a leaf kind")
}

fn nu_range(b: &[[f64; 2]]) -> (f64, f64) {
    let mut lo = 0.0;
    let mut hi = 0.0;
    for [a, c] in b {
        let mn = if *a <= 0.0 && *c >= 0.0 {
            0.0
        } else {
            a.abs().min(c.abs())
        };
        let mx = a.abs().max(c.abs());
        lo += mn * mn;
        hi += mx * mx;
    }
    (lo, hi)
}

fn omega_range(b: &[[f64; 2]]) -> (f64, f64) {
    let r = |lo: f64, hi: f64| {
        if lo <= 0.0 && hi >= 0.0 {
            0.0
        } else {
            lo.abs().min(hi.abs())
        }
    };
    let (s_lo, s_hi) = (b[0][0] + b[1][0], b[0][1] + b[1][1]);
    let (d_lo, d_hi) = (b[0][0] - b[1][1], b[0][1] - b[1][0]);
    (
        WA * r(s_lo, s_hi) + WB * r(d_lo, d_hi),
        WA * s_lo.abs().max(s_hi.abs()) + WB * d_lo.abs().max(d_hi.abs()),
    )
}

pub fn linear_witness(b: &[[f64; 2]]) -> Vec<f64> {
    let c: Vec<f64> = b.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
    vec![(K[0] * c[0] + K[1] * c[1]).clamp(-0.5, 0.5)]
}

/// Whether the synthetic C4 tree marks the leaf with box `b` as unknown (a corner patch).
pub fn is_unknown_patch(b: &[[f64; 2]]) -> bool {
    b[0][0] >= 0.25 && b[1][1] <= -0.125 && b[1][0] >= -0.375
}

/// The synthetic certificate; `depth` levels of uniform bisection for C2 and C4.
pub fn synthetic_certificate(depth: usize) -> Certificate {
    let spec = paper_2d_spec();
    let x_region = spec.domain.clone();
    let p = vec![vec![1.0, 0.0], vec![0.0, 1.0]];
    let k = vec![K.to_vec()];
    let baseline = BaselineSpec {
        design: "lqr".into(),
        p: p.clone(),
        k: k.clone(),
        c1: C1,
        kappa: 0.01,
        c2: C2,
        delta_nu: 1e-4,
        c2_grid: None,
    };
    let model = ModelFile {
        format: "dosverify-model".into(),
        schema_version: MODEL_SCHEMA_VERSION,
        tool_version: "synthetic".into(),
        system: spec,
        alpha: AlphaSpec {
            kind: "nu".into(),
            scale: 1.0,
        },
        baseline,
        embedding: "hyper-interval".into(),
        network: diamond_network(),
        policy: None,
        training: json!({}),
    };
    let r2 = C2.sqrt() * 1.01;
    let c2 = uniform(vec![[-r2, r2], [-r2, r2]], depth, &|b| {
        let (lo, hi) = nu_range(b);
        if lo > C2 || hi < C1 {
            leaf("excluded")
        } else {
            Leaf {
                u: Some(linear_witness(b)),
                m: Some(Method::Ibp),
                ..leaf("proved")
            }
        }
    });
    let c4 = uniform(x_region.clone(), depth, &|b| {
        let (lo, hi) = omega_range(b);
        if lo > OMEGA2 || hi < OMEGA1 {
            leaf("excluded")
        } else if is_unknown_patch(b) {
            Leaf {
                why: Some("synthetic: bound too loose".into()),
                ..leaf("unknown")
            }
        } else {
            Leaf {
                u: Some(linear_witness(b)),
                d: Some(hi <= OMEGA2),
                m: Some(Method::Crown),
                ..leaf("proved")
            }
        }
    });
    let c1 = C1Proof {
        local_method: LocalMethod::Margin,
        local_radius: vec![0.1, 0.1],
        partition: Partition {
            region: vec![[-0.11, 0.11], [-0.11, 0.11]],
            nodes: vec![Node::leaf(leaf("local"))],
        },
    };
    let c3 = Partition {
        region: x_region.clone(),
        nodes: vec![Node::leaf(leaf("excluded"))],
    };
    let count = |p: &Partition| {
        let mut c = BTreeMap::<String, u64>::new();
        for nd in &p.nodes {
            if let Node::Leaf(l) = nd {
                *c.entry(l.t.name().to_string()).or_default() += 1;
            }
        }
        c
    };
    let mut conds = BTreeMap::new();
    for (name, p, target) in [
        ("c1", &c1.partition, C1),
        ("c2", &c2, C2),
        ("c3", &c3, OMEGA1),
        ("c4", &c4, OMEGA2),
    ] {
        let c = count(p);
        let g = |k: &str| c.get(k).copied().unwrap_or(0);
        conds.insert(
            name.to_string(),
            ConditionSummary {
                status: if g("refuted") > 0 {
                    "refuted"
                } else if g("unknown") > 0 {
                    "partial"
                } else {
                    "proved"
                }
                .into(),
                proved: g("proved") + g("local"),
                excluded: g("excluded"),
                unknown: g("unknown"),
                refuted: g("refuted"),
                target_level: target,
                certified_level: target,
            },
        );
    }
    // Sum of the areas of C4 leaves marked d, over vol(X) = 4.
    let mut cert_vol = 0.0;
    for (b, l) in leaf_boxes(&c4) {
        if l.d == Some(true) {
            cert_vol += (b[0][1] - b[0][0]) * (b[1][1] - b[1][0]);
        }
    }
    Certificate {
        format: "dosverify-certificate".into(),
        schema_version: CERT_SCHEMA_VERSION,
        tool_version: "synthetic".into(),
        model_sha256: "0".repeat(64),
        model,
        settings: json!({}),
        theorem: Theorem {
            x_eq: vec![0.0, 0.0],
            u_eq: vec![0.0],
            p,
            k,
            c1: C1,
            kappa: 0.01,
            c2: C2,
            delta_nu: 1e-4,
            omega1: OMEGA1,
            omega2: OMEGA2,
            delta_omega: 1e-3,
            centre: vec![[0.0, 0.0], [0.0, 0.0]],
            fixed_point: FixedPoint::Exact,
            extension_layers: 0,
        },
        conditions: Conditions {
            c1,
            c2,
            c2_matrix: None,
            c3,
            c4,
            c5: None,
        },
        summary: Summary {
            omega1: OMEGA1,
            omega2: OMEGA2,
            c1: C1,
            c2: C2,
            omega_volume_fraction: cert_vol / 4.0,
            certified_volume_fraction: cert_vol / 4.0,
            estimated_volume_fraction: 0.32,
            ellipsoid_volume_fraction: std::f64::consts::PI * C2 / 4.0,
            conditions: conds,
            extension: None,
        },
        unproved: vec![UnprovedRegion {
            condition: "C4".into(),
            lo: vec![-0.75, 0.5],
            hi: vec![-0.6875, 0.5625],
            kind: LeafKind::Unknown,
            why: "synthetic: split budget".into(),
            forced_level: 0.81,
        }],
    }
}

/// Leaves of a partition with their boxes (independent re-implementation for tests).
pub fn leaf_boxes(p: &Partition) -> Vec<(Vec<[f64; 2]>, Leaf)> {
    fn rec(
        nodes: &[Node],
        pos: &mut usize,
        b: &mut Vec<[f64; 2]>,
        out: &mut Vec<(Vec<[f64; 2]>, Leaf)>,
    ) {
        match &nodes[*pos] {
            Node::Leaf(l) => {
                *pos += 1;
                out.push((b.clone(), (**l).clone()));
            }
            Node::Split(d) => {
                let d = *d;
                *pos += 1;
                let [lo, hi] = b[d];
                let mid = 0.5 * (lo + hi);
                b[d] = [lo, mid];
                rec(nodes, pos, b, out);
                b[d] = [mid, hi];
                rec(nodes, pos, b, out);
                b[d] = [lo, hi];
            }
        }
    }
    let mut out = Vec::new();
    let mut b = p.region.clone();
    rec(&p.nodes, &mut 0, &mut b, &mut out);
    out
}

/// A 3-D synthetic certificate for the paper's 3-D system: `P = I`, `ω(x) = |x1|+|x2|+|x3|`,
/// uniform partitions of `depth` levels; witnesses are clipped linear feedback (not proved).
pub fn synthetic_certificate_3d(depth: usize) -> Certificate {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/paper_3d.json"
    ))
    .unwrap();
    let spec: SystemSpec = serde_json::from_str(&text).unwrap();
    let k3 = [-3.0, -6.0, -5.0];
    let (c1, c2, w1, w2): (f64, f64, f64, f64) = (0.004, 0.03, 0.25, 1.2);
    let mut cert = synthetic_certificate(2);
    let x_region = spec.domain.clone();
    cert.model.system = spec;
    let eye: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    cert.model.baseline.p = eye.clone();
    cert.model.baseline.k = vec![k3.to_vec()];
    for r in &mut cert.unproved {
        r.lo.push(-0.1);
        r.hi.push(0.1);
    }
    cert.model.network = MlpSpec {
        layers: vec![
            LayerSpec {
                weights: (0..6)
                    .map(|h| {
                        let mut w = vec![0.0; 6];
                        let s = if h % 2 == 0 { 0.5 } else { -0.5 };
                        w[h / 2] = s;
                        w[h / 2 + 3] = s;
                        w
                    })
                    .collect(),
                biases: vec![0.0; 6],
            },
            LayerSpec {
                weights: vec![vec![1.0; 6]],
                biases: vec![0.0],
            },
        ],
    };
    let wit = |b: &[[f64; 2]]| {
        let u: f64 = b
            .iter()
            .zip(&k3)
            .map(|([lo, hi], k)| k * 0.5 * (lo + hi))
            .sum();
        vec![u.clamp(-1.0, 1.0)]
    };
    let l1 = |b: &[[f64; 2]]| {
        let mut lo = 0.0;
        let mut hi = 0.0;
        for [a, c] in b {
            lo += if *a <= 0.0 && *c >= 0.0 {
                0.0
            } else {
                a.abs().min(c.abs())
            };
            hi += a.abs().max(c.abs());
        }
        (lo, hi)
    };
    let r2 = c2.sqrt() * 1.01;
    cert.conditions.c2 = uniform(vec![[-r2, r2]; 3], depth, &|b| {
        let (lo, hi) = nu_range(b);
        if lo > c2 || hi < c1 {
            leaf("excluded")
        } else {
            Leaf {
                u: Some(wit(b)),
                ..leaf("proved")
            }
        }
    });
    cert.conditions.c4 = uniform(x_region.clone(), depth, &|b| {
        let (lo, hi) = l1(b);
        if lo > w2 || hi < w1 {
            leaf("excluded")
        } else if b[0][0] >= 0.25 && b[1][0] >= 0.0 {
            Leaf {
                why: Some("synthetic: time limit".into()),
                ..leaf("unknown")
            }
        } else {
            Leaf {
                u: Some(wit(b)),
                d: Some(hi <= w2),
                ..leaf("proved")
            }
        }
    });
    cert.conditions.c1 = C1Proof {
        local_method: LocalMethod::Margin,
        local_radius: vec![0.06; 3],
        partition: Partition {
            region: vec![[-0.07, 0.07]; 3],
            nodes: vec![Node::leaf(leaf("local"))],
        },
    };
    cert.conditions.c3 = Partition {
        region: x_region,
        nodes: vec![Node::leaf(leaf("excluded"))],
    };
    let th = &mut cert.theorem;
    th.x_eq = vec![0.0; 3];
    th.centre = vec![[0.0, 0.0]; 3];
    th.p = eye;
    th.k = vec![k3.to_vec()];
    (th.c1, th.c2, th.omega1, th.omega2) = (c1, c2, w1, w2);
    let s = &mut cert.summary;
    (s.c1, s.c2, s.omega1, s.omega2) = (c1, c2, w1, w2);
    let mut v = 0.0;
    for (b, l) in leaf_boxes(&cert.conditions.c4) {
        if l.d == Some(true) {
            v += b.iter().map(|[lo, hi]| hi - lo).product::<f64>();
        }
    }
    cert.summary.certified_volume_fraction = v / 8.0;
    cert.summary.omega_volume_fraction = v / 8.0;
    cert
}

/// Add a C5 extension of at most `max_layers` layers to a synthetic certificate: a uniform tree
/// of `depth` levels over X (nested in the C4 tree when `depth` ≥ its depth). A leaf is `in_d`
/// when the controller's D holds on all of it (`ν ≤ c2` on the box, or the C4 leaf containing it
/// is proved and marked `d` or has `ω ≤ ω2` on the box); a leaf joins layer `k` when, for
/// one candidate input (a few constants of U and the clipped linear feedback; none without
/// inputs), the interval image of the whole box lies in X and meets only `in_d` leaves and
/// leaves of layers below `k` — the C5 rule with the tool's interval arithmetic, so every point
/// of a layer-`k` leaf is mapped into D or a lower layer (D as the controller sees it).
/// Everything else is `none`. Only for the 2-D synthetic systems (`ν = |x|²`, the diamond ω).
/// The theorem's
/// `extension_layers` and the summary are updated.
pub fn with_extension(mut cert: Certificate, depth: usize, max_layers: u32) -> Certificate {
    use dosverify::interval::Interval;
    use dosverify::partition::PartitionIndex;
    let sys = dosverify::system::System::from_spec_autonomous_ok(cert.model.system.clone(), "s")
        .expect("system");
    let m = sys.m;
    let region = cert.model.system.domain.clone();
    let c4 = PartitionIndex::of(&cert.conditions.c4).unwrap();
    let (c2, omega2) = (cert.theorem.c2, cert.theorem.omega2);
    let in_d = |b: &[[f64; 2]]| {
        let c: Vec<f64> = b.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
        nu_range(b).1 <= c2
            || c4.find(&c, |_| true).is_some_and(|(_, l, _)| {
                l.t == LeafKind::Proved && (l.d == Some(true) || omega_range(b).1 <= omega2)
            })
    };
    // Start with in_d / none, then grow layers on the same tree.
    let mut tree = uniform(region.clone(), depth, &|b| {
        if in_d(b) {
            leaf("in_d")
        } else {
            leaf("none")
        }
    });
    let candidates: Vec<Option<f64>> = if m == 0 {
        vec![None]
    } else {
        vec![
            Some(-0.5),
            Some(-0.25),
            Some(0.0),
            Some(0.25),
            Some(0.5),
            None, // the clipped linear feedback at the centre
        ]
    };
    let mut layers = 0;
    for k in 1..=max_layers {
        let idx = PartitionIndex::of(&tree).unwrap();
        let boxes = idx.leaves();
        let mut joined: Vec<(usize, Vec<f64>)> = Vec::new();
        for (i, (b, l)) in boxes.iter().enumerate() {
            if l.t != LeafKind::None {
                continue;
            }
            let xb: Vec<Interval> = b.iter().map(|[lo, hi]| Interval::new(*lo, *hi)).collect();
            for cand in &candidates {
                let u: Vec<f64> = match (m, cand) {
                    (0, _) => vec![],
                    (_, Some(v)) => vec![*v],
                    (_, None) => linear_witness(b),
                };
                let ui: Vec<Interval> = u.iter().map(|v| Interval::point(*v)).collect();
                let mut y = vec![Interval::point(0.0); sys.n];
                sys.step_interval(&xb, &ui, &mut y);
                let yb: Vec<[f64; 2]> = y.iter().map(|v| [v.lo, v.hi]).collect();
                let inside = yb
                    .iter()
                    .zip(&region)
                    .all(|(v, r)| r[0] <= v[0] && v[1] <= r[1]);
                let ok = inside
                    && idx.intersecting(&yb).iter().all(|(_, l2, _)| {
                        l2.t == LeafKind::InD
                            || (l2.t == LeafKind::Reach && l2.k.unwrap_or(u32::MAX) < k)
                    });
                if ok {
                    joined.push((i, u));
                    break;
                }
            }
        }
        if joined.is_empty() {
            break;
        }
        layers = k;
        // Leaves are numbered in preorder: rewrite the node list in place.
        let mut leaf_no = 0;
        let mut next = joined.into_iter().peekable();
        for node in tree.nodes.iter_mut() {
            if let Node::Leaf(l) = node {
                if next.peek().is_some_and(|(i, _)| *i == leaf_no) {
                    let (_, u) = next.next().unwrap();
                    *l = std::sync::Arc::new(Leaf {
                        k: Some(k),
                        u: if m == 0 { None } else { Some(u) },
                        ..leaf("reach")
                    });
                }
                leaf_no += 1;
            }
        }
    }
    let mut per_layer = vec![0u64; layers as usize];
    let (mut inside, mut reach_vol, mut none, mut proved) = (0.0, 0.0, 0u64, 0u64);
    for (b, l) in leaf_boxes(&tree) {
        let v: f64 = b.iter().map(|[lo, hi]| hi - lo).product();
        match l.t {
            LeafKind::Reach => {
                per_layer[l.k.unwrap() as usize - 1] += 1;
                reach_vol += v;
                proved += 1;
            }
            LeafKind::InD => {
                inside += v;
                proved += 1;
            }
            _ => none += 1,
        }
    }
    let xvol: f64 = region.iter().map(|[lo, hi]| hi - lo).product();
    cert.theorem.extension_layers = layers;
    cert.conditions.c5 = Some(tree);
    let s = &mut cert.summary;
    s.certified_volume_fraction = s.certified_volume_fraction.max((inside + reach_vol) / xvol);
    s.conditions.insert(
        "c5".into(),
        ConditionSummary {
            status: "proved".into(),
            proved,
            excluded: none,
            unknown: 0,
            refuted: 0,
            target_level: layers as f64,
            certified_level: layers as f64,
        },
    );
    s.extension = Some(ExtensionSummary {
        layers,
        reach_per_layer: per_layer,
        reach_volume_fraction: reach_vol / xvol,
        stop: if layers == max_layers {
            "layer limit".into()
        } else {
            "no frontier box joined".into()
        },
    });
    cert
}

/// The synthetic 2-D certificate (`depth` levels for C2/C4) with a two-layer C5 extension on a
/// tree of 12 levels (leaves of 1/64 × 1/32: a step of the paper system moves a state by up
/// to 0.1, so finer leaves are needed for images to leave their own box).
pub fn synthetic_certificate_c5(depth: usize) -> Certificate {
    with_extension(synthetic_certificate(depth), 12.max(depth), 2)
}

/// `autonomous_certificate` with a two-layer C5 extension on a tree of 14 levels.
pub fn autonomous_certificate_c5(depth: usize) -> Certificate {
    with_extension(autonomous_certificate(depth), 14.max(depth), 2)
}

/// The closed loop of the synthetic certificate as a system without inputs:
/// `x+ = f(x, clip(K x))`, `m = 0`, `U` empty, `u* = []`, `K` with no rows, and proved leaves
/// without witnesses.
pub fn autonomous_certificate(depth: usize) -> Certificate {
    let mut cert = synthetic_certificate(depth);
    let sys = &mut cert.model.system;
    sys.name = "paper-2d-closed-loop".into();
    sys.inputs = vec![];
    sys.input_box = vec![];
    sys.dynamics[1] = format!(
        "x2 + dt*(x1 + x1^3 + x2 + max(-0.5, min(0.5, {}*x1 + {}*x2)))",
        K[0], K[1]
    );
    sys.equilibrium = Some(EquilibriumSpec {
        x: vec![0.0, 0.0],
        u: vec![],
    });
    cert.model.baseline.k = vec![];
    cert.theorem.k = vec![];
    cert.theorem.u_eq = vec![];
    for p in [&mut cert.conditions.c2, &mut cert.conditions.c4] {
        for n in p.nodes.iter_mut() {
            if let Node::Leaf(l) = n {
                std::sync::Arc::make_mut(l).u = None;
            }
        }
    }
    cert
}

/// Add `(height / r) · relu(r − |x1 − p1| − |x2 − p2|)` (peak `height` at `p`, a dip when it is
/// negative) to a two-hidden-layer ω of a 2-D system: four first-layer neurons for the
/// absolute values, one second-layer neuron for the pyramid, one output weight.
pub fn with_pyramid(m: &ModelFile, p: [f64; 2], r: f64, height: f64) -> ModelFile {
    let mut m = m.clone();
    let layers = &mut m.network.layers;
    assert_eq!(layers.len(), 3, "expects two hidden layers");
    let (l1, rest) = layers.split_at_mut(1);
    let (l2, l3) = rest.split_at_mut(1);
    let (l1, l2, l3): (&mut LayerSpec, &mut LayerSpec, &mut LayerSpec) =
        (&mut l1[0], &mut l2[0], &mut l3[0]);
    let h1 = l1.biases.len();
    // relu(x1 − p1), relu(p1 − x1), relu(x2 − p2), relu(p2 − x2) on the lower-end inputs.
    for (j, s) in [(0usize, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)] {
        let mut w = vec![0.0; 4];
        w[j] = s;
        l1.weights.push(w);
        l1.biases.push(-s * p[j]);
    }
    for row in l2.weights.iter_mut() {
        row.extend_from_slice(&[0.0; 4]);
    }
    let mut w = vec![0.0; h1];
    w.extend_from_slice(&[-1.0; 4]);
    l2.weights.push(w);
    l2.biases.push(r);
    l3.weights[0].push(height / r);
    m
}
