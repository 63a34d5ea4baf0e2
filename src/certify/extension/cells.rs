//! C5's cells: the leaves and nodes of a cell's own bisection tree (an arena), the small trees a
//! search builds and grafts in, and the compaction that merges failed searches proved outside `D`
//! before the partition is written. Guarantee: pure data moves; no claim is made here.

use super::*;

/// A leaf of a cell's tree.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct CLeaf {
    pub(super) kind: LeafKind,
    /// The layer of a `reach` leaf (0 for `in_d`).
    pub(super) layer: u32,
    pub(super) u: Option<Vec<f64>>,
    /// The witness of a `reach` leaf is the policy (then `u` is `None`).
    pub(super) policy: bool,
    /// The steps the witness of a `reach` leaf is held (1 otherwise).
    pub(super) hold: u32,
    /// A `none` leaf proved disjoint from `D` (`ν_lo > c2` and `ω_lo > ω2` on it): no piece of
    /// it can pass the in-`D` test, so an image meeting it fails at once.
    pub(super) outside: bool,
    /// A `none` leaf: the layer of its last search (0: never searched). A later search can only
    /// gain where its image hull meets boxes that joined since.
    pub(super) tried: u32,
}

impl CLeaf {
    pub(super) fn none() -> CLeaf {
        Self::unreached(false)
    }
    pub(super) fn unreached(outside: bool) -> CLeaf {
        Self::searched(outside, 0)
    }
    pub(super) fn searched(outside: bool, tried: u32) -> CLeaf {
        CLeaf {
            kind: LeafKind::None,
            layer: 0,
            u: None,
            policy: false,
            hold: 1,
            outside,
            tried,
        }
    }
    pub(super) fn in_d() -> CLeaf {
        CLeaf {
            kind: LeafKind::InD,
            layer: 0,
            u: None,
            policy: false,
            hold: 1,
            outside: false,
            tried: 0,
        }
    }
    /// Certified for a box of layer `k`: in `D`, or in a strictly lower layer.
    pub(super) fn serves(&self, k: u32) -> bool {
        match self.kind {
            LeafKind::InD => true,
            LeafKind::Reach => self.layer < k,
            _ => false,
        }
    }
}

/// A node of a cell's tree (an arena; the root is node 0).
#[derive(Clone, Debug, PartialEq)]
pub(super) enum CNode {
    /// `newest`: the largest layer of the `reach` leaves below (0: none), so that the search for
    /// boxes joined since a layer skips the subtrees that have none.
    Split {
        dim: usize,
        lo: usize,
        hi: usize,
        newest: u32,
    },
    Leaf(CLeaf),
}

/// Recompute every split's `newest` (children sit after their parent in the arena).
pub(super) fn stamp(nodes: &mut [CNode]) {
    for i in (0..nodes.len()).rev() {
        if let CNode::Split { lo, hi, .. } = nodes[i] {
            let of = |n: &CNode| match n {
                CNode::Split { newest, .. } => *newest,
                CNode::Leaf(l) if l.kind == LeafKind::Reach => l.layer,
                CNode::Leaf(_) => 0,
            };
            let v = of(&nodes[lo]).max(of(&nodes[hi]));
            if let CNode::Split { newest, .. } = &mut nodes[i] {
                *newest = v;
            }
        }
    }
}

/// A small tree built by a search, grafted into a cell when it gained something.
pub(super) enum Sub {
    Leaf(CLeaf),
    Split(usize, Box<Sub>, Box<Sub>),
}

impl Sub {
    pub(super) fn is_none(&self) -> bool {
        matches!(self, Sub::Leaf(l) if l.kind == LeafKind::None)
    }
    pub(super) fn is_outside(&self) -> bool {
        matches!(self, Sub::Leaf(l) if l.kind == LeafKind::None && l.outside)
    }
    pub(super) fn gained(&self) -> bool {
        match self {
            Sub::Leaf(l) => l.kind != LeafKind::None,
            Sub::Split(_, a, b) => a.gained() || b.gained(),
        }
    }
}

/// Whether a search changed anything in a cell (a joined box or a recorded failed search).
pub(super) fn searched_any(before: &[CNode], after: &[CNode]) -> bool {
    before != after
}

/// A cell's tree with every subtree of `none` leaves proved outside `D` merged into one `none`
/// leaf. Failed searches keep their splits while the extension runs, so that a later search
/// starts at the boxes that failed instead of re-exploring their parents; the partition does not
/// need them where no proof used them. Only outside leaves are merged: an image meeting one fails
/// at once, so no `reach` proof rests on them, while a piece of an image proved inside `D` in an
/// undecided leaf may not be provable in a merged, larger one (the checker redoes the pieces
/// against the written leaves).
pub(super) fn compact(nodes: &[CNode]) -> Vec<CNode> {
    pub(super) fn all_none(nodes: &[CNode], i: usize) -> bool {
        match &nodes[i] {
            CNode::Leaf(l) => l.kind == LeafKind::None && l.outside,
            CNode::Split { lo, hi, .. } => all_none(nodes, *lo) && all_none(nodes, *hi),
        }
    }
    pub(super) fn rebuild(nodes: &[CNode], i: usize, out: &mut Vec<CNode>) -> usize {
        let at = out.len();
        match &nodes[i] {
            CNode::Split { dim, lo, hi, .. } if !all_none(nodes, i) => {
                out.push(CNode::Leaf(CLeaf::none()));
                let lo = rebuild(nodes, *lo, out);
                let hi = rebuild(nodes, *hi, out);
                out[at] = CNode::Split {
                    dim: *dim,
                    lo,
                    hi,
                    newest: 0,
                };
            }
            CNode::Split { .. } => out.push(CNode::Leaf(CLeaf::unreached(true))),
            CNode::Leaf(l) => out.push(CNode::Leaf(l.clone())),
        }
        at
    }
    let mut out = Vec::with_capacity(nodes.len());
    rebuild(nodes, 0, &mut out);
    out
}

/// Graft a search result into a cell's arena at node `at`.
pub(super) fn graft(nodes: &mut Vec<CNode>, at: usize, sub: Sub) {
    match sub {
        Sub::Leaf(l) => nodes[at] = CNode::Leaf(l),
        Sub::Split(dim, a, b) => {
            let lo = nodes.len();
            nodes.push(CNode::Leaf(CLeaf::none()));
            let hi = nodes.len();
            nodes.push(CNode::Leaf(CLeaf::none()));
            nodes[at] = CNode::Split {
                dim,
                lo,
                hi,
                newest: 0,
            };
            graft(nodes, lo, *a);
            graft(nodes, hi, *b);
        }
    }
}
