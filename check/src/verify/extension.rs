//! Step 5 for C5, the backward-reachable extension: `in_d` leaves lie in `D` (`ν_hi ≤ c2` or
//! `ω_hi ≤ ω2`); `reach` leaves have a layer `k ≥ 1`, a witness (none without inputs) held for
//! `s` steps (1 when absent) with every image `Y_j = f(Y_{j−1}, u) ⊆ X` (`Y_0 = B`, `Y = Y_s`),
//! and every leaf `B'` of the C5 tree whose closed box meets `Y` (the tree
//! query: descend from the root into every child whose closed box meets `Y`) is `in_d`, or
//! `reach` of a lower layer, or else the piece `Y ∩ B'` lies in `D`; `none` leaves claim
//! nothing. Guarantee: every point of a layer-`k` reach leaf is mapped by its witness, held for
//! the leaf's `s` steps, into `D` or into a reach leaf of a lower layer, staying in `X`, so
//! `D⁺ = D ∪ reach leaves` reaches `D` within the sum over the layers of their longest hold.

use super::ctx::{Cond, Ctx, How, Scratch};
use super::fmt_box;
use super::leaves::{attributes, pool, record};
use super::trees::{LeafBox, Tree, LEAF};
use crate::eval::MAXD;
use crate::interval::I;
use crate::policy::{self, Witness};
use crate::schema::LeafKind;
use std::collections::BTreeMap;

/// Step 5 for C5.
pub(super) fn check(
    ctx: &Ctx,
    tree: &Tree,
    facts: &mut Vec<String>,
    stats: &mut BTreeMap<String, f64>,
) -> Result<(), String> {
    let c = pool(ctx, tree, |lb, sc| check_leaf(ctx, tree, lb, sc))?;
    record(Cond::C5, tree.len(), &c, facts, stats);
    Ok(())
}

fn check_leaf(ctx: &Ctx, tree: &Tree, lb: &LeafBox, sc: &mut Scratch) -> Result<How, String> {
    attributes(Cond::C5, lb, ctx.n)?;
    let b = &lb.bx;
    let leaf = lb.leaf;
    match leaf.t {
        LeafKind::InD => match ctx.in_d(b, sc) {
            Ok(()) => Ok(How::InD),
            Err((nu, w)) => Err(format!(
                "in_d leaf needs ν_hi(B) ≤ c2 or ω_hi(B) ≤ ω2, but ν_hi(B) = {nu:e} > c2 = {:e} and ω_hi(B) = {w:e} > ω2 = {:e}",
                ctx.c2, ctx.w2
            )),
        },
        LeafKind::Reach => {
            let k = match leaf.k {
                Some(k) if k >= 1 => k,
                Some(k) => return Err(format!("reach leaf with layer k = {k}: layers start at 1")),
                None => return Err("reach leaf without a layer `k`".into()),
            };
            let w = ctx.c5_witness(leaf, "reach")?;
            // The witness held for `s` steps: every image in X, the last one tested.
            let n = ctx.n;
            let steps = leaf.s.unwrap_or(1) as usize;
            let mut y = [I::ZERO; MAXD];
            match w {
                // One step of a constant input: the image of SCHEMA.md "C5" directly.
                Witness::Const(u) if steps == 1 => {
                    ctx.dynm.image_fixed_u(b, u, &mut sc.img);
                    ctx.image_in_domain(&sc.img)?;
                    y[..n].copy_from_slice(&sc.img.z[..n]);
                }
                _ => policy::held(&ctx.dynm, w, b, steps, |j, yj| {
                    if !super::box_subset(yj, &ctx.dom) {
                        return Err(format!(
                            "step {j} of the hold: the image ⊆ {} is not provably inside X = {}",
                            fmt_box(yj),
                            fmt_box(&ctx.dom)
                        ));
                    }
                    y[..n].copy_from_slice(yj);
                    Ok(true)
                })?,
            }
            query(ctx, tree, &y[..n], k, sc)?;
            Ok(How::Reach)
        }
        LeafKind::None => Ok(How::NotClaimed),
        t => Err(format!("leaf kind \"{t}\" is not allowed in condition C5")),
    }
}

/// The tree query for a reach leaf of layer `k` with image `y ⊆ X`: every leaf whose closed box
/// meets `y` must be `in_d`, `reach` of a layer below `k`, or hold the piece `y ∩ B'` inside `D`.
/// Leaves are visited in tree order, so the reported leaf is the first that fails.
fn query(ctx: &Ctx, tree: &Tree, y: &[I], k: u32, sc: &mut Scratch) -> Result<(), String> {
    let n = ctx.n;
    let mut stack = std::mem::take(&mut sc.stack);
    stack.clear();
    let mut root = [I::ZERO; MAXD];
    root[..n].copy_from_slice(&tree.region);
    stack.push((0, root));
    let mut res = Ok(());
    while let Some((node, bx)) = stack.pop() {
        let t = tree.nodes[node as usize];
        if t.dim == LEAF {
            let j = t.next as usize;
            let other = tree.leaf(j);
            let ok = match other.leaf.t {
                LeafKind::InD => true,
                LeafKind::Reach => other.leaf.k.is_some_and(|k2| k2 < k),
                _ => false,
            };
            if ok {
                continue;
            }
            let mut piece = [I::ZERO; MAXD];
            for i in 0..n {
                piece[i] = I::new(y[i].lo.max(other.bx[i].lo), y[i].hi.min(other.bx[i].hi));
            }
            if let Err((nu, w)) = ctx.in_d(&piece[..n], sc) {
                let what = match (other.leaf.t, other.leaf.k) {
                    (LeafKind::Reach, Some(k2)) => {
                        format!("of layer {k2}, not below this leaf's layer {k}")
                    }
                    (LeafKind::Reach, None) => "of kind reach without a layer".to_string(),
                    (t, _) => format!("of kind {t}"),
                };
                res = Err(format!(
                    "the image f(B, u) ⊆ Y = {} is not provably in D ∪ (reach leaves of lower layers): it meets C5 leaf {j} (box {}) {what}, where the piece Y ∩ B' = {} is not provably in D (ν_hi = {nu:e} > c2 = {:e}, ω_hi = {w:e} > ω2 = {:e})",
                    fmt_box(y),
                    fmt_box(other.bx),
                    fmt_box(&piece[..n]),
                    ctx.c2,
                    ctx.w2
                ));
                break;
            }
            continue;
        }
        let d = t.dim as usize;
        // The split's midpoint as the parse computed it from the same box.
        let mid = 0.5 * (bx[d].lo + bx[d].hi);
        // Children in tree order: push the upper one first so the lower one is visited first.
        if y[d].hi >= mid {
            let mut upper = bx;
            upper[d].lo = mid;
            stack.push((t.next, upper));
        }
        if y[d].lo <= mid {
            let mut lower = bx;
            lower[d].hi = mid;
            stack.push((node + 1, lower));
        }
    }
    sc.stack = stack;
    res
}
