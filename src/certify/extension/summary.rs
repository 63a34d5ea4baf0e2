//! C5's result: the partition of `X` (the base grid's splits, then each cell's compacted tree),
//! its `ExtensionSummary` and the volume sums (downward rounded). Guarantee: the tree written is
//! the grid's trees as proved, by the SCHEMA.md bisection rule.

use super::*;

impl ExtensionProblem<'_> {
    /// The partition of `X`: the base grid's splits (dimensions in turn), then each cell's tree.
    pub(super) fn finish(
        &self,
        grid: Grid,
        per_layer: Vec<u64>,
        stop: String,
        t0: Instant,
    ) -> ExtensionResult {
        let mut grid = grid;
        for c in grid.cells.iter_mut() {
            *c = compact(c);
        }
        let n = grid.n;
        let mut nodes = Vec::new();
        let mut volume = 0.0;
        let mut volume_out = 0.0;
        let mut reach_volume = 0.0;
        let mut in_d_volume = 0.0;
        let mut in_d_out = 0.0;
        let mut leaves = 0u64;
        let mut emit = |cell: &[CNode], b: &[Interval], nodes: &mut Vec<Node>| {
            let mut stack = vec![(0usize, b.to_vec())];
            while let Some((i, bx)) = stack.pop() {
                match &cell[i] {
                    CNode::Split { dim, lo, hi, .. } => {
                        nodes.push(Node::Split(*dim));
                        let (bl, bh) = halves(&bx, *dim).expect("valid split");
                        stack.push((*hi, bh));
                        stack.push((*lo, bl));
                    }
                    CNode::Leaf(l) => {
                        leaves += 1;
                        if l.kind != LeafKind::None {
                            use crate::interval::round::add_down;
                            let v = volume_down(&bx);
                            let out = slack::above(self.nu.bound(&bx).lo, self.c2);
                            volume = add_down(volume, v);
                            if out {
                                volume_out = add_down(volume_out, v);
                            }
                            if l.kind == LeafKind::Reach {
                                reach_volume = add_down(reach_volume, v);
                            } else {
                                in_d_volume = add_down(in_d_volume, v);
                                if out {
                                    in_d_out = add_down(in_d_out, v);
                                }
                            }
                        }
                        nodes.push(Node::leaf(Leaf {
                            t: l.kind,
                            u: l.u.clone(),
                            d: None,
                            m: None,
                            k: (l.kind == LeafKind::Reach).then_some(l.layer),
                            s: (l.hold > 1).then_some(l.hold),
                            w: l.policy.then_some(crate::schema::WitnessKind::Policy),
                            ..Leaf::bare(l.kind)
                        }));
                    }
                }
            }
        };
        // Base tree: split dimension `depth mod n` until every dimension has `base` splits;
        // cells are then visited in preorder, which maps to their multi-indices. A node that
        // misses the window is one `none` leaf.
        struct Base<'g> {
            grid: &'g Grid,
            total_depth: usize,
            base: usize,
        }
        fn base_tree(
            t: &Base,
            depth: usize,
            idx: &mut [usize],
            nodes: &mut Vec<Node>,
            leaves: &mut u64,
            emit: &mut dyn FnMut(&[CNode], &[Interval], &mut Vec<Node>),
        ) {
            let grid = t.grid;
            let n = grid.n;
            // Splits done so far along `j`: the node spans `2^(base − splits)` cells there.
            let misses = (0..n).any(|j| {
                let splits = depth / n + usize::from(j < depth % n);
                let span = 1usize << (t.base - splits);
                let (f, c) = (grid.offset[j], grid.per_dim[j]);
                idx[j] + span <= f || idx[j] >= f + c
            });
            if misses {
                *leaves += 1;
                nodes.push(Node::leaf(Leaf::bare(LeafKind::None)));
                return;
            }
            if depth == t.total_depth {
                let mut c = 0;
                let mut stride = 1;
                for ((i, f), k) in idx.iter().zip(&grid.offset).zip(&grid.per_dim) {
                    c += (i - f) * stride;
                    stride *= k;
                }
                let b = grid.cell_box(c);
                emit(&grid.cells[c], &b, nodes);
                return;
            }
            let d = depth % n;
            nodes.push(Node::Split(d));
            let level = depth / n;
            let step = 1usize << (t.base - level - 1);
            let base = idx[d];
            base_tree(t, depth + 1, idx, nodes, leaves, emit);
            idx[d] = base + step;
            base_tree(t, depth + 1, idx, nodes, leaves, emit);
            idx[d] = base;
        }
        let mut idx = vec![0usize; n];
        let mut outside_leaves = 0u64;
        let t = Base {
            grid: &grid,
            total_depth: self.window.base * n,
            base: self.window.base,
        };
        base_tree(&t, 0, &mut idx, &mut nodes, &mut outside_leaves, &mut emit);
        leaves += outside_leaves;
        let vol_x = crate::interval::volume_up(&self.sys.domain);
        let layers = per_layer.len() as u32;
        ExtensionResult {
            partition: Partition {
                region: self.sys.domain.iter().map(|d| [d.lo, d.hi]).collect(),
                nodes,
            },
            layers,
            summary: ExtensionSummary {
                layers,
                reach_per_layer: per_layer,
                reach_volume_fraction: crate::interval::round::div_down(reach_volume, vol_x),
                stop,
            },
            volume,
            volume_outside_ellipsoid: volume_out,
            in_d_volume,
            in_d_volume_outside_ellipsoid: in_d_out,
            leaves,
            seconds: t0.elapsed().as_secs_f64(),
        }
    }
}
