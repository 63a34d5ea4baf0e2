//! The overlay of two bisection trees over the same region (SCHEMA.md "Partitions"): one
//! simultaneous descent that yields the boxes of the common refinement, each labelled with the
//! label of the leaf of either tree that contains it (here: "in the certified set?").
//! Guarantees: the yielded boxes tile the region exactly (closed boxes, disjoint up to their
//! boundaries); every yielded box lies inside one leaf of each tree, with that leaf's label; a
//! subtree whose leaves all carry one label is treated as one leaf, so a yielded box is as large
//! as both trees allow (the buddy merge comes for free). The walk uses an explicit stack, so no
//! input chooses the recursion depth.
//!
//! Why it is sound: both trees split by the same rule (`mid = 0.5*(lo+hi)` of the current box,
//! in f64, strictly inside), so along each dimension the intervals of either tree are nodes of
//! one binary interval tree rooted at the region's interval. A cell of the overlay is therefore,
//! along each dimension, a descendant-or-equal of the interval of each tree's current node: if a
//! tree's node splits dimension `d` and the cell is narrower there, the cell lies in exactly one
//! child (checked exactly, an error otherwise); if the cell is as wide, splitting the cell at its
//! midpoint is the node's own split.

use crate::partition::{NodeRef, PartitionIndex};
use crate::schema::Leaf;

/// A tree with a label per leaf and, per node, the label shared by its whole subtree (if any).
pub struct LabelledTree<'a> {
    idx: &'a PartitionIndex,
    uniform: Vec<Option<bool>>,
}

impl<'a> LabelledTree<'a> {
    /// Label every leaf with `label` and summarize subtrees bottom-up (children come after
    /// their parent in preorder, so one reverse pass suffices).
    pub fn new(idx: &'a PartitionIndex, label: impl Fn(&Leaf) -> bool) -> Self {
        let len = idx.node_count();
        let mut uniform = vec![None; len];
        for pos in (0..len).rev() {
            uniform[pos] = match idx.node(pos) {
                NodeRef::Leaf(l) => Some(label(l)),
                NodeRef::Split(_) => {
                    let (lo, hi) = idx.children(pos).expect("a split has children");
                    match (uniform[lo], uniform[hi]) {
                        (Some(a), Some(b)) if a == b => Some(a),
                        _ => None,
                    }
                }
            };
        }
        LabelledTree { idx, uniform }
    }

    /// Descend from `pos` (whose box `bt` contains `cell`) while the node splits a dimension in
    /// which the cell is narrower than the node's box; returns the node where the descent stops:
    /// a label-uniform subtree, or a split whose dimension the cell spans fully.
    fn settle(
        &self,
        mut pos: usize,
        bt: &mut [[f64; 2]],
        cell: &[[f64; 2]],
    ) -> Result<usize, String> {
        loop {
            if self.uniform[pos].is_some() {
                return Ok(pos);
            }
            let d = match self.idx.node(pos) {
                NodeRef::Split(d) => d,
                NodeRef::Leaf(_) => return Ok(pos),
            };
            if bt[d] == cell[d] {
                return Ok(pos);
            }
            let [lo, hi] = bt[d];
            let mid = 0.5 * (lo + hi);
            let (lower, upper) = self.idx.children(pos).expect("a split has children");
            if cell[d][1] <= mid && lo <= cell[d][0] {
                bt[d] = [lo, mid];
                pos = lower;
            } else if mid <= cell[d][0] && cell[d][1] <= hi {
                bt[d] = [mid, hi];
                pos = upper;
            } else {
                return Err(format!(
                    "the trees are not nested: cell [{}, {}] of dimension {d} straddles a split at {mid}",
                    cell[d][0], cell[d][1]
                ));
            }
        }
    }
}

/// Walk the common refinement of `a` and `b` (lower halves first) and call
/// `visit(box, label_a, label_b)` for each of its boxes; returns the number of boxes. Errors
/// when the regions differ (bitwise) or, impossibly for two valid trees, when they do not nest.
pub fn overlay(
    a: &LabelledTree,
    b: &LabelledTree,
    mut visit: impl FnMut(&[[f64; 2]], bool, bool),
) -> Result<usize, String> {
    let region = &a.idx.region;
    if *region != b.idx.region {
        return Err("the two partitions cover different regions".into());
    }
    let n = region.len();
    // A frame: the cell, then the current node's box in `a`, then in `b`.
    let mut first = Vec::with_capacity(3 * n);
    for _ in 0..3 {
        first.extend_from_slice(region);
    }
    let mut stack: Vec<(Vec<[f64; 2]>, usize, usize)> = vec![(first, 0, 0)];
    let mut cells = 0usize;
    while let Some((mut f, ia, ib)) = stack.pop() {
        let (cell, rest) = f.split_at_mut(n);
        let (ba, bb) = rest.split_at_mut(n);
        let ia = a.settle(ia, ba, cell)?;
        let ib = b.settle(ib, bb, cell)?;
        let (tree, pos, off) = match (a.uniform[ia], b.uniform[ib]) {
            (Some(la), Some(lb)) => {
                cells += 1;
                visit(cell, la, lb);
                continue;
            }
            (None, _) => (a, ia, n),
            (Some(_), None) => (b, ib, 2 * n),
        };
        let d = match tree.idx.node(pos) {
            NodeRef::Split(d) => d,
            NodeRef::Leaf(_) => unreachable!("a leaf is label-uniform"),
        };
        let (lower, upper) = tree.idx.children(pos).expect("a split has children");
        let [lo, hi] = f[d];
        let mid = 0.5 * (lo + hi);
        let mut up = f.clone();
        up[d] = [mid, hi];
        up[off + d] = [mid, hi];
        f[d] = [lo, mid];
        f[off + d] = [lo, mid];
        let (ua, ub, la, lb) = if off == n {
            (upper, ib, lower, ib)
        } else {
            (ia, upper, ia, lower)
        };
        stack.push((up, ua, ub));
        stack.push((f, la, lb));
    }
    Ok(cells)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::{LeafKind, Node, Partition};
    use rand::{Rng, SeedableRng};

    fn leaf(proved: bool) -> Node {
        Node::leaf(Leaf::bare(if proved {
            LeafKind::Proved
        } else {
            LeafKind::Excluded
        }))
    }

    /// A random bisection tree (preorder) of the given maximal depth.
    fn random_tree(rng: &mut impl Rng, n: usize, depth: usize) -> Vec<Node> {
        let mut out = Vec::new();
        let mut todo = vec![0usize];
        while let Some(level) = todo.pop() {
            if level < depth && rng.gen_bool(0.7) {
                out.push(Node::Split(rng.gen_range(0..n)));
                todo.push(level + 1);
                todo.push(level + 1);
            } else {
                out.push(leaf(rng.gen_bool(0.5)));
            }
        }
        out
    }

    #[test]
    fn overlay_tiles_the_region_and_labels_agree_with_point_location() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for n in 1..=3 {
            for _ in 0..20 {
                let region: Vec<[f64; 2]> = (0..n).map(|i| [-1.0 - i as f64, 0.3]).collect();
                let pa = Partition {
                    region: region.clone(),
                    nodes: random_tree(&mut rng, n, 9),
                };
                let pb = Partition {
                    region: region.clone(),
                    nodes: random_tree(&mut rng, n, 9),
                };
                let (ia, ib) = (
                    PartitionIndex::of(&pa).unwrap(),
                    PartitionIndex::of(&pb).unwrap(),
                );
                let proved = |l: &Leaf| l.t == LeafKind::Proved;
                let (ta, tb) = (
                    LabelledTree::new(&ia, proved),
                    LabelledTree::new(&ib, proved),
                );
                let mut boxes = Vec::new();
                overlay(&ta, &tb, |b, x, y| boxes.push((b.to_vec(), x, y))).unwrap();
                let vol = |b: &[[f64; 2]]| b.iter().map(|[l, h]| h - l).product::<f64>();
                let total: f64 = boxes.iter().map(|(b, _, _)| vol(b)).sum();
                assert!((total - vol(&region)).abs() < 1e-9 * vol(&region));
                for _ in 0..200 {
                    let x: Vec<f64> = region.iter().map(|[l, h]| rng.gen_range(*l..*h)).collect();
                    let inside =
                        |b: &[[f64; 2]]| b.iter().zip(&x).all(|([l, h], v)| l < v && v < h);
                    let Some((_, la, lb)) = boxes.iter().find(|(b, _, _)| inside(b)) else {
                        continue; // on a boundary
                    };
                    let (_, a, _) = ia.find(&x, |_| true).unwrap();
                    let (_, b, _) = ib.find(&x, |_| true).unwrap();
                    assert_eq!((*la, *lb), (proved(a), proved(b)));
                }
            }
        }
    }

    #[test]
    fn uniform_subtrees_give_whole_boxes() {
        // a: split x, both halves certified (uniform); b: one leaf, not certified.
        let pa = Partition {
            region: vec![[0.0, 1.0], [0.0, 1.0]],
            nodes: vec![Node::Split(0), leaf(true), leaf(true)],
        };
        let pb = Partition {
            region: vec![[0.0, 1.0], [0.0, 1.0]],
            nodes: vec![leaf(false)],
        };
        let (ia, ib) = (
            PartitionIndex::of(&pa).unwrap(),
            PartitionIndex::of(&pb).unwrap(),
        );
        let proved = |l: &Leaf| l.t == LeafKind::Proved;
        let mut boxes = Vec::new();
        let cells = overlay(
            &LabelledTree::new(&ia, proved),
            &LabelledTree::new(&ib, proved),
            |b, x, y| boxes.push((b.to_vec(), x, y)),
        )
        .unwrap();
        assert_eq!(cells, 1);
        assert_eq!(boxes[0], (vec![[0.0, 1.0], [0.0, 1.0]], true, false));
        let other = Partition {
            region: vec![[0.0, 2.0], [0.0, 1.0]],
            nodes: vec![leaf(false)],
        };
        let io = PartitionIndex::of(&other).unwrap();
        assert!(overlay(
            &LabelledTree::new(&ia, proved),
            &LabelledTree::new(&io, proved),
            |_, _, _| {}
        )
        .is_err());
    }
}
