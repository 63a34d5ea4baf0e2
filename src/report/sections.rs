//! The report's text sections about the certificate: the theorem (worded with D⁺ and the step
//! bound including the extension's layers; as a domain of attraction for a system without
//! inputs; naming the centre box when the equilibrium is proved by Krawczyk), the conditions,
//! the volumes and the unproved regions. Guarantees: every number called certified or proved is
//! the certificate's own (the checker verifies it); tree statistics are recomputed from the
//! certificate's partitions and labelled as such; estimates are labelled as estimates.

use super::render::{boxs, mat, num, pct, vecs, vol, Block};
use super::Evidence;
use crate::controller::Controller;
use crate::partition::Cert as Certificate;
use crate::partition::PartitionIndex;
use crate::schema::{FixedPoint, Leaf, LeafKind};

pub(super) fn unproved(l: &Leaf) -> bool {
    l.t == LeafKind::Unknown || l.t == LeafKind::Refuted
}

/// Volume by leaf kind of a partition, as fractions of its region.
fn kind_volumes(idx: &PartitionIndex) -> Vec<(String, usize, f64)> {
    let total = vol(&idx.region);
    let mut acc: Vec<(String, usize, f64)> = Vec::new();
    idx.for_each_leaf(|_, l, b| {
        let v = vol(b) / total;
        match acc.iter_mut().find(|(k, _, _)| k == l.t.name()) {
            Some(e) => {
                e.1 += 1;
                e.2 += v;
            }
            None => acc.push((l.t.name().to_string(), 1, v)),
        }
    });
    acc.sort_by(|a, b| a.0.cmp(&b.0));
    acc
}

/// How the report names the equilibrium `x̂` and its box: (short phrase, sentence).
fn centre_words(cert: &Certificate) -> (String, String) {
    let th = &cert.theorem;
    match &th.fixed_point {
        FixedPoint::Exact => (
            format!("x̂ = x* = {}", vecs(&th.x_eq)),
            "The equilibrium is exact: f(x*, u*) = x* holds in interval arithmetic, so x̂ = x*."
                .into(),
        ),
        FixedPoint::Krawczyk { .. } => {
            let width = th
                .centre
                .iter()
                .map(|[lo, hi]| hi - lo)
                .fold(0.0f64, f64::max);
            let b = format!("B̂ = {} (width {})", boxs(&th.centre), num(width));
            (
                format!("the unique equilibrium x̂ of the closed loop in {b}"),
                format!(
                    "The nominal equilibrium x* = {} is not a fixed point in floating point; the Krawczyk test proves that the local closed loop g(x) = f(x, u* + K(x−x*)) has exactly one fixed point x̂ in {b}, and ν is centred at x̂ (every enclosure holds for every centre in B̂).",
                    vecs(&th.x_eq)
                ),
            )
        }
    }
}

/// "The theorem": the system, the claim and the table of its numbers.
pub(super) fn theorem(b: &mut Vec<Block>, cert: &Certificate, ctrl: &Controller) {
    let th = &cert.theorem;
    let sm = &cert.summary;
    let spec = &ctrl.system.spec;
    let auto = ctrl.m == 0;
    let ext = ctrl.has_extension();
    let s4 = ((th.omega2 - th.omega1) / th.delta_omega).ceil().max(0.0);
    let s2 = ((th.c2 - th.c1) / th.delta_nu).ceil().max(0.0);
    let bound_steps = ctrl.extension_steps as f64 + s4 + s2;
    // With held witnesses the extension's steps are the longest hold per layer, summed.
    let (ext_name, held) = if ctrl.extension_steps > th.extension_layers {
        (
            "Σ_k (longest hold of layer k)",
            " (each witness held for its leaf's s steps)",
        )
    } else {
        ("extension_layers", "")
    };
    let (xhat, centre_sentence) = centre_words(cert);
    b.push(Block::H(2, "The theorem".into()));
    if auto {
        b.push(Block::P(format!(
            "System `{}`: x+ = f(x) with states ({}) and **no inputs**, f = ({}), states in X = {}. Its domain of stabilization is its domain of attraction.",
            spec.name,
            spec.states.join(", "),
            spec.dynamics.join("; "),
            boxs(&spec.domain)
        )));
    } else {
        let ubox = spec
            .input_box
            .iter()
            .map(|[a, c]| format!("[{}, {}]", num(*a), num(*c)))
            .collect::<Vec<_>>()
            .join(" × ");
        b.push(Block::P(format!(
            "System `{}`: x+ = f(x, u) with states ({}) and inputs ({}), f = ({}), inputs in U = {}, states in X = {}.",
            spec.name,
            spec.states.join(", "),
            spec.inputs.join(", "),
            spec.dynamics.join("; "),
            ubox,
            boxs(&spec.domain)
        )));
    }
    let set = if ext {
        "D⁺ = D ∪ (the C5 reach leaves), D = {x ∈ X : ω(x) ≤ ω2} ∪ E_c2"
    } else {
        "D = {x ∈ X : ω(x) ≤ ω2} ∪ E_c2"
    };
    let defs = "where ω is the certificate's neural network evaluated at (x, x) and E_c = {x : (x−x̂)ᵀP(x−x̂) ≤ c}";
    let bound = if ext {
        format!(
            "{ext_name} + ⌈(ω2−ω1)/δω⌉ + ⌈(c2−c1)/δν⌉ = {} + {} + {} = {}",
            ctrl.extension_steps,
            num(s4),
            num(s2),
            num(bound_steps)
        )
    } else {
        format!("⌈(ω2−ω1)/δω⌉ + ⌈(c2−c1)/δν⌉ = {}", num(bound_steps))
    };
    let cover = if ext {
        format!(
            "D⁺ covers at least **{}** of X and D alone at least **{}** (sound lower bounds stated by the certificate and verified by the checker).",
            pct(sm.certified_volume_fraction),
            pct(sm.omega_volume_fraction)
        )
    } else {
        format!(
            "D covers at least **{}** of X (sound lower bound from the proved C4 leaves marked `d`, or E_c2 and those outside it).",
            pct(sm.certified_volume_fraction)
        )
    };
    let claim = if auto {
        let first = if ext {
            format!("a state in a C5 reach leaf outside D is mapped{held} into D or into a leaf of a lower layer, so it is in D within at most {} steps; in D, ", ctrl.extension_steps)
        } else {
            "in D, ".into()
        };
        format!(
            "**Claim (domain of attraction).** Every state of {set}, {defs}, converges to {xhat} under x+ = f(x), staying in X: {first}ω decreases by at least δω per step while ω1 ≤ ω ≤ ω2 outside E_c2 (C4), ν decreases by at least δν per step while c1 ≤ ν ≤ c2 (C2), and ν contracts by the factor 1−κ = {} per step inside E_c1 (C1). It enters E_c1 within at most {bound} steps. {} is an inner estimate of the domain of attraction of x̂. {cover}",
            num(1.0 - th.kappa),
            if ext { "D⁺" } else { "D" },
        )
    } else {
        let first = if ext {
            format!("in a C5 reach leaf outside D, the witness input of the leaf of lowest layer containing x{held}, for at most {ext_name} = {} steps until the state is in D; then ", ctrl.extension_steps)
        } else {
            String::new()
        };
        format!(
            "**Claim.** Every initial state in {set}, {defs}, is steered to {xhat} by the switching controller — {first}u = u* + K(x−x*) while ν(x) ≤ c1, the witness input of the C2 leaf containing x while c1 < ν(x) ≤ c2, and the witness input of the C4 leaf containing x otherwise — with every input in U and every state in X. It enters E_c1 within at most {bound} steps, after which ν decreases by the factor 1−κ = {} per step. {cover}",
            num(1.0 - th.kappa)
        )
    };
    b.push(Block::P(claim));
    b.push(Block::P(centre_sentence));
    let mut rows = Vec::new();
    if auto {
        rows.push(vec![
            "x*".into(),
            vecs(&th.x_eq),
            "nominal equilibrium, f(x*) = x*".into(),
        ]);
    } else {
        rows.push(vec![
            "x*, u*".into(),
            format!("{}, {}", vecs(&th.x_eq), vecs(&th.u_eq)),
            "nominal equilibrium, f(x*, u*) = x*".into(),
        ]);
    }
    rows.push(vec![
        "B̂".into(),
        boxs(&th.centre),
        match th.fixed_point {
            FixedPoint::Exact => "centre box: the point x̂ = x* (exact)".into(),
            FixedPoint::Krawczyk { .. } => {
                "centre box: holds the unique equilibrium x̂ (Krawczyk)".into()
            }
        },
    ]);
    rows.push(vec!["P".into(), mat(&th.p), "ν(x) = (x−x̂)ᵀP(x−x̂)".into()]);
    if !auto {
        rows.push(vec![
            "K".into(),
            mat(&th.k),
            "local linear feedback u = u* + K(x−x*)".into(),
        ]);
    }
    let (c1m, c2m, c4m) = if auto {
        (
            "C1: ν contracts on E_c1",
            "C2: ν decreases on E_c2 \\ E_c1",
            "C4: ω decreases on ω1 ≤ ω ≤ ω2",
        )
    } else {
        (
            "C1: linear feedback contracts ν on E_c1",
            "C2: a witness decreases ν on E_c2 \\ E_c1",
            "C4: a witness decreases ω on ω1 ≤ ω ≤ ω2",
        )
    };
    rows.extend([
        vec!["c1".into(), num(th.c1), c1m.into()],
        vec!["κ".into(), num(th.kappa), "C1 contraction margin".into()],
        vec!["c2".into(), num(th.c2), c2m.into()],
        vec!["δν".into(), num(th.delta_nu), "C2 decrease per step".into()],
        vec![
            "ω1".into(),
            num(th.omega1),
            "C3: ω ≤ ω1 implies ν ≤ c2".into(),
        ],
        vec!["ω2".into(), num(th.omega2), c4m.into()],
        vec![
            "δω".into(),
            num(th.delta_omega),
            "C4 decrease per step".into(),
        ],
    ]);
    if cert.conditions.c5.is_some() {
        rows.push(vec![
            "extension_layers".into(),
            th.extension_layers.to_string(),
            if held.is_empty() {
                "C5: layers of reach leaves; D⁺ reaches D within this many steps".into()
            } else {
                format!(
                    "C5: layers of reach leaves; with the holds D⁺ reaches D within {} steps",
                    ctrl.extension_steps
                )
            },
        ]);
    }
    b.push(Block::Table(
        vec!["quantity".into(), "value".into(), "meaning".into()],
        rows,
    ));
}

/// The partitions by condition name (`"c1"` … `"c5"`).
pub(super) type Indices = Vec<(&'static str, PartitionIndex)>;

/// "Conditions": leaf counts per condition as stated, and the volume shares by kind. Returns the
/// indices of the partitions (C1–C4, then C5 if present) for the unproved-regions section.
pub(super) fn conditions(
    b: &mut Vec<Block>,
    cert: &Certificate,
    ctrl: &Controller,
    cert_name: &str,
) -> Result<(Indices, Vec<Vec<String>>), crate::error::InputError> {
    let sm = &cert.summary;
    b.push(Block::H(2, "Conditions".into()));
    let auto = ctrl.m == 0;
    let mut parts = vec![
        (
            "c1",
            &cert.conditions.c1.partition,
            if auto {
                "contraction of ν on E_c1"
            } else {
                "linear feedback on E_c1"
            },
        ),
        ("c2", &cert.conditions.c2, "ellipsoid annulus c1 ≤ ν ≤ c2"),
        ("c3", &cert.conditions.c3, "inclusion {ω ≤ ω1} ⊆ E_c2"),
        (
            "c4",
            &cert.conditions.c4,
            "value-function annulus ω1 ≤ ω ≤ ω2",
        ),
    ];
    if let Some(p) = &cert.conditions.c5 {
        parts.push((
            "c5",
            p,
            "extension: reach leaves map into D or a lower layer",
        ));
    }
    let mut rows = Vec::new();
    let mut vrows = Vec::new();
    let mut indices = Vec::new();
    for (name, p, what) in parts {
        let idx = PartitionIndex::new(p, ctrl.n, cert_name, &format!("conditions.{name}"))?;
        let s = sm.conditions.get(name);
        rows.push(vec![
            name.to_uppercase(),
            what.into(),
            s.map(|s| s.status.clone()).unwrap_or_else(|| "?".into()),
            s.map(|s| s.proved.to_string()).unwrap_or_default(),
            s.map(|s| s.excluded.to_string()).unwrap_or_default(),
            s.map(|s| s.unknown.to_string()).unwrap_or_default(),
            s.map(|s| s.refuted.to_string()).unwrap_or_default(),
            s.map(|s| num(s.target_level)).unwrap_or_default(),
            s.map(|s| num(s.certified_level)).unwrap_or_default(),
        ]);
        let kv = kind_volumes(&idx);
        let g = |k: &str| kv.iter().find(|e| e.0 == k).map(|e| e.2).unwrap_or(0.0);
        vrows.push(vec![
            name.to_uppercase(),
            boxs(&p.region),
            pct(g("proved") + g("local") + g("in_d") + g("reach")),
            pct(g("excluded") + g("none")),
            pct(g("unknown")),
            pct(g("refuted")),
        ]);
        indices.push((name, idx));
    }
    b.push(Block::Table(
        [
            "condition",
            "statement",
            "status",
            "proved",
            "excluded",
            "unknown",
            "refuted",
            "target level",
            "certified level",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    ));
    let method = match cert.conditions.c1.local_method {
        crate::schema::LocalMethod::Margin => "an LMI with margin",
        crate::schema::LocalMethod::Vertices => "vertex LMIs",
        crate::schema::LocalMethod::Scaled => "an LMI with a margin scaled to ν",
    };
    b.push(Block::P(format!(
        "C1 proves the contraction ν(f) ≤ (1−κ)ν on the local box x* ± {} from an interval {}Jacobian ({method}), and on the rest of E_c1 by boxes.",
        vecs(&cert.conditions.c1.local_radius),
        if auto { "" } else { "closed-loop " }
    )));
    b.push(Block::P(format!(
        "Leaf counts as the certificate states them (`proved` includes C1's `local` leaves{}). Excluded leaves lie outside the condition's level band; unknown and refuted leaves are admissible only because they are excluded at the certified (shrunk) levels.",
        if cert.conditions.c5.is_some() {
            "; for C5, `proved` counts in_d and reach leaves and `excluded` the none leaves"
        } else {
            ""
        }
    )));
    Ok((indices, vrows))
}

/// "Volumes": shares by leaf kind and the fractions of vol(X).
pub(super) fn volumes(
    b: &mut Vec<Block>,
    cert: &Certificate,
    ctrl: &Controller,
    ev: &Evidence,
    vrows: Vec<Vec<String>>,
) {
    let sm = &cert.summary;
    let ext = ctrl.has_extension();
    b.push(Block::H(2, "Volumes".into()));
    b.push(Block::P(
        "Share of each condition's region by leaf kind:".into(),
    ));
    b.push(Block::Table(
        [
            "condition",
            "region",
            "proved",
            "excluded",
            "unknown",
            "refuted",
        ]
        .map(String::from)
        .to_vec(),
        vrows,
    ));
    let mut vol_rows = Vec::new();
    if ext {
        vol_rows.push(vec![
            "certified D⁺ = D ∪ C5 reach leaves".into(),
            pct(sm.certified_volume_fraction),
            "**proved** lower bound".into(),
        ]);
        vol_rows.push(vec![
            "certified D (C4 leaves proved inside ω ≤ ω2, or E_c2 and those outside it)".into(),
            pct(sm.omega_volume_fraction),
            "**proved** lower bound".into(),
        ]);
    } else {
        vol_rows.push(vec![
            "certified D (C4 leaves proved inside ω ≤ ω2)".into(),
            pct(sm.certified_volume_fraction),
            "**proved** lower bound".into(),
        ]);
    }
    vol_rows.push(vec![
        if ext {
            "D⁺, Monte Carlo".into()
        } else {
            "{ω ≤ ω2} ∪ E_c2, Monte Carlo".into()
        },
        pct(sm.estimated_volume_fraction),
        "estimate (certifier)".into(),
    ]);
    vol_rows.push(vec![
        "ellipsoid E_c2".into(),
        pct(sm.ellipsoid_volume_fraction),
        "analytic".into(),
    ]);
    let what = if ctrl.m == 0 { "DOA" } else { "DOS" };
    if let (Some(e), Some(c)) = (&ev.reference, ev.covered) {
        vol_rows.push(vec![
            format!(
                "reference {what} estimate ({} grid, {} seed cells)",
                e.cells
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join("×"),
                e.seed_cells
            ),
            pct(e.volume_fraction),
            "**non-formal** estimate".into(),
        ]);
        vol_rows.push(vec![
            format!("share of the reference estimate inside {}", ctrl.set_name()),
            pct(c),
            "f64 evaluation at cell centres".into(),
        ]);
    }
    if let Some(r) = &ev.sampled {
        vol_rows.push(vec![
            format!(
                "reference {what} estimate (sampled: {} states of X, {} reached E_c1{})",
                r.samples,
                r.reached,
                if r.cut { ", cut by its time limit" } else { "" }
            ),
            format!(
                "{} (95 %: {}–{})",
                pct(r.volume_fraction),
                pct(r.ci95[0]),
                pct(r.ci95[1])
            ),
            "**non-formal** estimate".into(),
        ]);
        vol_rows.push(vec![
            format!("share of the sampled reference inside {}", ctrl.set_name()),
            format!(
                "{} (95 %: {}–{})",
                pct(r.covered),
                pct(r.covered_ci95[0]),
                pct(r.covered_ci95[1])
            ),
            "f64 evaluation at the sampled states".into(),
        ]);
    }
    b.push(Block::P("Fractions of vol(X):".into()));
    b.push(Block::Table(
        vec!["set".into(), "fraction".into(), "kind".into()],
        vol_rows,
    ));
    if let Some(r) = &ev.sampled {
        b.push(Block::P(format!(
            "The sampled reference is a simulation, not a proof: a state of X counts when the saturated feedback clamp_U(u* + K(x−x*)) ({} states) or else the greedy rule on ω over a grid of U ({} states) brings it into E_c1 within the steps while staying in X; a better controller may reach more, so it is a lower estimate of the {}, with a 95 % Wilson interval ({:.1} s).",
            r.by_feedback,
            r.by_greedy,
            if ctrl.m == 0 { "domain of attraction" } else { "domain of stabilization" },
            r.seconds
        )));
    }
    if let Some(e) = &ev.reference {
        let how = if ctrl.m == 0 {
            "the image of its centre"
        } else {
            "the image of its centre under some input of a grid of U (sized from the interval hull of f(x, U))"
        };
        let domain = if ctrl.m == 0 {
            "domain of attraction"
        } else {
            "domain of stabilization"
        };
        b.push(Block::P(format!(
            "The reference estimate is a grid dynamic program, not a proof: a cell of X joins when {how} lands in a cell already in the set, starting from the cells in E_c1; deepest cell {} steps. It shows how much of the true {domain} the certified set covers.",
            e.max_depth
        )));
    }
}

/// "Unproved regions": unknown and refuted leaves per condition, and the certificate's
/// `unproved` list.
pub(super) fn unproved_regions(
    b: &mut Vec<Block>,
    cert: &Certificate,
    ctrl: &Controller,
    indices: &[(&str, PartitionIndex)],
) {
    let xvol = ctrl.system.domain_volume();
    b.push(Block::H(2, "Unproved regions".into()));
    let mut any_unproved = false;
    for (name, idx) in indices {
        let mut leaves: Vec<(Vec<[f64; 2]>, &Leaf)> = Vec::new();
        idx.for_each_leaf(|_, l, b| {
            if unproved(l) {
                leaves.push((b.to_vec(), l));
            }
        });
        if leaves.is_empty() {
            continue;
        }
        any_unproved = true;
        let total: f64 = leaves.iter().map(|(b, _)| vol(b)).sum();
        let mut hull: Vec<[f64; 2]> = leaves[0].0.clone();
        for (bx, _) in &leaves {
            for (h, v) in hull.iter_mut().zip(bx) {
                h[0] = h[0].min(v[0]);
                h[1] = h[1].max(v[1]);
            }
        }
        b.push(Block::H(
            3,
            format!("{}: {} leaves", name.to_uppercase(), leaves.len()),
        ));
        b.push(Block::P(format!(
            "Total volume {} of X, all within {}.",
            pct(total / xvol),
            boxs(&hull)
        )));
        let mut reasons: Vec<(String, usize, f64)> = Vec::new();
        for (bx, l) in &leaves {
            let why = format!(
                "{}: {}",
                l.t,
                l.why.clone().unwrap_or_else(|| "(no reason given)".into())
            );
            match reasons.iter_mut().find(|r| r.0 == why) {
                Some(r) => {
                    r.1 += 1;
                    r.2 += vol(bx);
                }
                None => reasons.push((why, 1, vol(bx))),
            }
        }
        reasons.sort_by(|a, c| c.2.total_cmp(&a.2).then(a.0.cmp(&c.0)));
        b.push(Block::Table(
            vec!["why".into(), "leaves".into(), "volume (of X)".into()],
            reasons
                .iter()
                .map(|(w, c, v)| vec![w.clone(), c.to_string(), pct(v / xvol)])
                .collect(),
        ));
        let mut largest = leaves.clone();
        largest.sort_by(|a, c| vol(&c.0).total_cmp(&vol(&a.0)));
        let shown = largest.len().min(20);
        b.push(Block::P(format!(
            "The {shown} largest (ν and ω at the centre in f64, to show where they sit relative to the levels):"
        )));
        b.push(Block::Table(
            [
                "box",
                "volume (of X)",
                "kind",
                "ν(centre)",
                "ω(centre)",
                "why",
                "counterexample x",
            ]
            .map(String::from)
            .to_vec(),
            largest[..shown]
                .iter()
                .map(|(bx, l)| {
                    let c: Vec<f64> = bx.iter().map(|[a, d]| 0.5 * (a + d)).collect();
                    vec![
                        boxs(bx),
                        pct(vol(bx) / xvol),
                        l.t.name().to_string(),
                        num(ctrl.nu(&c)),
                        num(ctrl.omega(&c)),
                        l.why.clone().unwrap_or_default(),
                        l.x.as_ref().map(|x| vecs(x)).unwrap_or_default(),
                    ]
                })
                .collect(),
        ));
    }
    if !cert.unproved.is_empty() {
        any_unproved = true;
        let ub = |r: &crate::schema::UnprovedRegion| -> Vec<[f64; 2]> {
            r.lo.iter().zip(&r.hi).map(|(a, c)| [*a, *c]).collect()
        };
        b.push(Block::H(
            3,
            format!(
                "Boxes the certifier gave up on: {} (listed in the certificate's `unproved`)",
                cert.unproved.len()
            ),
        ));
        let mut groups: Vec<(String, usize, f64, f64)> = Vec::new();
        for r in &cert.unproved {
            let key = format!("{} {}: {}", r.condition, r.kind, r.why);
            let v = vol(&ub(r));
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => {
                    g.1 += 1;
                    g.2 += v;
                    g.3 = g.3.min(r.forced_level);
                }
                None => groups.push((key, 1, v, r.forced_level)),
            }
        }
        groups.sort_by(|a, c| c.2.total_cmp(&a.2).then(a.0.cmp(&c.0)));
        b.push(Block::Table(
            [
                "condition, kind: why",
                "boxes",
                "volume (of X)",
                "lowest forced level",
            ]
            .map(String::from)
            .to_vec(),
            groups
                .iter()
                .map(|(k, c, v, f)| vec![k.clone(), c.to_string(), pct(v / xvol), num(*f)])
                .collect(),
        ));
        let mut largest: Vec<&crate::schema::UnprovedRegion> = cert.unproved.iter().collect();
        largest.sort_by(|a, c| vol(&ub(c)).total_cmp(&vol(&ub(a))));
        let shown = largest.len().min(20);
        b.push(Block::P(format!(
            "The {shown} largest; each lies outside the certified set at the final levels (the checker verifies this), and `forced level` is the bound that made the level shrink:"
        )));
        b.push(Block::Table(
            [
                "condition",
                "box",
                "volume (of X)",
                "kind",
                "forced level",
                "ω(centre)",
                "why",
            ]
            .map(String::from)
            .to_vec(),
            largest[..shown]
                .iter()
                .map(|r| {
                    let bx = ub(r);
                    let c: Vec<f64> = bx.iter().map(|[a, d]| 0.5 * (a + d)).collect();
                    vec![
                        r.condition.clone(),
                        boxs(&bx),
                        pct(vol(&bx) / xvol),
                        r.kind.name().to_string(),
                        num(r.forced_level),
                        if c.len() == ctrl.n {
                            num(ctrl.omega(&c))
                        } else {
                            "(wrong dimension)".into()
                        },
                        r.why.clone(),
                    ]
                })
                .collect(),
        ));
    }
    if !any_unproved {
        b.push(Block::P(
            "None: every leaf of every condition is proved or excluded.".into(),
        ));
    } else {
        b.push(Block::P(
            "These regions are not part of the certified set: the levels were shrunk until every unproved leaf is excluded, so they do not weaken the theorem, only the size of D.".into(),
        ));
    }
    if cert.conditions.c5.is_some() {
        b.push(Block::P(
            "The extension's `none` leaves are not unproved claims but boxes outside D⁺; its frontier is listed in the C5 section.".into(),
        ));
    }
}
