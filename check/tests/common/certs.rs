//! Small certificates exercising the version-2 features, each built once per test binary: the
//! vertex form of C1 (2-D, nonlinear), the ellipsoidal input bound at its edge (1-D), a Krawczyk
//! centre box (1-D, `x+ = 0.3x + 0.14 + 0.5u`, whose equilibrium is not a float), an autonomous
//! system with an extension (2-D), a C5 extension with inputs and several layers (2-D), and a
//! large C5 tree for timing.

use super::build::{finish, grid, grid_c5, grow, Part};
use super::{abs_net, cs, leaf, tiny_cert};
use dosverify_check::model_sha256;
use dosverify_check::schema::*;
use std::collections::BTreeMap;
use std::sync::OnceLock;

/// What a skeleton certificate needs.
pub struct Spec {
    pub states: Vec<&'static str>,
    pub inputs: Vec<&'static str>,
    pub dynamics: Vec<String>,
    pub input_box: Vec<[f64; 2]>,
    pub domain: Vec<[f64; 2]>,
    pub x_eq: Vec<f64>,
    pub u_eq: Vec<f64>,
    pub p: Vec<Vec<f64>>,
    pub k: Vec<Vec<f64>>,
    pub c1: f64,
    pub kappa: f64,
    pub c2: f64,
    pub delta_nu: f64,
    pub omega: (f64, f64, f64),
    pub network: MlpSpec,
    pub centre: Vec<[f64; 2]>,
    pub fixed_point: FixedPoint,
    pub local_radius: Vec<f64>,
    pub local_method: LocalMethod,
    pub c1_region: Vec<[f64; 2]>,
    pub c2_region: Vec<[f64; 2]>,
}

/// A certificate with single-leaf trees (to be grown) and an empty summary.
pub fn skeleton(s: Spec) -> Certificate {
    let system = SystemSpec {
        name: "test".into(),
        states: s.states.iter().map(|v| v.to_string()).collect(),
        inputs: s.inputs.iter().map(|v| v.to_string()).collect(),
        params: BTreeMap::new(),
        dynamics: s.dynamics,
        input_box: s.input_box,
        domain: s.domain.clone(),
        equilibrium: Some(EquilibriumSpec {
            x: s.x_eq.clone(),
            u: s.u_eq.clone(),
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
            design: "sdp".into(),
            p: s.p.clone(),
            k: s.k.clone(),
            c1: s.c1,
            kappa: s.kappa,
            c2: s.c2,
            delta_nu: s.delta_nu,
            c2_grid: None,
        },
        embedding: "hyper-interval".into(),
        network: s.network,
        policy: None,
        training: serde_json::json!({"note": "built by the tests"}),
    };
    let one = |region: Vec<[f64; 2]>, t: LeafKind| Partition {
        region,
        nodes: vec![Node::leaf(leaf(t))],
    };
    let (w1, w2, dw) = s.omega;
    let mut conditions = BTreeMap::new();
    for k in ["c1", "c2", "c3", "c4"] {
        conditions.insert(k.to_string(), cs(0, 0));
    }
    let mut c = Certificate {
        format: "dosverify-certificate".into(),
        schema_version: CERT_SCHEMA_VERSION,
        tool_version: "test".into(),
        model_sha256: String::new(),
        model,
        settings: serde_json::json!({}),
        theorem: Theorem {
            x_eq: s.x_eq,
            u_eq: s.u_eq,
            p: s.p,
            k: s.k,
            c1: s.c1,
            kappa: s.kappa,
            c2: s.c2,
            delta_nu: s.delta_nu,
            omega1: w1,
            omega2: w2,
            delta_omega: dw,
            centre: s.centre,
            fixed_point: s.fixed_point,
            extension_layers: 0,
        },
        conditions: Conditions {
            c1: C1Proof {
                local_radius: s.local_radius,
                local_method: s.local_method,
                partition: one(s.c1_region, LeafKind::Local),
            },
            c2: one(s.c2_region, LeafKind::Excluded),
            c2_matrix: None,
            c3: one(s.domain.clone(), LeafKind::Excluded),
            c4: one(s.domain, LeafKind::Excluded),
            c5: None,
        },
        summary: Summary {
            omega1: w1,
            omega2: w2,
            c1: 0.0,
            c2: 0.0,
            omega_volume_fraction: 0.0,
            certified_volume_fraction: 0.0,
            estimated_volume_fraction: 0.0,
            ellipsoid_volume_fraction: 0.0,
            conditions,
            extension: None,
        },
        unproved: vec![],
    };
    c.model_sha256 = model_sha256(&c.model);
    c
}

/// Witness candidates for a box: the linear feedback at its centre (clipped to U), `u*`, `0`;
/// without inputs, no witness.
pub fn witnesses(c: &Certificate, bx: &[[f64; 2]]) -> Vec<Option<Vec<f64>>> {
    let t = &c.theorem;
    let m = t.u_eq.len();
    if m == 0 {
        return vec![None];
    }
    let ub = &c.model.system.input_box;
    let mut out: Vec<Option<Vec<f64>>> = Vec::new();
    let fb: Vec<f64> = (0..m)
        .map(|j| {
            let mut v = t.u_eq[j];
            for (i, b) in bx.iter().enumerate() {
                v += t.k[j][i] * (0.5 * (b[0] + b[1]) - t.x_eq[i]);
            }
            v.clamp(ub[j][0], ub[j][1])
        })
        .collect();
    for u in [fb, t.u_eq.clone(), vec![0.0; m]] {
        if !out.contains(&Some(u.clone())) {
            out.push(Some(u));
        }
    }
    out
}

/// Grow C1–C4 with the standard candidates (C3, C4 only `excluded` and `proved`).
pub fn grow_all(c: &mut Certificate, max_leaves: usize) {
    let base = c.clone();
    let proved_w = |bx: &[[f64; 2]]| -> Vec<Leaf> {
        witnesses(&base, bx)
            .into_iter()
            .map(|u| {
                let mut l = leaf(LeafKind::Proved);
                l.u = u;
                l
            })
            .collect()
    };
    let c1 = |_: &[[f64; 2]]| {
        vec![
            leaf(LeafKind::Local),
            leaf(LeafKind::Excluded),
            leaf(LeafKind::Proved),
        ]
    };
    let c2 = |bx: &[[f64; 2]]| {
        let mut v = vec![leaf(LeafKind::Excluded)];
        v.extend(proved_w(bx));
        v
    };
    let c3 = |_: &[[f64; 2]]| vec![leaf(LeafKind::Excluded), leaf(LeafKind::Proved)];
    grow(c, Part::C1, &c1, max_leaves);
    grow(c, Part::C2, &c2, max_leaves);
    grow(c, Part::C3, &c3, max_leaves);
    grow(c, Part::C4, &c2, max_leaves);
}

/// Owned strings from literals.
pub fn sv(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn cached(cell: &'static OnceLock<Certificate>, make: fn() -> Certificate) -> Certificate {
    cell.get_or_init(make).clone()
}

/// Trivial C3/C4 (`ω1 = ω2 = −1` below `ω ≥ 0`): `D = E_c2`.
const NO_OMEGA: (f64, f64, f64) = (-1.0, -1.0, 0.1);

/// The vertex form: `x1+ = 0.5x1 + 0.1x2 + 0.05x1², x2+ = 0.4x2 + 0.2 sin(x1) + 0.5u`,
/// `K = [−0.2, 0]`; the Jacobian over L has two entries of nonzero width (4 vertices).
pub fn vertices_cert() -> Certificate {
    static C: OnceLock<Certificate> = OnceLock::new();
    cached(&C, || {
        let mut c = skeleton(Spec {
            states: vec!["x1", "x2"],
            inputs: vec!["u"],
            dynamics: sv(&[
                "0.5*x1 + 0.1*x2 + 0.05*x1^2",
                "0.4*x2 + 0.2*sin(x1) + 0.5*u",
            ]),
            input_box: vec![[-1.0, 1.0]],
            domain: vec![[-1.0, 1.0], [-1.0, 1.0]],
            x_eq: vec![0.0, 0.0],
            u_eq: vec![0.0],
            p: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            k: vec![vec![-0.2, 0.0]],
            c1: 0.2,
            kappa: 0.5,
            c2: 0.5,
            delta_nu: 0.02,
            omega: NO_OMEGA,
            network: abs_net(2, 0),
            centre: vec![[0.0, 0.0], [0.0, 0.0]],
            fixed_point: FixedPoint::Exact,
            local_radius: vec![0.5, 0.5],
            local_method: LocalMethod::Vertices,
            c1_region: vec![[-0.46, 0.46], [-0.46, 0.46]],
            c2_region: vec![[-0.75, 0.75], [-0.75, 0.75]],
        });
        grow_all(&mut c, 2000);
        finish(&mut c);
        c
    })
}

/// The tiny certificate with `K = −2`: `ρ = sqrt(c1·K²/P) = 1` exactly, so `u* + K(x − x*)`
/// reaches both ends of `U = [−1, 1]` on `E_c1` (the ellipsoidal input bound at its edge).
pub fn edge_cert() -> Certificate {
    let mut c = tiny_cert();
    c.theorem.k = vec![vec![-2.0]];
    c.model.baseline.k = vec![vec![-2.0]];
    c.model_sha256 = model_sha256(&c.model);
    c
}

/// A Krawczyk centre box: `x+ = 0.3x + 0.14 + 0.5u`, `x* = 0.2`, `u* = 0`, `K = −0.2`; the
/// closed loop's fixed point is not a float, so `f(x*, u*) = x*` fails in interval arithmetic.
pub fn krawczyk_cert() -> Certificate {
    static C: OnceLock<Certificate> = OnceLock::new();
    cached(&C, || {
        let mut c = skeleton(Spec {
            states: vec!["x"],
            inputs: vec!["u"],
            dynamics: sv(&["0.3*x + 0.14 + 0.5*u"]),
            input_box: vec![[-1.0, 1.0]],
            domain: vec![[-1.0, 1.0]],
            x_eq: vec![0.2],
            u_eq: vec![0.0],
            p: vec![vec![1.0]],
            k: vec![vec![-0.2]],
            c1: 0.2,
            kappa: 0.5,
            c2: 0.6,
            delta_nu: 0.05,
            omega: NO_OMEGA,
            network: abs_net(1, 0),
            centre: vec![[0.2 - 1e-14, 0.2 + 1e-14]],
            fixed_point: FixedPoint::Krawczyk {
                y: vec![vec![-1.25]],
            },
            local_radius: vec![0.5],
            local_method: LocalMethod::Margin,
            c1_region: vec![[-0.25, 0.65]],
            c2_region: vec![[-0.58, 0.98]],
        });
        grow_all(&mut c, 2000);
        finish(&mut c);
        c
    })
}

/// An autonomous system (domain of attraction): `x1+ = 0.6x1 + 0.2x2, x2+ = −0.2x1 + 0.6x2`,
/// no inputs, with a C5 extension on an 8×8 grid.
pub fn autonomous_cert() -> Certificate {
    static C: OnceLock<Certificate> = OnceLock::new();
    cached(&C, || {
        let mut c = skeleton(Spec {
            states: vec!["x1", "x2"],
            inputs: vec![],
            dynamics: sv(&["0.6*x1 + 0.2*x2", "-0.2*x1 + 0.6*x2"]),
            input_box: vec![],
            domain: vec![[-1.0, 1.0], [-1.0, 1.0]],
            x_eq: vec![0.0, 0.0],
            u_eq: vec![],
            p: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            k: vec![],
            c1: 0.2,
            kappa: 0.5,
            c2: 0.55,
            delta_nu: 0.02,
            omega: NO_OMEGA,
            network: abs_net(2, 0),
            centre: vec![[0.0, 0.0], [0.0, 0.0]],
            fixed_point: FixedPoint::Exact,
            local_radius: vec![0.5, 0.5],
            local_method: LocalMethod::Margin,
            c1_region: vec![[-0.46, 0.46], [-0.46, 0.46]],
            c2_region: vec![[-0.75, 0.75], [-0.75, 0.75]],
        });
        grow_all(&mut c, 2000);
        grid_c5(&mut c, 3, &|_| vec![None], 10);
        finish(&mut c);
        c
    })
}

fn c5_spec() -> Spec {
    Spec {
        states: vec!["x1", "x2"],
        inputs: vec!["u"],
        dynamics: sv(&["0.6*x1 + 0.5*u", "0.6*x2"]),
        input_box: vec![[-1.0, 1.0]],
        domain: vec![[-1.0, 1.0], [-1.0, 1.0]],
        x_eq: vec![0.0, 0.0],
        u_eq: vec![0.0],
        p: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
        k: vec![vec![-0.4, 0.0]],
        c1: 0.2,
        kappa: 0.5,
        c2: 0.55,
        delta_nu: 0.02,
        omega: NO_OMEGA,
        network: abs_net(2, 0),
        centre: vec![[0.0, 0.0], [0.0, 0.0]],
        fixed_point: FixedPoint::Exact,
        local_radius: vec![0.5, 0.5],
        local_method: LocalMethod::Margin,
        c1_region: vec![[-0.46, 0.46], [-0.46, 0.46]],
        c2_region: vec![[-0.75, 0.75], [-0.75, 0.75]],
    }
}

/// A C5 extension with inputs: `x1+ = 0.6x1 + 0.5u, x2+ = 0.6x2`, `D = E_c2`, an 8×8 grid of
/// `X` with `in_d` leaves and `reach` leaves of layers 1 and 2.
pub fn c5_cert() -> Certificate {
    static C: OnceLock<Certificate> = OnceLock::new();
    cached(&C, || {
        let mut c = skeleton(c5_spec());
        grow_all(&mut c, 2000);
        // Only u = 0: x1 then contracts by 0.6 only, which needs a second layer at the corners.
        grid_c5(&mut c, 3, &|_| vec![Some(vec![0.0])], 10);
        finish(&mut c);
        c
    })
}

/// The C5 system with a `2^depth × 2^depth` grid, layers assigned analytically (for timing):
/// witness `u = 0`, image `0.6·B`, inflated by 1e-9 before the layer look-up.
pub fn big_c5_cert(depth: usize) -> Certificate {
    let mut c = c5_cert();
    c.conditions.c5 = None;
    let side = 1usize << depth;
    let w = 2.0 / side as f64;
    let cell = |v: f64| (((v + 1.0) / w).floor().max(0.0) as usize).min(side - 1);
    // Layer per grid cell (0 = in_d, u32::MAX = none), computed from the centre outwards.
    let mut layer = vec![u32::MAX; side * side];
    let mut order: Vec<(usize, usize)> = (0..side)
        .flat_map(|i| (0..side).map(move |j| (i, j)))
        .collect();
    let lo = |i: usize| -1.0 + w * i as f64;
    let far = |i: usize| lo(i).abs().max((lo(i) + w).abs());
    order.sort_by(|a, b| {
        let ra = far(a.0).powi(2) + far(a.1).powi(2);
        let rb = far(b.0).powi(2) + far(b.1).powi(2);
        ra.partial_cmp(&rb).unwrap()
    });
    let c2 = c.theorem.c2 * (1.0 - 1e-9);
    for &(i, j) in &order {
        if far(i).powi(2) + far(j).powi(2) <= c2 {
            layer[i * side + j] = 0;
            continue;
        }
        let y = |i: usize| {
            let (a, b) = (0.6 * lo(i), 0.6 * (lo(i) + w));
            (a - 1e-9, b + 1e-9)
        };
        let (y1, y2) = (y(i), y(j));
        let mut k = 0u32;
        for a in cell(y1.0)..=cell(y1.1) {
            for b in cell(y2.0)..=cell(y2.1) {
                k = k.max(layer[a * side + b].saturating_add(1));
            }
        }
        layer[i * side + j] = k;
    }
    // The grid tree splits x1 first, so a leaf's preorder index walks cells in Morton order.
    let mut nodes = grid(2, depth, LeafKind::None);
    let leaves: Vec<usize> = nodes
        .iter()
        .enumerate()
        .filter(|(_, nd)| matches!(nd, Node::Leaf(_)))
        .map(|(i, _)| i)
        .collect();
    let p = Partition {
        region: c.model.system.domain.clone(),
        nodes: nodes.clone(),
    };
    let boxes: Vec<Vec<[f64; 2]>> = super::walk(&p).into_iter().map(|l| l.bx).collect();
    for (ni, bx) in leaves.iter().zip(&boxes) {
        let (i, j) = (
            cell(0.5 * (bx[0][0] + bx[0][1])),
            cell(0.5 * (bx[1][0] + bx[1][1])),
        );
        let k = layer[i * side + j];
        let mut l = leaf(LeafKind::None);
        if k == 0 {
            l.t = LeafKind::InD;
        } else if k != u32::MAX {
            l.t = LeafKind::Reach;
            l.k = Some(k);
            l.u = Some(vec![0.0]);
        }
        nodes[*ni] = Node::leaf(l);
    }
    c.conditions.c5 = Some(Partition {
        region: c.model.system.domain.clone(),
        nodes,
    });
    finish(&mut c);
    c
}
