//! Condition C5, the backward-reachable extension of the certified set `D` (DESIGN.md): layers of
//! boxes, each with one witness input that, held for `s ≤ hold` steps (`s = 1` by default), keeps
//! the whole box in `X` and maps it into `D` or into boxes of lower layers, so `D⁺ = D ∪ layers`
//! is steered into `D` in at most `Σ_k (longest hold of layer k)` steps.
//! Guarantees: a box joins layer `k` only when the SCHEMA.md rule of a `reach` leaf holds in
//! outward-rounded interval arithmetic, with the slack of `slack.rs`, against the set as it was
//! after layer `k − 1` (layers are computed synchronously, boxes in a fixed order: the result is
//! identical for any thread count); `in_d` leaves are proved inside `D`. The learned `ω` only
//! ranks the witness candidates (the paper's greedy controller), it proves nothing by itself.
//!
//! Layout: `X` is cut into a uniform base grid of cells by midpoint bisection (the top of the C5
//! tree); the extension works on the cells of a window `Z ⊆ X` (`window.rs`; all of X by
//! default), the rest of X is `none` and an image leaving `Z` fails. Each cell holds its own
//! small bisection tree, refined only where boxes join. A layer only revisits the frontier:
//! cells whose image hull (`f^j(cell, U)` for `j ≤ hold`) meets a cell that changed in the
//! previous layer.
//! A failed search keeps its splits (a later search starts at the boxes that failed instead of
//! re-exploring their parents); where no proof rests on them they are merged back when the
//! partition is written.

use super::held::Witness;
use super::net::StateNet;
use super::slack;
use crate::bnb::split_point;
use crate::interval::{volume_down, Interval};
use crate::quadratic::Quadratic;
use crate::schema::{ExtensionSummary, Leaf, LeafKind, Node, Partition};
use crate::system::System;
use rayon::prelude::*;
use std::time::{Duration, Instant};

static JOINS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
static REACHES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Whether the time limit (an instant; `None`: none) has passed.
fn past(deadline: Option<Instant>) -> bool {
    deadline.is_some_and(|d| Instant::now() > d)
}

/// What the extension needs from the rest of the certificate.
pub struct ExtensionProblem<'a> {
    pub sys: &'a System,
    pub nu: &'a Quadratic,
    pub net: &'a StateNet,
    /// `D = {ν ≤ c2} ∪ {ω ≤ ω2}`.
    pub c2: f64,
    pub omega2: f64,
    /// `ω2` lies below a sound lower bound of `ω` on X: `{ω ≤ ω2}` is empty, `D = E_c2`, and the
    /// in-`D` tests skip the network (its bounds could not pass there).
    pub omega_empty: bool,
    /// Witness candidates (a grid of `U`; the single empty input without inputs).
    pub candidates: Vec<Vec<f64>>,
    /// The cells of the base grid the extension works on (`window.base` splits per dimension);
    /// further splits per dimension inside a cell.
    pub window: super::window::Window,
    pub refine: usize,
    /// Refine in stages: converge at these depths (each below `refine`, ascending) first, then
    /// at `refine`. A stage ends when no frontier box joins; the next one re-classifies the
    /// undecided boxes deeper and searches every `none` box again at its depth. Most layers
    /// then run on coarse boxes, and only the final frontier is searched at the finest depth.
    pub stages: Vec<usize>,
    pub max_layers: usize,
    pub tries: usize,
    /// The longest hold of a witness (1: one step). A box that no witness maps into the set in
    /// one step may join when a witness held for `s ≤ hold` steps does, every image in `X`: the
    /// displacement grows `s`-fold while the box's enclosure widens more slowly.
    pub hold: usize,
    /// The model's policy as one more candidate (SCHEMA.md "The policy"), applied at every step
    /// of a hold of up to `policy_hold` steps.
    pub policy: Option<&'a crate::policy::Policy>,
    pub policy_hold: usize,
    pub time_limit: Option<Duration>,
    /// The memory budget as tree nodes over all cells: checked after every layer, so the
    /// extension stops (keeping every proved layer) before it outgrows it by more than a layer.
    pub max_nodes: u64,
}

/// A leaf of a cell's tree.
#[derive(Clone, Debug, PartialEq)]
struct CLeaf {
    kind: LeafKind,
    /// The layer of a `reach` leaf (0 for `in_d`).
    layer: u32,
    u: Option<Vec<f64>>,
    /// The witness of a `reach` leaf is the policy (then `u` is `None`).
    policy: bool,
    /// The steps the witness of a `reach` leaf is held (1 otherwise).
    hold: u32,
    /// A `none` leaf proved disjoint from `D` (`ν_lo > c2` and `ω_lo > ω2` on it): no piece of
    /// it can pass the in-`D` test, so an image meeting it fails at once.
    outside: bool,
    /// A `none` leaf: the layer of its last search (0: never searched). A later search can only
    /// gain where its image hull meets boxes that joined since.
    tried: u32,
}

impl CLeaf {
    fn none() -> CLeaf {
        Self::unreached(false)
    }
    fn unreached(outside: bool) -> CLeaf {
        Self::searched(outside, 0)
    }
    fn searched(outside: bool, tried: u32) -> CLeaf {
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
    fn in_d() -> CLeaf {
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
    fn serves(&self, k: u32) -> bool {
        match self.kind {
            LeafKind::InD => true,
            LeafKind::Reach => self.layer < k,
            _ => false,
        }
    }
}

/// A node of a cell's tree (an arena; the root is node 0).
#[derive(Clone, Debug, PartialEq)]
enum CNode {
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
fn stamp(nodes: &mut [CNode]) {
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
enum Sub {
    Leaf(CLeaf),
    Split(usize, Box<Sub>, Box<Sub>),
}

impl Sub {
    fn is_none(&self) -> bool {
        matches!(self, Sub::Leaf(l) if l.kind == LeafKind::None)
    }
    fn is_outside(&self) -> bool {
        matches!(self, Sub::Leaf(l) if l.kind == LeafKind::None && l.outside)
    }
    fn gained(&self) -> bool {
        match self {
            Sub::Leaf(l) => l.kind != LeafKind::None,
            Sub::Split(_, a, b) => a.gained() || b.gained(),
        }
    }
}

/// Per box, what does not change from layer to layer about its centre's images under the
/// candidates: `ω` there, computed the first time a ranking needs it. A failed box is searched
/// again in later layers (most searches are), and without this every search would evaluate the
/// network once per candidate. Only a hint for the ranking is stored, as pure values (so the
/// result does not depend on which thread stored what); bounded by a number of entries.
struct CentreMemo {
    shards: Vec<std::sync::Mutex<std::collections::HashMap<Vec<u64>, Scores>>>,
    per_shard: usize,
    candidates: usize,
}

/// `ω` at the centre's image per candidate, as f64 bits; `UNKNOWN` until computed.
type Scores = std::sync::Arc<[std::sync::atomic::AtomicU64]>;

/// A NaN payload no evaluation produces (a network's NaN is the canonical one).
const UNKNOWN: u64 = 0x7ff4_0000_0000_0001;

impl CentreMemo {
    fn new(capacity: u64, candidates: usize) -> CentreMemo {
        let shards = 64;
        CentreMemo {
            shards: (0..shards).map(|_| Default::default()).collect(),
            per_shard: (capacity / shards as u64).max(1) as usize,
            candidates,
        }
    }

    /// The scores of box `b` (a fresh, unstored set when the memo is full).
    fn scores(&self, b: &[Interval]) -> Scores {
        let fresh = || -> Scores {
            (0..self.candidates)
                .map(|_| std::sync::atomic::AtomicU64::new(UNKNOWN))
                .collect()
        };
        // The key on the stack up to 16 dimensions (allocated only when stored).
        let mut buf = [0u64; 32];
        let heap: Vec<u64>;
        let key: &[u64] = if b.len() <= 16 {
            for (k, x) in buf.chunks_exact_mut(2).zip(b) {
                k[0] = x.lo.to_bits();
                k[1] = x.hi.to_bits();
            }
            &buf[..2 * b.len()]
        } else {
            heap = b
                .iter()
                .flat_map(|x| [x.lo.to_bits(), x.hi.to_bits()])
                .collect();
            &heap
        };
        let h = key.iter().fold(0xcbf2_9ce4_8422_2325u64, |a, &v| {
            (a ^ v).wrapping_mul(0x100_0000_01b3)
        });
        let shard = &self.shards[(h >> 58) as usize % self.shards.len()];
        let Ok(mut m) = shard.lock() else {
            return fresh();
        };
        if let Some(v) = m.get(key) {
            return v.clone();
        }
        let v = fresh();
        if m.len() < self.per_shard {
            m.insert(key.to_vec(), v.clone());
        }
        v
    }
}

/// The result: the partition of `X` and its facts.
pub struct ExtensionResult {
    pub partition: Partition,
    pub layers: u32,
    pub summary: ExtensionSummary,
    /// `Σ vol` of `in_d` and `reach` leaves, and of those with `ν_lo > c2` (downward rounded).
    pub volume: f64,
    pub volume_outside_ellipsoid: f64,
    /// The same sums over `in_d` leaves alone (a bound on `vol(D)`).
    pub in_d_volume: f64,
    pub in_d_volume_outside_ellipsoid: f64,
    pub leaves: u64,
    pub seconds: f64,
}

/// Breakpoints of `levels` midpoint bisections of `[lo, hi]` (by the SCHEMA.md rule).
pub(super) fn breakpoints(lo: f64, hi: f64, levels: usize) -> Vec<f64> {
    fn rec(lo: f64, hi: f64, levels: usize, out: &mut Vec<f64>) {
        if levels == 0 {
            out.push(hi);
            return;
        }
        let m = 0.5 * (lo + hi);
        rec(lo, m, levels - 1, out);
        rec(m, hi, levels - 1, out);
    }
    let mut out = vec![lo];
    rec(lo, hi, levels, &mut out);
    out
}

fn meets(a: &[Interval], b: &[Interval]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.lo <= y.hi && y.lo <= x.hi)
}

fn inside(a: &[Interval], b: &[Interval]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.subset_of(y))
}

fn halves(b: &[Interval], d: usize) -> Option<(Vec<Interval>, Vec<Interval>)> {
    let m = split_point(b[d].lo, b[d].hi)?;
    let mut lo = b.to_vec();
    let mut hi = b.to_vec();
    lo[d].hi = m;
    hi[d].lo = m;
    Some((lo, hi))
}

impl<'a> ExtensionProblem<'a> {
    fn n(&self) -> usize {
        self.sys.n
    }

    /// The box lies in `D`: `ν_hi ≤ c2` or `ω_hi ≤ ω2` (with the level slack).
    fn in_d(&self, b: &[Interval]) -> bool {
        slack::at_most(self.nu.bound(b).hi, self.c2)
            || !self.omega_empty
                && self
                    .net
                    .upper_at_most(b, |w| slack::at_most(w, self.omega2))
    }

    /// The point lies in `D` (f64: a hint of which proof can succeed).
    fn centre_in_d(&self, c: &[f64]) -> bool {
        self.nu.eval(c) <= self.c2 || !self.omega_empty && self.net.eval(c) <= self.omega2
    }

    /// The box lies outside `D` for sure (`ν_lo > c2` and `ω_lo > ω2`).
    fn outside_d(&self, b: &[Interval]) -> bool {
        slack::above(self.nu.bound(b).lo, self.c2)
            && (self.omega_empty || self.net.lower_passes(b, |w| slack::above(w, self.omega2)))
    }

    /// The hull of the images `f^j(b, U)` for `j = 1..=hold` (interval iterates over all of U,
    /// each clipped to X before the next step: a hold keeps every state in X); `None` when not
    /// finite. With `hold = 1` it is the one-step image hull `f(b, U)`.
    fn hull(&self, b: &[Interval]) -> Option<Vec<Interval>> {
        let n = self.n();
        let mut y = vec![Interval::ZERO; n];
        self.sys.step_interval(b, &self.sys.input_box, &mut y);
        if !y.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut h = y.clone();
        let mut x = y.clone();
        for _ in 1..self.hold {
            for (xi, d) in x.iter_mut().zip(&self.sys.domain) {
                match xi.intersect(d) {
                    Some(v) => *xi = v,
                    None => return Some(h),
                }
            }
            self.sys.step_interval(&x, &self.sys.input_box, &mut y);
            if !y.iter().all(|v| v.is_finite()) {
                // Longer holds from here cannot be bounded: the frontier misses them (failing
                // to search is always safe).
                return Some(h);
            }
            for (a, v) in h.iter_mut().zip(&y) {
                *a = Interval::new(a.lo.min(v.lo), a.hi.max(v.hi));
            }
            x.copy_from_slice(&y);
        }
        // The policy's own enclosures (tighter than the iterates over all of U, which after
        // tens of steps cover X): only they decide whether the policy candidate passes.
        if let Some(p) = self.policy {
            let mut finite = true;
            super::held::images(self.sys, Witness::Policy(p), b, self.policy_hold, |_, y| {
                for (a, v) in h.iter_mut().zip(y) {
                    *a = Interval::new(a.lo.min(v.lo), a.hi.max(v.hi));
                }
                true
            });
            finite &= h.iter().all(|v| v.is_finite());
            if !finite {
                return None;
            }
        }
        Some(h)
    }

    /// The candidates: the constant inputs, then the policy (index `candidates.len()`).
    fn candidate_count(&self) -> usize {
        self.candidates.len() + self.policy.is_some() as usize
    }

    fn witness(&self, i: usize) -> Witness<'_> {
        match self.candidates.get(i) {
            Some(u) => Witness::Const(u),
            None => Witness::Policy(self.policy.expect("the policy candidate")),
        }
    }

    /// The longest hold of candidate `i`.
    fn holds_of(&self, i: usize) -> usize {
        if i < self.candidates.len() {
            self.hold
        } else {
            self.policy_hold
        }
    }

    /// The memo slot of candidate `i` at hold `s` (from 0).
    fn slot(&self, i: usize, s: usize) -> usize {
        if i < self.candidates.len() {
            i * self.hold + s
        } else {
            self.candidates.len() * self.hold + s
        }
    }

    /// Memo slots in all.
    fn slots(&self) -> usize {
        self.candidates.len() * self.hold + self.policy.map_or(0, |_| self.policy_hold)
    }

    /// One closed-loop step of a point under candidate `i` (f64).
    fn step_point(&self, i: usize, x: &[f64], y: &mut [f64]) {
        match self.witness(i) {
            Witness::Const(u) => self.sys.step(x, u, y),
            Witness::Policy(p) => self.sys.step(x, &p.eval(x), y),
        }
    }

    /// Split dimension: the widest relative to `X` (first on ties).
    fn split_dim(&self, b: &[Interval]) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for (j, (x, d)) in b.iter().zip(&self.sys.domain).enumerate() {
            if split_point(x.lo, x.hi).is_none() {
                continue;
            }
            let w = (x.hi - x.lo) / (d.hi - d.lo);
            if best.is_none_or(|(_, bw)| w > bw) {
                best = Some((j, w));
            }
        }
        best.map(|(j, _)| j)
    }
}

/// Per cell of the window, the index ranges (inclusive, per dimension) of the cells its one-step
/// image hull over all of U meets; `None` where the hull is not finite or misses the window.
/// The frontier of a layer is then the cells whose ranges hold a changed cell, found with an
/// n-dimensional prefix sum of the changed cells: memory linear in the cells, `2^n` terms per
/// query, the same set as the explicit lists of pairs it replaces.
struct HullRanges {
    n: usize,
    ranges: Vec<Option<Vec<(usize, usize)>>>,
}

impl HullRanges {
    fn of(grid: &Grid, hull: impl Fn(usize) -> Vec<Interval> + Sync) -> HullRanges {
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
    fn meeting(&self, per_dim: &[usize], changed: &[bool]) -> Vec<usize> {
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
struct Grid {
    n: usize,
    /// Cells per dimension of the window, and its first cell's index in X's base grid.
    per_dim: Vec<usize>,
    offset: Vec<usize>,
    /// Per dimension, the window's breakpoints (`per_dim[j] + 1` of them).
    breaks: Vec<Vec<f64>>,
    cells: Vec<Vec<CNode>>,
    /// Per cell: the largest layer of its `reach` leaves (0 if none).
    max_layer: Vec<u32>,
}

impl Grid {
    fn cell_box(&self, idx: usize) -> Vec<Interval> {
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
    fn covers(&self, y: &[Interval]) -> bool {
        y.iter()
            .zip(&self.breaks)
            .all(|(v, br)| br[0] <= v.lo && v.hi <= br[br.len() - 1])
    }

    /// Index range (inclusive) of the cells whose closed boxes meet `[lo, hi]` along `j`.
    fn range(&self, j: usize, y: Interval) -> Option<(usize, usize)> {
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
    fn cells_meeting(&self, y: &[Interval]) -> Vec<usize> {
        let mut out = Vec::new();
        self.each_cell_meeting(y, |c| {
            out.push(c);
            true
        });
        out
    }

    /// Call `visit(cell)` for the cells whose closed boxes meet `y`, in index order; stops early
    /// when `visit` returns false (and then returns false). No allocation up to 16 dimensions.
    fn each_cell_meeting(&self, y: &[Interval], mut visit: impl FnMut(usize) -> bool) -> bool {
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
    fn leaves_meeting(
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
    fn cell_of(&self, x: &[f64]) -> Option<usize> {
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
    fn leaf_at(&self, x: &[f64]) -> Option<&CLeaf> {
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

    fn has_none(&self, c: usize) -> bool {
        self.cells[c]
            .iter()
            .any(|n| matches!(n, CNode::Leaf(l) if l.kind == LeafKind::None))
    }
}

/// Whether a search changed anything in a cell (a joined box or a recorded failed search).
fn searched_any(before: &[CNode], after: &[CNode]) -> bool {
    before != after
}

/// A cell's tree with every subtree of `none` leaves proved outside `D` merged into one `none`
/// leaf. Failed searches keep their splits while the extension runs, so that a later search
/// starts at the boxes that failed instead of re-exploring their parents; the partition does not
/// need them where no proof used them. Only outside leaves are merged: an image meeting one fails
/// at once, so no `reach` proof rests on them, while a piece of an image proved inside `D` in an
/// undecided leaf may not be provable in a merged, larger one (the checker redoes the pieces
/// against the written leaves).
fn compact(nodes: &[CNode]) -> Vec<CNode> {
    fn all_none(nodes: &[CNode], i: usize) -> bool {
        match &nodes[i] {
            CNode::Leaf(l) => l.kind == LeafKind::None && l.outside,
            CNode::Split { lo, hi, .. } => all_none(nodes, *lo) && all_none(nodes, *hi),
        }
    }
    fn rebuild(nodes: &[CNode], i: usize, out: &mut Vec<CNode>) -> usize {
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
fn graft(nodes: &mut Vec<CNode>, at: usize, sub: Sub) {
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

impl<'a> ExtensionProblem<'a> {
    /// Layer 0: which parts of a cell lie in `D` (bisected where the cell straddles `D`'s
    /// boundary, down to the refinement depth).
    fn classify(&self, b: &[Interval], depth: usize, max: usize) -> Sub {
        // The centre tells which proof can succeed: a box with its centre in D cannot be
        // outside D, one with its centre outside cannot be inside (f64 hints; the proofs are
        // the interval tests).
        let c: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let centre_in = self.centre_in_d(&c);
        if centre_in && self.in_d(b) {
            return Sub::Leaf(CLeaf::in_d());
        }
        if !centre_in && self.outside_d(b) {
            return Sub::Leaf(CLeaf::unreached(true));
        }
        if depth >= max {
            return Sub::Leaf(CLeaf::none());
        }
        let Some(d) = self.split_dim(b) else {
            return Sub::Leaf(CLeaf::none());
        };
        let (l, h) = halves(b, d).expect("split_dim checked");
        let sl = self.classify(&l, depth + 1, max);
        let sh = self.classify(&h, depth + 1, max);
        if sl.is_none() && sh.is_none() {
            Sub::Leaf(CLeaf::unreached(sl.is_outside() && sh.is_outside()))
        } else {
            Sub::Split(d, Box::new(sl), Box::new(sh))
        }
    }

    /// Candidate witnesses for box `b`, best first, each with the holds `s` (bit `s − 1`) at
    /// which the centre's `s`-step image is certified (an image containing an uncertified point
    /// cannot pass), by the greedy rule (least `ω` there, over those holds); `None` when no
    /// candidate maps the centre or a corner into the certified set (the box is not worth
    /// splitting either).
    fn ranked(
        &self,
        grid: &Grid,
        memo: &CentreMemo,
        b: &[Interval],
        k: u32,
        corners: bool,
    ) -> Option<Vec<(usize, u64)>> {
        let n = self.n();
        let c: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let mut y = vec![0.0; n];
        let mut x = vec![0.0; n];
        let scores = memo.scores(b);
        let omega_at = |i: usize, y: &[f64]| {
            use std::sync::atomic::Ordering::Relaxed;
            let known = scores[i].load(Relaxed);
            if known != UNKNOWN {
                return f64::from_bits(known);
            }
            let w = self.net.eval(y);
            scores[i].store(w.to_bits(), Relaxed);
            w
        };
        let mut scored: Vec<(f64, usize, u64)> = Vec::with_capacity(self.candidate_count());
        for i in 0..self.candidate_count() {
            x.copy_from_slice(&c);
            let (mut best, mut mask) = (f64::INFINITY, 0u64);
            for s in 0..self.holds_of(i) {
                self.step_point(i, &x, &mut y);
                if !self.sys.in_domain(&y) {
                    break;
                }
                std::mem::swap(&mut x, &mut y);
                // The network is evaluated only where it decides or ranks: not for an image in
                // a box proved outside D that has not joined (it cannot be served).
                let served = self.nu.eval(&x) <= self.c2
                    || match grid.leaf_at(&x) {
                        Some(l) if l.serves(k) => true,
                        Some(l) if l.kind == LeafKind::None && l.outside => continue,
                        _ => false,
                    };
                let w = omega_at(self.slot(i, s), &x);
                if served || w <= self.omega2 {
                    mask |= 1 << s;
                    best = best.min(w);
                }
            }
            if mask != 0 {
                // The policy goes first: it adapts to the state along the hold.
                let key = if i < self.candidates.len() {
                    best
                } else {
                    f64::NEG_INFINITY
                };
                scored.push((key, i, mask));
            }
        }
        if scored.is_empty() {
            if !corners {
                return None;
            }
            // A corner that reaches the set keeps the box worth splitting.
            let corners = 1usize << n.min(6);
            let mut p = vec![0.0; n];
            let reach = (0..corners).any(|mask| {
                for j in 0..n {
                    p[j] = if mask >> j & 1 == 1 { b[j].hi } else { b[j].lo };
                }
                (0..self.candidate_count()).any(|i| {
                    x.copy_from_slice(&p);
                    for _ in 0..self.holds_of(i) {
                        self.step_point(i, &x, &mut y);
                        std::mem::swap(&mut x, &mut y);
                        if !self.sys.in_domain(&x) {
                            return false;
                        }
                        if self.nu.eval(&x) <= self.c2
                            || grid.leaf_at(&x).is_some_and(|l| l.serves(k))
                        {
                            return true;
                        }
                    }
                    false
                })
            });
            if !reach {
                return None;
            }
        }
        scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        Some(scored.into_iter().map(|s| (s.1, s.2)).collect())
    }

    /// The `reach` rule of SCHEMA.md for box `b` and witness `u` held for `s` steps, layer `k`
    /// against `grid`: the least hold among those in `holds` (bit `s − 1`) that passes.
    fn reaches(&self, grid: &Grid, b: &[Interval], w: Witness, k: u32, holds: u64) -> Option<u32> {
        let steps = 64 - holds.leading_zeros() as usize;
        let mut found = None;
        super::held::images(self.sys, w, b, steps, |j, y| {
            // Every state of a hold stays in X.
            if !inside(y, &self.sys.domain) {
                return false;
            }
            if holds >> (j - 1) & 1 == 1 && self.lands(grid, y, k) {
                found = Some(j as u32);
                return false;
            }
            true
        });
        found
    }

    /// The image box `y ⊆ X` lies in `D` or in `reach` leaves of layers below `k` (the tree
    /// query of SCHEMA.md).
    fn lands(&self, grid: &Grid, y: &[Interval], k: u32) -> bool {
        REACHES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        // Outside the window nothing is certified (and no cell would be visited).
        if !grid.covers(y) {
            return false;
        }
        // The cheap verdicts first: a leaf disjoint from D that the image meets fails it; only
        // then the pieces in other uncertified leaves get the (costly) in-D bound.
        // The pieces one after another, `n` intervals each (one allocation, not one per piece).
        let n = self.n();
        let mut pieces: Vec<Interval> = Vec::new();
        let cheap_ok = grid.each_cell_meeting(y, |c| {
            grid.leaves_meeting(c, y, 0, |leaf, lb| {
                if leaf.serves(k) {
                    return true;
                }
                if leaf.kind == LeafKind::None && leaf.outside {
                    return false;
                }
                pieces.extend(y.iter().zip(lb).map(|(a, l)| a.intersect(l).unwrap_or(*a)));
                true
            })
        });
        // A piece whose centre lies outside D (f64) cannot be proved inside it: fail before the
        // bound (failing is always safe).
        let mut c = vec![0.0; n];
        cheap_ok
            && pieces.chunks_exact(n).all(|p| {
                for (m, x) in c.iter_mut().zip(p) {
                    *m = x.mid();
                }
                self.centre_in_d(&c) && self.in_d(p)
            })
    }

    /// Try to make box `b` (at `depth` splits inside its cell) join layer `k`, bisecting down to
    /// `max` where the whole box cannot.
    /// `outside`: `b` is known to be disjoint from `D` (kept on the leaves it leaves behind);
    /// `since`: `b` already failed a search at that layer (0: never searched), so only the parts
    /// whose image hull meets boxes joined since can gain (the others would fail again).
    #[allow(clippy::too_many_arguments)]
    fn join(
        &self,
        grid: &Grid,
        memo: &CentreMemo,
        b: &[Interval],
        depth: usize,
        max: usize,
        k: u32,
        outside: bool,
        since: u32,
        deadline: Option<Instant>,
    ) -> Sub {
        let none = || Sub::Leaf(CLeaf::searched(outside, k));
        // Past the time limit nothing more is searched (a `none` leaf claims nothing).
        if past(deadline) || (since > 0 && !self.fresh(grid, b, since)) {
            return none();
        }
        JOINS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let Some(order) = self.ranked(grid, memo, b, k, depth < max) else {
            return none();
        };

        let tries = self.tries + self.policy.is_some() as usize;
        for &(i, holds) in order.iter().take(tries) {
            let w = self.witness(i);
            if let Some(hold) = self.reaches(grid, b, w, k, holds) {
                let (u, policy) = match w {
                    Witness::Const(u) => ((!u.is_empty()).then(|| u.to_vec()), false),
                    Witness::Policy(_) => (None, true),
                };
                return Sub::Leaf(CLeaf {
                    kind: LeafKind::Reach,
                    layer: k,
                    u,
                    policy,
                    hold,
                    outside: false,
                    tried: 0,
                });
            }
        }
        if depth >= max {
            return none();
        }
        let Some(d) = self.split_dim(b) else {
            return none();
        };
        let (l, h) = halves(b, d).expect("split_dim checked");
        let sl = self.join(grid, memo, &l, depth + 1, max, k, outside, since, deadline);
        let sh = self.join(grid, memo, &h, depth + 1, max, k, outside, since, deadline);
        // Kept split even when both halves failed: their next searches start there. Up to three
        // dimensions only: a failed box keeps up to `2^(refine·n)` leaves, and on the 4-D chain
        // (refine 2) the kept splits filled a 16 MiB budget before layer 2 (measured).
        if sl.is_none() && sh.is_none() && self.n() > 3 {
            none()
        } else {
            Sub::Split(d, Box::new(sl), Box::new(sh))
        }
    }

    /// Whether the image hull (over all inputs and holds, `hull`) meets a box that joined at
    /// layer `since` or later: otherwise a search of `b` now sees the same set as its failed
    /// search at `since` and fails again. (Testing each candidate's image `f(b, u)` instead
    /// prunes nothing more on the paper's 3-D system, measured, at several times the cost.)
    fn fresh(&self, grid: &Grid, b: &[Interval], since: u32) -> bool {
        let Some(y) = self.hull(b) else {
            return true;
        };
        !grid.each_cell_meeting(&y, |c| {
            grid.max_layer[c] < since
                || grid.leaves_meeting(c, &y, since, |l, _| {
                    !(l.kind == LeafKind::Reach && l.layer >= since)
                })
        })
    }

    /// Every `none` leaf of cell `c` that may gain tries to join layer `k`; the new tree if
    /// anything joined.
    fn grow_cell(
        &self,
        grid: &Grid,
        memo: &CentreMemo,
        c: usize,
        max: usize,
        k: u32,
        deadline: Option<Instant>,
    ) -> Option<Vec<CNode>> {
        if past(deadline) {
            return None;
        }
        let mut nodes = grid.cells[c].clone();
        let mut stack = vec![(0usize, grid.cell_box(c), 0usize)];
        let mut todo = Vec::new();
        while let Some((i, b, depth)) = stack.pop() {
            match &nodes[i] {
                CNode::Leaf(l) if l.kind == LeafKind::None => {
                    todo.push((i, b, depth, l.outside, l.tried))
                }
                CNode::Leaf(_) => {}
                CNode::Split { dim, lo, hi, .. } => {
                    let (bl, bh) = halves(&b, *dim).expect("valid split");
                    stack.push((*hi, bh, depth + 1));
                    stack.push((*lo, bl, depth + 1));
                }
            }
        }
        let mut gained = false;
        for (i, b, depth, outside, tried) in todo {
            let sub = self.join(grid, memo, &b, depth, max, k, outside, tried, deadline);
            // A failed search still records its layer (the next one prunes against it).
            gained |= sub.gained();
            graft(&mut nodes, i, sub);
        }
        if gained {
            stamp(&mut nodes);
        }
        (gained || searched_any(&grid.cells[c], &nodes)).then_some(nodes)
    }

    /// The start of a deeper stage: undecided boxes (neither in `D` nor proved outside it) are
    /// classified down to the new depth `max`, and every `none` box counts as never searched
    /// (its failed searches were at the old depth). Returns the cells to take as changed: all.
    fn deepen(&self, grid: &mut Grid, max: usize) -> Vec<bool> {
        let cells: Vec<Vec<CNode>> = (0..grid.cells.len())
            .into_par_iter()
            .map(|c| {
                let mut nodes = grid.cells[c].clone();
                let mut stack = vec![(0usize, grid.cell_box(c), 0usize)];
                let mut todo = Vec::new();
                while let Some((i, b, depth)) = stack.pop() {
                    match &mut nodes[i] {
                        CNode::Leaf(l) if l.kind == LeafKind::None => {
                            l.tried = 0;
                            if !l.outside && depth < max {
                                todo.push((i, b, depth));
                            }
                        }
                        CNode::Leaf(_) => {}
                        CNode::Split { dim, lo, hi, .. } => {
                            let (bl, bh) = halves(&b, *dim).expect("valid split");
                            stack.push((*hi, bh, depth + 1));
                            stack.push((*lo, bl, depth + 1));
                        }
                    }
                }
                for (i, b, depth) in todo {
                    let sub = self.classify(&b, depth, max);
                    if sub.gained() {
                        graft(&mut nodes, i, sub);
                    }
                }
                nodes
            })
            .collect();
        grid.cells = cells;
        vec![true; grid.cells.len()]
    }

    /// Run the extension: layer 0 (`in_d`), then layers until nothing joins or a limit is hit.
    pub fn run(&self, progress: Option<&indicatif::ProgressBar>) -> ExtensionResult {
        let t0 = Instant::now();
        // Checked per chunk of layer 0, per cell and per box of every layer, so the extension
        // ends on its share of the run's budget even when one layer would take minutes.
        let deadline = self.time_limit.map(|t| t0 + t);
        let n = self.n();
        let mut depths = self
            .stages
            .iter()
            .copied()
            .filter(|&r| r < self.refine)
            .chain([self.refine])
            .map(|r| r * n);
        let mut max = depths.next().expect("at least the final depth");
        let w = &self.window;
        let breaks: Vec<Vec<f64>> = self
            .sys
            .domain
            .iter()
            .zip(&w.cells)
            .map(|(d, &(f, c))| breakpoints(d.lo, d.hi, w.base)[f..=f + c].to_vec())
            .collect();
        let per_dim: Vec<usize> = w.cells.iter().map(|c| c.1).collect();
        let total = per_dim.iter().product();
        let mut grid = Grid {
            n,
            per_dim,
            offset: w.cells.iter().map(|c| c.0).collect(),
            breaks,
            cells: vec![vec![CNode::Leaf(CLeaf::none())]; total],
            max_layer: vec![0; total],
        };
        // Layer 0, in fixed chunks of cells with the node budget checked after each (near ∂D a
        // cell classifies into up to 2^(refine·n) leaves: in 6-D layer 0 alone can outgrow the
        // budget). Cells past a cut stay one unsearched `none` leaf (claiming nothing) and the
        // extension stops after layer 0; the chunks do not depend on the thread count.
        const CHUNK: usize = 4096;
        let mut classified: Vec<Vec<CNode>> = Vec::with_capacity(total);
        let mut used = 0u64;
        let mut cut = false;
        let mut out_of_time = false;
        let beat = crate::progress::heartbeat("C5 layer 0");
        for start in (0..total).step_by(CHUNK) {
            let end = (start + CHUNK).min(total);
            if !cut && past(deadline) {
                cut = true;
                out_of_time = true;
            }
            if cut {
                classified.extend((start..end).map(|_| vec![CNode::Leaf(CLeaf::none())]));
                continue;
            }
            let part: Vec<Vec<CNode>> = (start..end)
                .into_par_iter()
                .map(|c| {
                    let mut nodes = vec![CNode::Leaf(CLeaf::none())];
                    graft(&mut nodes, 0, self.classify(&grid.cell_box(c), 0, max));
                    nodes
                })
                .collect();
            used += part.iter().map(|c| c.len() as u64).sum::<u64>();
            classified.extend(part);
            cut = used + (total - end) as u64 > self.max_nodes;
        }
        drop(beat);
        grid.cells = classified;
        let t_layer0 = t0.elapsed().as_secs_f64();
        if out_of_time {
            crate::progress::line(
                "C5: time limit reached in layer 0; the cells not classified claim nothing and no layer is searched",
            );
            return self.finish(grid, Vec::new(), "time limit (layer 0)".to_string(), t0);
        }
        if cut {
            crate::progress::line(&format!(
                "C5: memory budget reached in layer 0 ({used} tree nodes of {} allowed, {total} cells); no layer is searched",
                self.max_nodes
            ));
            let stop = "memory budget (layer 0)".to_string();
            return self.finish(grid, Vec::new(), stop, t0);
        }
        let mut changed: Vec<bool> = (0..total)
            .map(|c| {
                grid.cells[c]
                    .iter()
                    .any(|n| matches!(n, CNode::Leaf(l) if l.kind == LeafKind::InD))
            })
            .collect();
        // Which cells' one-step images (over all of U) can meet each cell: index ranges per
        // cell, not lists of pairs (in 6-D a cell's hull meets thousands of cells: the lists of
        // the PVTOL's 1.7 M-cell window filled 24 GB and the kernel killed the run, measured).
        // With the policy's held images a hull costs up to `policy_hold` closed-loop steps, so
        // over a large window this takes minutes: a heartbeat, and past the time limit the
        // unbounded hull (it only prunes the search, which then stops at once).
        let beat = crate::progress::heartbeat("C5 image hulls");
        let hulls = HullRanges::of(&grid, |c| {
            let everywhere = || vec![Interval::new(f64::NEG_INFINITY, f64::INFINITY); n];
            if past(deadline) {
                return everywhere();
            }
            self.hull(&grid.cell_box(c)).unwrap_or_else(everywhere)
        });
        drop(beat);
        let mut per_layer: Vec<u64> = Vec::new();
        let mut stop = String::from("no frontier box joined");
        // An eighth of the memory budget (the nodes take the rest).
        let scores = self.slots();
        let entry = (8 * scores + 16 * n + 128) as u64;
        let memo = CentreMemo::new(
            self.max_nodes
                .saturating_mul(crate::settings::bytes_per_leaf(n))
                / 8
                / entry,
            scores,
        );
        let mut k = 1u32;
        while k as usize <= self.max_layers {
            if past(deadline) {
                stop = "time limit".into();
                crate::progress::line(&format!(
                    "C5: time limit reached before layer {k}; the layers proved so far are kept"
                ));
                break;
            }
            if grid.cells.iter().map(|c| c.len() as u64).sum::<u64>() > self.max_nodes {
                stop = "memory budget".into();
                crate::progress::line(&format!(
                    "C5: memory budget reached before layer {k}; the layers proved so far are kept"
                ));
                break;
            }
            // A layer can take minutes: a line every 10 s while it runs.
            let beat = crate::progress::heartbeat(&format!("C5 layer {k}"));
            let frontier: Vec<usize> = hulls
                .meeting(&grid.per_dim, &changed)
                .into_iter()
                .filter(|&c| grid.has_none(c))
                .collect();
            let results: Vec<(usize, Option<Vec<CNode>>)> = frontier
                .par_iter()
                .map(|&c| (c, self.grow_cell(&grid, &memo, c, max, k, deadline)))
                .collect();
            drop(beat);
            changed = vec![false; total];
            let mut joined = 0u64;
            for (c, nodes) in results {
                if let Some(nodes) = nodes {
                    let new = nodes
                        .iter()
                        .filter(|n| matches!(n, CNode::Leaf(l) if l.kind == LeafKind::Reach && l.layer == k))
                        .count() as u64;
                    grid.cells[c] = nodes;
                    if new > 0 {
                        joined += new;
                        changed[c] = true;
                        grid.max_layer[c] = k;
                    }
                }
            }
            if std::env::var_os("DOSVERIFY_DEBUG").is_some() {
                eprintln!(
                    "C5 layer {k}: {} frontier cells, {joined} joined, {:.2}s, joins {}, reaches {}",
                    frontier.len(),
                    t0.elapsed().as_secs_f64(),
                    JOINS.load(std::sync::atomic::Ordering::Relaxed),
                    REACHES.load(std::sync::atomic::Ordering::Relaxed)
                );
            }
            if past(deadline) {
                // The layer was cut: what joined is kept (each join is proved on its own).
                if joined > 0 {
                    per_layer.push(joined);
                }
                stop = "time limit".into();
                crate::progress::line(&format!(
                    "C5: time limit reached in layer {k}; {joined} boxes had joined it, the layers proved so far are kept"
                ));
                break;
            }
            // Nothing joined (or no frontier was left): the stage has converged; the next,
            // deeper one starts at the same layer, or the extension ends.
            if joined == 0 {
                match depths.next() {
                    Some(_) if past(deadline) => {
                        stop = "time limit".into();
                        break;
                    }
                    Some(d) => {
                        // Deepening re-classifies every undecided box and can take minutes.
                        if let Some(p) = progress {
                            let msg = format!(
                                "  C5: converged at refine {} after layer {}, {:.1} s; \
                                 going on at refine {}",
                                max / n,
                                k - 1,
                                t0.elapsed().as_secs_f64(),
                                d / n
                            );
                            p.suspend(|| crate::progress::line(&msg));
                        }
                        max = d;
                        changed = self.deepen(&mut grid, max);
                        continue;
                    }
                    None => break,
                }
            }
            per_layer.push(joined);
            if let Some(p) = progress {
                let msg = format!(
                    "C5 layer {k}: {} frontier cells, {joined} boxes joined",
                    frontier.len()
                );
                // Without a terminal the spinner is invisible: every tenth layer as a line.
                if k % 10 == 1 && !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
                    crate::progress::line(&format!("  {msg}, {:.1} s", t0.elapsed().as_secs_f64()));
                }
                p.set_message(msg);
                p.set_position(k as u64);
            }
            if k as usize == self.max_layers {
                stop = "layer limit".into();
            }
            k += 1;
        }
        if std::env::var_os("DOSVERIFY_DEBUG").is_some() {
            eprintln!(
                "C5: layer 0 {t_layer0:.2}s, total {:.2}s, joins {}, reaches {}",
                t0.elapsed().as_secs_f64(),
                JOINS.load(std::sync::atomic::Ordering::Relaxed),
                REACHES.load(std::sync::atomic::Ordering::Relaxed)
            );
        }
        self.finish(grid, per_layer, stop, t0)
    }

    /// The partition of `X`: the base grid's splits (dimensions in turn), then each cell's tree.
    fn finish(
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
                        nodes.push(Node::Leaf(Leaf {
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
                nodes.push(Node::Leaf(Leaf::bare(LeafKind::None)));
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn breakpoints_follow_the_bisection_rule() {
        let b = breakpoints(-1.0, 1.0, 3);
        assert_eq!(b, vec![-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0]);
        let b = breakpoints(0.1, 0.7, 2);
        assert_eq!(b.len(), 5);
        assert_eq!(b[2], 0.5 * (0.1 + 0.7));
    }

    #[test]
    fn compaction_merges_only_subtrees_proved_outside() {
        let split = |lo, hi| CNode::Split {
            dim: 0,
            lo,
            hi,
            newest: 0,
        };
        let out = || CNode::Leaf(CLeaf::unreached(true));
        let undecided = || CNode::Leaf(CLeaf::none());
        // Root split: an all-outside subtree (merged) and a subtree with an undecided leaf (kept,
        // a proof may rest on its pieces).
        let nodes = vec![
            split(1, 2),
            split(3, 4),
            split(5, 6),
            out(),
            out(),
            out(),
            undecided(),
        ];
        let c = compact(&nodes);
        assert_eq!(c.len(), 5, "{c:?}");
        assert!(matches!(&c[1], CNode::Leaf(l) if l.kind == LeafKind::None && l.outside));
        assert!(matches!(&c[2], CNode::Split { .. }));
        // A reach leaf keeps its path.
        let mut nodes = nodes;
        nodes[3] = CNode::Leaf(CLeaf {
            kind: LeafKind::Reach,
            layer: 3,
            ..CLeaf::none()
        });
        stamp(&mut nodes);
        assert!(matches!(nodes[0], CNode::Split { newest: 3, .. }));
        assert!(matches!(nodes[2], CNode::Split { newest: 0, .. }));
        assert_eq!(compact(&nodes).len(), 7);
    }

    #[test]
    fn hull_ranges_find_the_frontier_of_the_explicit_lists() {
        // Random grids in 1–4 dimensions, random hulls (some missing the window, some not
        // finite) and random changed cells: the prefix-sum frontier is the set the explicit
        // lists of pairs give (`cells_meeting`, the old construction).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut compared, mut found) = (0usize, 0usize);
        for _ in 0..300 {
            let n = rng.gen_range(1..=4);
            let per_dim: Vec<usize> = (0..n).map(|_| rng.gen_range(1..=6)).collect();
            let total: usize = per_dim.iter().product();
            let g = Grid {
                n,
                breaks: per_dim
                    .iter()
                    .map(|&k| (0..=k).map(|i| i as f64 / k as f64).collect())
                    .collect(),
                per_dim,
                offset: vec![0; n],
                cells: vec![vec![CNode::Leaf(CLeaf::none())]; total],
                max_layer: vec![0; total],
            };
            let hulls: Vec<Vec<Interval>> = (0..total)
                .map(|_| {
                    (0..n)
                        .map(|_| {
                            if rng.gen_bool(0.02) {
                                return Interval::new(f64::NEG_INFINITY, 0.5);
                            }
                            let a = rng.gen_range(-0.3..1.3);
                            let w = rng.gen_range(0.0..0.6);
                            Interval::new(a, a + w)
                        })
                        .collect()
                })
                .collect();
            let p = rng.gen_range(0.0..0.3);
            let changed: Vec<bool> = (0..total).map(|_| rng.gen_bool(p)).collect();
            let mut want: Vec<usize> = (0..total)
                .filter(|&c| {
                    let h = &hulls[c];
                    h.iter().all(|v| v.is_finite())
                        && g.cells_meeting(h).iter().any(|&m| changed[m])
                })
                .collect();
            want.sort_unstable();
            let got = HullRanges::of(&g, |c| hulls[c].clone()).meeting(&g.per_dim, &changed);
            assert_eq!(got, want);
            compared += total;
            found += want.len();
        }
        // Not vacuous: many cells compared, and both verdicts occur often.
        assert!(
            compared > 5_000 && found > 500 && found < compared - 500,
            "{compared} {found}"
        );
    }

    #[test]
    fn cell_ranges_cover_closed_boxes() {
        let g = Grid {
            n: 2,
            per_dim: vec![4, 4],
            offset: vec![0, 0],
            breaks: vec![breakpoints(0.0, 1.0, 2), breakpoints(0.0, 1.0, 2)],
            cells: vec![vec![CNode::Leaf(CLeaf::none())]; 16],
            max_layer: vec![0; 16],
        };
        // A box touching the boundary 0.5 meets both neighbours.
        let y = [Interval::new(0.3, 0.5), Interval::new(0.0, 0.1)];
        assert_eq!(g.cells_meeting(&y), vec![1, 2]);
        let y = [Interval::new(0.9, 2.0), Interval::new(0.6, 0.6)];
        assert_eq!(g.cells_meeting(&y), vec![4 * 2 + 3]);
        assert!(g
            .cells_meeting(&[Interval::new(1.5, 2.0), Interval::new(0.0, 1.0)])
            .is_empty());
    }
}
