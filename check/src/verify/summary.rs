//! Step 6, the summary: levels equal the theorem's, `summary.conditions` has exactly the keys
//! `c1..c4` (and `c5` with C5), per-condition leaf counts and statuses match the trees, the
//! claimed volume fractions do not exceed the verified lower bounds (SCHEMA.md "Summary"), and
//! `summary.extension.layers` (if given) equals `extension_layers`; then the theorem in words.
//! Guarantees: `omega_volume_fraction ≤ vol(D)/vol(X)` and
//! `certified_volume_fraction ≤ vol(D⁺)/vol(X)`; the returned text states what was proved.

use super::ctx::{Cond, Ctx};
use super::trees::{Tree, Trees};
use super::{fmt_box, fmt_vec};
use crate::interval::rnd::{add_down, add_up, div_down, div_up, sub_up};
use crate::interval::{volume_down, volume_up};
use crate::linalg;
use crate::schema::{Certificate, ConditionSummary, LeafKind, Node};
use std::collections::BTreeMap;

fn sreq(ok: bool, what: impl FnOnce() -> String) -> Result<(), String> {
    if ok {
        Ok(())
    } else {
        Err(format!("summary: {}", what()))
    }
}

/// (proved, excluded, unknown, refuted) of a tree, as the summary counts them.
fn counts(tree: &Tree) -> (u64, u64, u64, u64) {
    let mut c = (0, 0, 0, 0);
    for lb in tree.leaves() {
        match lb.leaf.t {
            LeafKind::Proved | LeafKind::Local | LeafKind::InD | LeafKind::Reach => c.0 += 1,
            LeafKind::Excluded | LeafKind::None => c.1 += 1,
            LeafKind::Unknown => c.2 += 1,
            LeafKind::Refuted => c.3 += 1,
        }
    }
    c
}

/// `Σ vol(B)` over the selected leaves, and over those of them with `ν_lo(B) > c2` (wholly outside
/// `E_c2`), both rounded down.
fn volumes(ctx: &Ctx, tree: &Tree, select: impl Fn(&crate::schema::Leaf) -> bool) -> (f64, f64) {
    let (mut all, mut out) = (0.0f64, 0.0f64);
    for lb in tree.leaves().filter(|lb| select(lb.leaf)) {
        let v = volume_down(lb.bx);
        all = add_down(all, v);
        if ctx.nu(lb.bx).lo > ctx.c2 {
            out = add_down(out, v);
        }
    }
    (all, out)
}

/// Step 6; returns the theorem in words.
pub(super) fn check(
    cert: &Certificate,
    ctx: &Ctx,
    trees: &Trees,
    facts: &mut Vec<String>,
) -> Result<String, String> {
    let s = &cert.summary;
    let t = &cert.theorem;
    sreq(s.omega1 == t.omega1, || {
        format!("omega1 {} ≠ theorem's {}", s.omega1, t.omega1)
    })?;
    sreq(s.omega2 == t.omega2, || {
        format!("omega2 {} ≠ theorem's {}", s.omega2, t.omega2)
    })?;
    sreq(s.c1 == t.c1, || format!("c1 {} ≠ theorem's {}", s.c1, t.c1))?;
    sreq(s.c2 == t.c2, || format!("c2 {} ≠ theorem's {}", s.c2, t.c2))?;
    let all: Vec<&Tree> = trees.c.iter().chain(trees.c5.as_ref()).collect();
    let want: Vec<&str> = all.iter().map(|t| t.cond.key()).collect();
    let keys: Vec<&str> = s.conditions.keys().map(|k| k.as_str()).collect();
    sreq(keys == want, || {
        format!("conditions must have exactly the keys {want:?} (got {keys:?})")
    })?;
    for tree in &all {
        let key = tree.cond.key();
        let cs: &ConditionSummary = &s.conditions[key];
        let want = counts(tree);
        let have = (cs.proved, cs.excluded, cs.unknown, cs.refuted);
        sreq(want == have, || {
            let what = match tree.cond {
                Cond::C1 => "proved+local, excluded, unknown, refuted",
                Cond::C5 => "in_d+reach, none, unknown, refuted",
                _ => "proved, excluded, unknown, refuted",
            };
            format!("{key} counts ({what}) = {have:?}, the tree has {want:?}")
        })?;
        let status = if want.3 > 0 {
            "refuted"
        } else if want.2 > 0 {
            "partial"
        } else {
            "proved"
        };
        sreq(cs.status == status, || {
            format!("{key} status \"{}\" should be \"{status}\"", cs.status)
        })?;
    }
    if let Some(e) = &s.extension {
        sreq(e.layers == t.extension_layers, || {
            format!(
                "extension.layers = {} ≠ theorem's extension_layers = {}",
                e.layers, t.extension_layers
            )
        })?;
    }

    // Volume bounds.
    let vx = volume_up(&ctx.dom);
    let e_vol = linalg::ellipsoid_volume_lower(&ctx.chol, ctx.n, ctx.c2);
    let frac = |v: f64| {
        if vx > 0.0 && vx.is_finite() {
            div_down(v, vx).max(0.0)
        } else {
            0.0
        }
    };
    let (dvol, dout) = volumes(ctx, &trees.c[3], |l| l.d == Some(true));
    let mut d_bound = frac(dvol).max(frac(add_down(e_vol, dout)));
    // The C5 in_d leaves also lie in D (each proved so), disjoint from one another.
    if let Some(c5) = &trees.c5 {
        let (vd, outd) = volumes(ctx, c5, |l| l.t == LeafKind::InD);
        d_bound = d_bound.max(frac(vd)).max(frac(add_down(e_vol, outd)));
    }
    sreq(s.omega_volume_fraction <= d_bound, || {
        format!(
            "omega_volume_fraction {} exceeds the verified lower bound {d_bound} on vol(D)/vol(X) (C4 d-leaves or C5 in_d leaves, or E_c2 plus those outside it)",
            s.omega_volume_fraction
        )
    })?;
    let mut plus_bound = d_bound;
    let mut nreach = 0u64;
    if let Some(c5) = &trees.c5 {
        let in_plus = |l: &crate::schema::Leaf| matches!(l.t, LeafKind::InD | LeafKind::Reach);
        let (v5, out5) = volumes(ctx, c5, in_plus);
        plus_bound = plus_bound.max(frac(v5)).max(frac(add_down(e_vol, out5)));
        nreach = c5
            .leaves()
            .filter(|lb| lb.leaf.t == LeafKind::Reach)
            .count() as u64;
    }
    sreq(s.certified_volume_fraction <= plus_bound, || {
        format!(
            "certified_volume_fraction {} exceeds the verified lower bound {plus_bound} on vol(D⁺)/vol(X) (the bounds on D, or the C5 in_d and reach leaves, or E_c2 plus those outside it)",
            s.certified_volume_fraction
        )
    })?;
    facts.push(format!(
        "summary: levels, keys and counts match; omega_volume_fraction {} ≤ {d_bound}, certified_volume_fraction {} ≤ {plus_bound}",
        s.omega_volume_fraction, s.certified_volume_fraction
    ));
    let unproved: u64 = all
        .iter()
        .map(|tr| {
            let c = counts(tr);
            c.2 + c.3
        })
        .sum();
    if unproved > 0 {
        facts.push(format!(
            "{unproved} unknown/refuted leaves are admissible only as excluded at the certified levels (refutation points are not re-verified)"
        ));
    }
    Ok(words(cert, ctx, nreach))
}

/// The theorem in words.
fn words(cert: &Certificate, ctx: &Ctx, nreach: u64) -> String {
    let t = &cert.theorem;
    let s = &cert.summary;
    let layers = t.extension_layers;
    // Steps in the extension: per layer its longest hold (one step per layer without holds).
    // Only layers that carry a hold are stored: `layers` is a number from the file (up to
    // u32::MAX with a single leaf), so nothing may be allocated or looped over per layer.
    let mut hold: BTreeMap<u32, u64> = BTreeMap::new();
    for nd in cert.conditions.c5.iter().flat_map(|p| p.nodes.iter()) {
        if let Node::Leaf(l) = nd {
            if let (LeafKind::Reach, Some(k), Some(h)) = (l.t, l.k, l.s) {
                if (1..=layers).contains(&k) {
                    let v = hold.entry(k).or_insert(1);
                    *v = (*v).max(h as u64);
                }
            }
        }
    }
    let c5_steps: u64 = layers as u64 + hold.values().map(|h| h - 1).sum::<u64>();
    let held = c5_steps > layers as u64;
    let steps_w = div_up(sub_up(t.omega2, t.omega1), t.delta_omega)
        .ceil()
        .max(0.0);
    let steps_n = div_up(sub_up(t.c2, t.c1), t.delta_nu).ceil().max(0.0);
    let steps = add_up(add_up(c5_steps as f64, steps_w), steps_n);
    let centre = if ctx.exact {
        format!("the equilibrium x̂ = x* = {}", fmt_vec(&t.x_eq))
    } else {
        let width = ctx.centre.iter().map(|v| v.width_up()).fold(0.0, f64::max);
        format!(
            "the unique equilibrium x̂ of {} in B̂ = {} (width {width:.1e}; nominal x* = {})",
            if ctx.m == 0 {
                "x+ = f(x)"
            } else {
                "the closed loop"
            },
            fmt_box(&ctx.centre),
            fmt_vec(&t.x_eq)
        )
    };
    let dplus = if cert.conditions.c5.is_some() {
        format!("D⁺ = D ∪ (the {nreach} C5 reach leaves, layers 1..{layers})")
    } else {
        "D⁺ = D (no extension)".to_string()
    };
    let d = format!(
        "D = {{x ∈ X : ω(x) ≤ ω2 = {}}} ∪ {{ν(x) ≤ c2 = {}}}",
        t.omega2, t.c2
    );
    let ext = if held {
        "Σ_k (longest hold in layer k)".to_string()
    } else {
        layers.to_string()
    };
    let bound = format!(
        "within {steps} steps ({} + ⌈(ω2−ω1)/δω⌉ + ⌈(c2−c1)/δν⌉ = {c5_steps} + {steps_w} + {steps_n}, ω1 = {}, δω = {}, δν = {}), after which ν shrinks by the factor 1−κ = {} per step; ν(x) = (x−x̂)ᵀP(x−x̂)",
        ext,
        t.omega1,
        t.delta_omega,
        t.delta_nu,
        1.0 - t.kappa
    );
    let vols = format!(
        "vol(D⁺)/vol(X) ≥ {} and vol(D)/vol(X) ≥ {} (certified lower bounds)",
        s.certified_volume_fraction, s.omega_volume_fraction
    );
    if ctx.m == 0 {
        format!(
            "Theorem: every x in {dplus}, {d}, converges to {centre} under x+ = f(x), staying in X: it reaches D within {c5_steps} steps and enters E_c1 = {{ν(x) ≤ c1 = {}}} {bound}. D⁺ is an inner estimate of the domain of attraction of x̂. {vols}.",
            t.c1
        )
    } else {
        format!(
            "Theorem: every x in {dplus}, {d}, is steered to {centre} by the switching controller ({}u* + K(x−x*) when ν(x) ≤ c1 = {}, else {}the C2 witness of the leaf containing x when ν(x) ≤ c2, else the C4 witness), with inputs in U and states in X; it enters E_c1 {bound}. {vols}.",
            if cert.conditions.c5.is_some() {
                if held {
                    format!("in a C5 reach leaf the witness of the lowest-layer reach leaf containing x, held for that leaf's s steps (one without `s`) whatever the states in between, for at most {c5_steps} steps until the state is in D; then ")
                } else {
                    format!("in a C5 reach leaf the witness of the lowest-layer reach leaf containing x, for at most {layers} steps until the state is in D; then ")
                }
            } else {
                String::new()
            },
            t.c1,
            if ctx.matrix {
                format!(
                    "clamp_U(u* + K(x−x*)) when ν(x) ≤ cm = {} (C2's matrix argument), else ",
                    ctx.cm
                )
            } else {
                String::new()
            }
        )
    }
}
