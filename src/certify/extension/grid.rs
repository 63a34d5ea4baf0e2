//! C5's grid: the window's cells with their trees (`Grid`: cell boxes, point and box location,
//! the leaves an image meets) and, per cell, the cells its image hull meets (`HullRanges`, which
//! finds a layer's frontier). Guarantee: location is exact over the SCHEMA.md bisection rule
//! (closed boxes); nothing here proves a claim.

use super::*;

/// Per cell of the window, the index ranges (inclusive, per dimension) of the cells its one-step
/// image hull over all of U meets; `None` where the hull is not finite or misses the window.
/// The frontier of a layer is then the cells whose ranges hold a changed cell, found with an
/// n-dimensional prefix sum of the changed cells: memory linear in the cells, `2^n` terms per
/// query, the same set as the explicit lists of pairs it replaces.
pub(super) struct HullRanges {
    pub(super) n: usize,
    pub(super) ranges: Vec<Option<Vec<(usize, usize)>>>,
}

impl HullRanges {
    pub(super) fn of(grid: &Grid, hull: impl Fn(usize) -> Vec<Interval> + Sync) -> HullRanges {
        let n = grid.n;
        let ranges = (0..grid.cells.len())
            .into_par_iter()
            .map(|c| {
                let h = hull(c);
                if !h.iter().all(|v| v.is_finite()) {
                    return None;
                }
                h.iter()
                    .enumerate()
                    .map(|(j, v)| grid.range(j, *v))
                    .collect::<Option<Vec<_>>>()
            })
            .collect();
        HullRanges { n, ranges }
    }

    /// The cells (ascending) whose hull meets a cell with `changed[c]`; `per_dim`: the grid's
    /// cells per dimension (dimension 0 varies fastest in a cell's index).
    pub(super) fn meeting(&self, per_dim: &[usize], changed: &[bool]) -> Vec<usize> {
        let n = self.n;
        if !changed.iter().any(|&c| c) {
            return Vec::new();
        }
        let strides: Vec<usize> = per_dim
            .iter()
            .scan(1usize, |s, &k| {
                let here = *s;
                *s *= k;
                Some(here)
            })
            .collect();
        // sum[i]: changed cells with every coordinate at most cell i's.
        let mut sum: Vec<u64> = changed.iter().map(|&c| c as u64).collect();
        for (j, &stride) in strides.iter().enumerate() {
            let k = per_dim[j];
            for i in 0..sum.len() {
                if (i / stride) % k != 0 {
                    sum[i] += sum[i - stride];
                }
            }
        }
        (0..self.ranges.len())
            .into_par_iter()
            .filter(|&c| {
                let Some(r) = &self.ranges[c] else {
                    return false;
                };
                // Inclusion–exclusion over the 2^n corners of the range box.
                let mut total: i64 = 0;
                'corner: for mask in 0..1usize << n {
                    let mut idx = 0;
                    for j in 0..n {
                        if mask >> j & 1 == 1 {
                            if r[j].0 == 0 {
                                continue 'corner;
                            }
                            idx += (r[j].0 - 1) * strides[j];
                        } else {
                            idx += r[j].1 * strides[j];
                        }
                    }
                    let v = sum[idx] as i64;
                    total += if mask.count_ones() % 2 == 0 { v } else { -v };
                }
                total > 0
            })
            .collect()
    }
}

/// The frozen set after a layer: the window's cells and every cell's tree.
pub(super) struct Grid {
    pub(super) n: usize,
    /// Cells per dimension of the window, and its first cell's index in X's base grid.
    pub(super) per_dim: Vec<usize>,
    pub(super) offset: Vec<usize>,
    /// Per dimension, the window's breakpoints (`per_dim[j] + 1` of them).
    pub(super) breaks: Vec<Vec<f64>>,
    pub(super) cells: Vec<Vec<CNode>>,
    /// Per cell: the largest layer of its `reach` leaves (0 if none).
    pub(super) max_layer: Vec<u32>,
}

impl Grid {
    pub(super) fn cell_box(&self, idx: usize) -> Vec<Interval> {
        let mut r = idx;
        (0..self.n)
            .map(|j| {
                let i = r % self.per_dim[j];
                r /= self.per_dim[j];
                Interval::new(self.breaks[j][i], self.breaks[j][i + 1])
            })
            .collect()
    }

    /// The box `y` lies in the window (outside it nothing is certified).
    pub(super) fn covers(&self, y: &[Interval]) -> bool {
        y.iter()
            .zip(&self.breaks)
            .all(|(v, br)| br[0] <= v.lo && v.hi <= br[br.len() - 1])
    }

    /// Index range (inclusive) of the cells whose closed boxes meet `[lo, hi]` along `j`.
    pub(super) fn range(&self, j: usize, y: Interval) -> Option<(usize, usize)> {
        let br = &self.breaks[j];
        let k = self.per_dim[j];
        if y.hi < br[0] || y.lo > br[k] {
            return None;
        }
        // First cell whose upper end reaches y.lo, last cell whose lower end is below y.hi.
        let first = br[1..].partition_point(|&h| h < y.lo).min(k - 1);
        let last = br[..k].partition_point(|&l| l <= y.hi).saturating_sub(1);
        (first <= last).then_some((first, last))
    }

    /// The cells whose closed boxes meet `y`, in index order (the tests' oracle for
    /// `HullRanges`).
    #[cfg(test)]
    pub(super) fn cells_meeting(&self, y: &[Interval]) -> Vec<usize> {
        let mut out = Vec::new();
        self.each_cell_meeting(y, |c| {
            out.push(c);
            true
        });
        out
    }

    /// Call `visit(cell)` for the cells whose closed boxes meet `y`, in index order; stops early
    /// when `visit` returns false (and then returns false). No allocation up to 16 dimensions.
    pub(super) fn each_cell_meeting(
        &self,
        y: &[Interval],
        mut visit: impl FnMut(usize) -> bool,
    ) -> bool {
        let n = self.n;
        let (mut rbuf, mut cbuf) = ([(0usize, 0usize); 16], [0usize; 16]);
        let (mut rheap, mut cheap) = (Vec::new(), Vec::new());
        let (ranges, cur): (&mut [(usize, usize)], &mut [usize]) = if n <= 16 {
            (&mut rbuf[..n], &mut cbuf[..n])
        } else {
            rheap.resize(n, (0, 0));
            cheap.resize(n, 0);
            (&mut rheap, &mut cheap)
        };
        for (j, v) in y.iter().enumerate() {
            match self.range(j, *v) {
                Some(r) => ranges[j] = r,
                None => return true,
            }
        }
        for (c, r) in cur.iter_mut().zip(ranges.iter()) {
            *c = r.0;
        }
        loop {
            let mut idx = 0;
            let mut stride = 1;
            for (c, k) in cur.iter().zip(&self.per_dim) {
                idx += c * stride;
                stride *= k;
            }
            if !visit(idx) {
                return false;
            }
            let mut j = 0;
            loop {
                if j == n {
                    return true;
                }
                if cur[j] < ranges[j].1 {
                    cur[j] += 1;
                    break;
                }
                cur[j] = ranges[j].0;
                j += 1;
            }
        }
    }

    /// Call `visit(leaf, box)` for every leaf of cell `c` whose closed box meets `y`; stops early
    /// when `visit` returns false (and then returns false). The boxes of the pending nodes live
    /// in one stack of frames (no allocation per node: this is the extension's inner loop).
    /// `since`: only subtrees with a `reach` leaf of at least that layer (0: all).
    pub(super) fn leaves_meeting(
        &self,
        c: usize,
        y: &[Interval],
        since: u32,
        mut visit: impl FnMut(&CLeaf, &[Interval]) -> bool,
    ) -> bool {
        let n = self.n;
        let nodes = &self.cells[c];
        let mut frames = self.cell_box(c);
        if !meets(&frames, y) {
            return true;
        }
        let mut pending = vec![0usize];
        let mut parent: Vec<Interval> = Vec::with_capacity(n);
        while let Some(i) = pending.pop() {
            let off = pending.len() * n;
            match &nodes[i] {
                CNode::Leaf(l) => {
                    if !visit(l, &frames[off..off + n]) {
                        return false;
                    }
                    frames.truncate(off);
                }
                CNode::Split { newest, .. } if *newest < since => frames.truncate(off),
                CNode::Split { dim, lo, hi, .. } => {
                    let d = *dim;
                    parent.clear();
                    parent.extend_from_slice(&frames[off..off + n]);
                    frames.truncate(off);
                    let m = split_point(parent[d].lo, parent[d].hi)
                        .expect("the tree was built by valid splits");
                    // The parent meets y: a child does iff its side along `d` does.
                    if m <= y[d].hi && y[d].lo <= parent[d].hi {
                        frames.extend_from_slice(&parent);
                        frames[off + d].lo = m;
                        pending.push(*hi);
                    }
                    if parent[d].lo <= y[d].hi && y[d].lo <= m {
                        let o = pending.len() * n;
                        frames.extend_from_slice(&parent);
                        frames[o + d].hi = m;
                        pending.push(*lo);
                    }
                }
            }
        }
        true
    }

    /// The cell containing the point `x` (the lowest index on a shared face), if any.
    pub(super) fn cell_of(&self, x: &[f64]) -> Option<usize> {
        let mut idx = 0;
        let mut stride = 1;
        for ((br, &v), &k) in self.breaks.iter().zip(x).zip(&self.per_dim) {
            if !(v >= br[0] && v <= br[k]) {
                return None;
            }
            idx += br[1..].partition_point(|&h| h < v).min(k - 1) * stride;
            stride *= k;
        }
        Some(idx)
    }

    /// The leaf containing the point `x` (the first found), if any.
    pub(super) fn leaf_at(&self, x: &[f64]) -> Option<&CLeaf> {
        let c = self.cell_of(x)?;
        let nodes = &self.cells[c];
        let mut i = 0;
        let mut b = self.cell_box(c);
        loop {
            match &nodes[i] {
                CNode::Leaf(l) => return Some(l),
                CNode::Split { dim, lo, hi, .. } => {
                    let m = split_point(b[*dim].lo, b[*dim].hi)?;
                    if x[*dim] <= m {
                        i = *lo;
                        b[*dim].hi = m;
                    } else {
                        i = *hi;
                        b[*dim].lo = m;
                    }
                }
            }
        }
    }

    pub(super) fn has_none(&self, c: usize) -> bool {
        self.cells[c]
            .iter()
            .any(|n| matches!(n, CNode::Leaf(l) if l.kind == LeafKind::None))
    }
}
