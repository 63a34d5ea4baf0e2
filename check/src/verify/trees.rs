//! Step 3, the partitions: each `nodes` list is parsed as the preorder of a bisection tree of its
//! region (every split strictly inside its box, `nodes` consumed exactly), and the region checks:
//! C1's and C2's regions contain the bounding box `[B̂.lo − r, B̂.hi + r]` of their ellipsoid
//! (`r_i ≥ sqrt(c·(P⁻¹)_ii)`, rounded up) and lie in `X`; C3's, C4's and C5's regions are `X`.
//! Guarantees: the leaf boxes of a tree cover its region exactly (closed boxes, disjoint up to
//! boundaries), `E_c1`, `E_c2` ⊆ X, and each tree supports the box query of C5 (node index →
//! split, upper child; leaf index → box).

use super::ctx::{Cond, Ctx};
use super::{box_subset, fmt_box, to_box};
use crate::interval::rnd::{add_up, mul_up, sqrt_up, sub_down};
use crate::interval::I;
use crate::linalg;
use crate::schema::{Certificate, Leaf, Node, Partition};

/// A leaf with its box (from the tree).
#[derive(Clone, Copy)]
pub(crate) struct LeafBox<'a> {
    pub bx: &'a [I],
    pub leaf: &'a Leaf,
}

/// Marks a leaf in [`TNode::dim`].
pub(crate) const LEAF: u32 = u32::MAX;

/// One node of a parsed tree: a split along `dim` (lower child at the next node index, upper
/// child at `next`; the split is at the midpoint `0.5·(lo + hi)` of the node's box, which a walk
/// from the region recomputes exactly as the parse did), or a leaf (`dim == LEAF`, leaf index
/// `next`). Eight bytes a node: with the flat boxes this keeps a 3.5 M-leaf certificate's
/// checker under 2 × the file + 300 MB.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TNode {
    pub dim: u32,
    pub next: u32,
}

/// A parsed partition.
pub(crate) struct Tree<'a> {
    pub cond: Cond,
    pub region: Vec<I>,
    pub nodes: Vec<TNode>,
    /// The leaves' boxes in tree order, `n` intervals each: one allocation, not one per leaf
    /// (a box per leaf cost 80 bytes of a checker's ~150 per leaf on a 3.5 M-leaf certificate).
    boxes: Vec<I>,
    /// The partition's node list, and the position in it of each leaf (tree order).
    src: &'a [Node],
    at: Vec<u32>,
}

impl Tree<'_> {
    /// The number of leaves.
    pub fn len(&self) -> usize {
        self.at.len()
    }

    /// Leaf `i` (in tree order) with its box.
    pub fn leaf(&self, i: usize) -> LeafBox<'_> {
        let n = self.region.len();
        let leaf = match &self.src[self.at[i] as usize] {
            Node::Leaf(l) => &**l,
            // `at` holds the positions of leaves only (`parse`).
            Node::Split(_) => unreachable!("a tree's leaf index names a split"),
        };
        LeafBox {
            bx: &self.boxes[i * n..(i + 1) * n],
            leaf,
        }
    }

    /// The leaves in tree order.
    pub fn leaves(&self) -> impl Iterator<Item = LeafBox<'_>> + '_ {
        (0..self.len()).map(|i| self.leaf(i))
    }
}

/// The five partitions (C5 optional).
pub(crate) struct Trees<'a> {
    pub c: [Tree<'a>; 4],
    pub c5: Option<Tree<'a>>,
}

/// Walk the preorder bisection tree: every split strictly inside, nodes consumed exactly.
pub(crate) fn parse<'a>(cond: Cond, p: &'a Partition, n: usize) -> Result<Tree<'a>, String> {
    let name = format!("condition {}", cond.name());
    if p.region.len() != n {
        return Err(format!(
            "{name}: region has {} intervals, expected {n}",
            p.region.len()
        ));
    }
    for (i, r) in p.region.iter().enumerate() {
        if !(r[0] <= r[1]) {
            return Err(format!(
                "{name}: region[{i}] = [{}, {}] is empty",
                r[0], r[1]
            ));
        }
    }
    if p.nodes.len() >= LEAF as usize {
        return Err(format!("{name}: {} nodes are too many", p.nodes.len()));
    }
    let region = to_box(&p.region);
    // A full binary tree of `len` nodes has `(len + 1) / 2` leaves: sized once, no doubling
    // (which held up to twice the boxes at the peak).
    let nleaves = p.nodes.len().div_ceil(2);
    let mut boxes = Vec::with_capacity(nleaves * n);
    let mut at = Vec::with_capacity(nleaves);
    let mut nodes: Vec<TNode> = Vec::with_capacity(p.nodes.len());
    // Boxes still to visit, each with the split whose upper child it is (`LEAF`: none): that
    // split's `next` is the position where the box's subtree starts.
    let mut stack = vec![(region.clone(), LEAF)];
    let mut pos = 0usize;
    while let Some((bx, parent)) = stack.pop() {
        if parent != LEAF {
            nodes[parent as usize].next = pos as u32;
        }
        let Some(node) = p.nodes.get(pos) else {
            return Err(format!(
                "{name}: the tree needs more nodes than the {} given (a leaf is missing)",
                p.nodes.len()
            ));
        };
        match node {
            Node::Split(d) => {
                let d = *d;
                if d >= n {
                    return Err(format!("{name}: node {pos} splits dimension {d} ≥ n = {n}"));
                }
                let (lo, hi) = (bx[d].lo, bx[d].hi);
                let mid = 0.5 * (lo + hi);
                if !(lo < mid && mid < hi) {
                    return Err(format!(
                        "{name}: node {pos} splits [{lo}, {hi}] (dimension {d}) at {mid}, not strictly inside"
                    ));
                }
                let mut lower = bx.clone();
                lower[d].hi = mid;
                let mut upper = bx;
                upper[d].lo = mid;
                stack.push((upper, pos as u32));
                stack.push((lower, LEAF));
                nodes.push(TNode {
                    dim: d as u32,
                    next: 0,
                });
            }
            Node::Leaf(_) => {
                nodes.push(TNode {
                    dim: LEAF,
                    next: at.len() as u32,
                });
                boxes.extend_from_slice(&bx);
                at.push(pos as u32);
            }
        }
        pos += 1;
    }
    if pos != p.nodes.len() {
        return Err(format!(
            "{name}: the tree ends after {pos} nodes but {} are given (extra nodes)",
            p.nodes.len()
        ));
    }
    Ok(Tree {
        cond,
        region,
        nodes,
        boxes,
        src: &p.nodes,
        at,
    })
}

/// Step 3.
pub(super) fn check<'a>(
    cert: &'a Certificate,
    ctx: &Ctx,
    facts: &mut Vec<String>,
) -> Result<Trees<'a>, String> {
    let n = ctx.n;
    let cd = &cert.conditions;
    let trees = Trees {
        c: [
            parse(Cond::C1, &cd.c1.partition, n)?,
            parse(Cond::C2, &cd.c2, n)?,
            parse(Cond::C3, &cd.c3, n)?,
            parse(Cond::C4, &cd.c4, n)?,
        ],
        c5: match &cd.c5 {
            Some(p) => Some(parse(Cond::C5, p, n)?),
            None => None,
        },
    };
    let pinv = linalg::inv_diag_upper(&ctx.chol, n);
    for (tree, c) in [(&trees.c[0], ctx.c1), (&trees.c[1], ctx.c2)] {
        let reg = &tree.region;
        if !box_subset(reg, &ctx.dom) {
            return Err(format!(
                "condition {}: region {} is not inside X = {}",
                tree.cond.name(),
                fmt_box(reg),
                fmt_box(&ctx.dom)
            ));
        }
        for i in 0..n {
            let r = sqrt_up(mul_up(c, pinv[i]));
            let (lo, hi) = (sub_down(ctx.centre[i].lo, r), add_up(ctx.centre[i].hi, r));
            if !(reg[i].lo <= lo && hi <= reg[i].hi) {
                return Err(format!(
                    "condition {}: region[{i}] = [{}, {}] does not contain the ellipsoid's extent [{lo}, {hi}] (B̂_i ± sqrt(c·(P⁻¹)_ii))",
                    tree.cond.name(),
                    reg[i].lo,
                    reg[i].hi
                ));
            }
        }
    }
    let x = &cert.model.system.domain;
    let whole = [(&trees.c[2], &cd.c3), (&trees.c[3], &cd.c4)];
    for (tree, part) in whole
        .into_iter()
        .chain(trees.c5.as_ref().zip(cd.c5.as_ref()))
    {
        if &part.region != x {
            return Err(format!(
                "condition {}: region {} is not X = {}",
                tree.cond.name(),
                fmt_box(&tree.region),
                fmt_box(&ctx.dom)
            ));
        }
    }
    let sizes: Vec<String> = trees
        .c
        .iter()
        .chain(trees.c5.as_ref())
        .map(|t| format!("{} {}", t.cond.name(), t.len()))
        .collect();
    facts.push(format!(
        "trees parsed (leaves: {}); regions: E_c1 (c1 = {:e}) and E_c2 (c2 = {:e}) lie in their partitions' regions ⊆ X; C3, C4{} partition X",
        sizes.join(", "),
        ctx.c1,
        ctx.c2,
        if trees.c5.is_some() { ", C5" } else { "" }
    ));
    Ok(trees)
}
