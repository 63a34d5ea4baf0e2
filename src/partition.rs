//! Reading a certificate's bisection trees (SCHEMA.md "Partitions"): validation, the leaves
//! with their boxes, point location and box queries — the one tree walker of the tool (the
//! checker has its own). Guarantee: a `PartitionIndex` exists only for a tree whose splits lie
//! strictly inside their boxes and whose node list is consumed exactly; leaf boxes are rebuilt by
//! the SCHEMA.md bisection rule, so they tile the region exactly.

use crate::error::InputError;
use crate::interval::Interval;
use crate::schema::{Leaf, Node, Partition};

/// A bisection tree (SCHEMA.md "Partitions") with `end[i]`, one past the last node of the subtree
/// rooted at node `i`, so that point location descends in O(depth).
#[derive(Clone, Debug)]
pub struct PartitionIndex {
    pub region: Vec<[f64; 2]>,
    nodes: Vec<Node>,
    end: Vec<usize>,
}

impl PartitionIndex {
    /// Validate the tree (dimensions, strict splits, exact consumption of `nodes`); errors name
    /// `file` and the field below `field`.
    pub fn new(p: &Partition, n: usize, file: &str, field: &str) -> Result<Self, InputError> {
        Self::build(p, n, &|f: String, msg: String| {
            InputError::new(file, format!("{field}{f}"), msg)
        })
    }

    /// As `new`, with the error as text (for trees the tool itself just built).
    pub fn of(p: &Partition) -> Result<Self, String> {
        Self::build(p, p.region.len(), &|f: String, msg: String| {
            format!("partition{f}: {msg}")
        })
    }

    fn build<E>(p: &Partition, n: usize, err: &dyn Fn(String, String) -> E) -> Result<Self, E> {
        if p.region.len() != n {
            return Err(err(
                ".region".to_string(),
                format!("has {} entries, expected {n}", p.region.len()),
            ));
        }
        for (i, [lo, hi]) in p.region.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(err(
                    format!(".region[{i}]"),
                    format!("[{lo}, {hi}] is not a finite interval"),
                ));
            }
        }
        let len = p.nodes.len();
        let mut end = vec![0usize; len];
        let mut bx = p.region.clone();
        // (split node, dimension, saved interval, upper half started)
        let mut stack: Vec<(usize, usize, [f64; 2], bool)> = Vec::new();
        let mut pos = 0usize;
        'outer: loop {
            if pos >= len {
                return Err(err(
                    ".nodes".to_string(),
                    format!("ends after {len} nodes before the tree is complete"),
                ));
            }
            match &p.nodes[pos] {
                Node::Split(d) => {
                    let d = *d;
                    if d >= n {
                        return Err(err(
                            format!(".nodes[{pos}]"),
                            format!("splits dimension {d} but there are {n}"),
                        ));
                    }
                    let [lo, hi] = bx[d];
                    let mid = 0.5 * (lo + hi);
                    if !(lo < mid && mid < hi) {
                        return Err(err(
                            format!(".nodes[{pos}]"),
                            format!("cannot split [{lo}, {hi}] at its midpoint"),
                        ));
                    }
                    stack.push((pos, d, bx[d], false));
                    bx[d] = [lo, mid];
                    pos += 1;
                }
                Node::Leaf(_) => {
                    end[pos] = pos + 1;
                    pos += 1;
                    loop {
                        match stack.last_mut() {
                            None => break 'outer,
                            Some(top) => {
                                let (idx, d, saved, upper) = *top;
                                if !upper {
                                    top.3 = true;
                                    bx[d] = [0.5 * (saved[0] + saved[1]), saved[1]];
                                    break;
                                }
                                end[idx] = pos;
                                bx[d] = saved;
                                stack.pop();
                            }
                        }
                    }
                }
            }
        }
        if pos != len {
            return Err(err(
                ".nodes".to_string(),
                format!("the tree ends at node {pos} but there are {len} nodes"),
            ));
        }
        Ok(PartitionIndex {
            region: p.region.clone(),
            nodes: p.nodes.clone(),
            end,
        })
    }

    /// The first leaf (lower halves first) whose closed box contains `x` and satisfies `pred`,
    /// with its node index and box. Both children are visited only when `x` lies on a split.
    pub fn find<F: Fn(&Leaf) -> bool>(
        &self,
        x: &[f64],
        pred: F,
    ) -> Option<(usize, &Leaf, Vec<[f64; 2]>)> {
        if x.len() != self.region.len()
            || !x
                .iter()
                .zip(&self.region)
                .all(|(v, [lo, hi])| *lo <= *v && *v <= *hi)
        {
            return None;
        }
        let mut stack = vec![(0usize, self.region.clone())];
        while let Some((pos, bx)) = stack.pop() {
            match &self.nodes[pos] {
                Node::Leaf(l) => {
                    if pred(l) {
                        return Some((pos, l, bx));
                    }
                }
                Node::Split(d) => {
                    let d = *d;
                    let [lo, hi] = bx[d];
                    let mid = 0.5 * (lo + hi);
                    if x[d] >= mid {
                        let mut b = bx.clone();
                        b[d] = [mid, hi];
                        stack.push((self.end[pos + 1], b));
                    }
                    if x[d] <= mid {
                        let mut b = bx;
                        b[d] = [lo, mid];
                        stack.push((pos + 1, b));
                    }
                }
            }
        }
        None
    }

    /// All leaves with their boxes, in preorder.
    pub fn leaves(&self) -> Vec<(Vec<[f64; 2]>, &Leaf)> {
        self.walk(|_| true)
            .into_iter()
            .map(|(_, l, bx)| (bx, l))
            .collect()
    }

    /// Every leaf whose closed box meets the closed box `b`, with its node index and box.
    pub fn intersecting(&self, b: &[[f64; 2]]) -> Vec<(usize, &Leaf, Vec<[f64; 2]>)> {
        if b.len() != self.region.len() {
            return Vec::new();
        }
        self.walk(|bx| bx.iter().zip(b).all(|(x, y)| x[0] <= y[1] && y[0] <= x[1]))
    }

    /// Whether some leaf whose closed box meets the closed box `b` satisfies `pred` (the leaves
    /// of `intersecting`, without collecting them: it stops at the first).
    pub fn any_intersecting(&self, b: &[[f64; 2]], pred: impl Fn(&Leaf) -> bool) -> bool {
        if b.len() != self.region.len() {
            return false;
        }
        let mut found = false;
        self.visit(
            |bx| bx.iter().zip(b).all(|(x, y)| x[0] <= y[1] && y[0] <= x[1]),
            |_, l, _| {
                found = pred(l);
                !found
            },
        );
        found
    }

    /// The leaves, in preorder, of the subtrees whose boxes pass `keep` (the root included).
    fn walk(&self, keep: impl Fn(&[[f64; 2]]) -> bool) -> Vec<(usize, &Leaf, Vec<[f64; 2]>)> {
        let mut out = Vec::new();
        self.visit(keep, |pos, l, bx| {
            out.push((pos, l, bx));
            true
        });
        out
    }

    /// `leaf(pos, leaf, box)` on the leaves, in preorder, of the subtrees whose boxes pass `keep`
    /// (the root included), until it returns `false`.
    fn visit<'a>(
        &'a self,
        keep: impl Fn(&[[f64; 2]]) -> bool,
        mut leaf: impl FnMut(usize, &'a Leaf, Vec<[f64; 2]>) -> bool,
    ) {
        if !keep(&self.region) {
            return;
        }
        let mut stack = vec![(0usize, self.region.clone())];
        while let Some((pos, bx)) = stack.pop() {
            match &self.nodes[pos] {
                Node::Leaf(l) => {
                    if !leaf(pos, l, bx) {
                        return;
                    }
                }
                Node::Split(d) => {
                    let d = *d;
                    let [lo, hi] = bx[d];
                    let mid = 0.5 * (lo + hi);
                    let mut up = bx.clone();
                    up[d] = [mid, hi];
                    let mut low = bx;
                    low[d] = [lo, mid];
                    if keep(&up) {
                        stack.push((self.end[pos + 1], up));
                    }
                    if keep(&low) {
                        stack.push((pos + 1, low));
                    }
                }
            }
        }
    }

    /// The children of the split node at `pos` (lower half, upper half), `None` for a leaf.
    pub fn children(&self, pos: usize) -> Option<(usize, usize)> {
        match self.nodes[pos] {
            Node::Split(_) => Some((pos + 1, self.end[pos + 1])),
            Node::Leaf(_) => None,
        }
    }

    /// The node list (preorder).
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }
}

/// Visit every leaf of `p` with its box (preorder, lower halves first); errors if the tree is
/// malformed.
pub fn for_each_leaf(
    p: &Partition,
    mut visit: impl FnMut(&[Interval], &Leaf),
) -> Result<(), String> {
    let idx = PartitionIndex::of(p)?;
    for (b, l) in idx.leaves() {
        let bx: Vec<Interval> = b.iter().map(|[lo, hi]| Interval::new(*lo, *hi)).collect();
        visit(&bx, l);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::LeafKind;

    fn leaf(t: LeafKind) -> Node {
        Node::Leaf(Leaf::bare(t))
    }

    #[test]
    fn queries_find_the_right_leaves() {
        // [0,1]²: split x at 0.5, the upper half split y at 0.5.
        let p = Partition {
            region: vec![[0.0, 1.0], [0.0, 1.0]],
            nodes: vec![
                Node::Split(0),
                leaf(LeafKind::Excluded),
                Node::Split(1),
                leaf(LeafKind::Proved),
                leaf(LeafKind::Local),
            ],
        };
        let idx = PartitionIndex::of(&p).unwrap();
        assert_eq!(idx.leaves().len(), 3);
        let hit = idx.intersecting(&[[0.6, 0.7], [0.4, 0.6]]);
        let kinds: Vec<LeafKind> = hit.iter().map(|(_, l, _)| l.t).collect();
        assert_eq!(kinds, vec![LeafKind::Proved, LeafKind::Local]);
        let (_, l, _) = idx.find(&[0.2, 0.9], |_| true).unwrap();
        assert_eq!(l.t, LeafKind::Excluded);
        assert!(idx.intersecting(&[[2.0, 3.0], [0.0, 1.0]]).is_empty());
        // `any_intersecting` answers what `intersecting` lists, on boxes meeting one, two or
        // three leaves (closed faces count), for every kind.
        let boxes = [
            [[0.6, 0.7], [0.4, 0.6]],
            [[0.1, 0.2], [0.1, 0.2]],
            [[0.5, 0.5], [0.5, 0.5]],
            [[0.9, 1.0], [0.9, 1.0]],
            [[2.0, 3.0], [0.0, 1.0]],
        ];
        let mut compared = 0;
        for b in &boxes {
            for t in [LeafKind::Excluded, LeafKind::Proved, LeafKind::Local] {
                let listed = idx.intersecting(b).iter().any(|(_, l, _)| l.t == t);
                assert_eq!(idx.any_intersecting(b, |l| l.t == t), listed, "{b:?} {t:?}");
                compared += listed as usize;
            }
        }
        assert_eq!(compared, 7);
        let mut count = 0;
        for_each_leaf(&p, |_, _| count += 1).unwrap();
        assert_eq!(count, 3);
        let bad = Partition {
            region: vec![[0.0, 1.0]],
            nodes: vec![Node::Split(0)],
        };
        assert!(PartitionIndex::of(&bad).is_err());
        let extra = Partition {
            region: vec![[0.0, 1.0]],
            nodes: vec![leaf(LeafKind::Excluded), leaf(LeafKind::Excluded)],
        };
        assert!(PartitionIndex::of(&extra).is_err());
    }
}
