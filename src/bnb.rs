//! Generic branch-and-bound over boxes: a `Condition` assesses a box (excluded, local, proved,
//! refuted, unknown, or "split me"), the engine bisects at exactly `0.5*(lo+hi)` (the rule of
//! `certs/SCHEMA.md`) until every leaf is decided or the budget runs out, and returns the tree in
//! preorder (lower half first). Guarantees: the leaves cover the region exactly; with no time
//! limit the output is identical for any thread count (recursion by `rayon::join`, results
//! concatenated in tree order); a box that still wants to split at `max_depth` becomes
//! `Unknown("depth limit")`. A tree can also be built in pieces for sharding: `top` (the nodes
//! above a cut depth and the boxes at it), `solve_units` (the subtrees of some of those boxes,
//! possibly in another process) and `splice`, which rebuild exactly `solve`'s node list (same
//! decision per box, `step`). The engine claims nothing itself: a leaf is as sound as the
//! `Condition` that judged it.

use crate::interval::{self, Interval};
pub use crate::schema::Method;
use crate::schema::{Leaf, LeafKind, Node, Partition};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// What a condition says about one box.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Verdict<W> {
    /// The box lies outside the set where the condition is asked (leaf `"excluded"`).
    Excluded,
    /// As `Excluded`, shown only with the CROWN slopes `α` of one end of `ω` (hex, leaf `al`
    /// for the lower end, `au` for the upper one: SCHEMA.md).
    ExcludedBySlopes { lower: bool, hex: String },
    /// The box lies inside the local region (leaf `"local"`, C1 only).
    Local,
    /// The condition holds on the whole box.
    Proved {
        witness: Option<W>,
        /// The bound that proved it (a hint written to the certificate).
        method: Method,
        /// C4: the CROWN slopes (hex) of the composed bound that proved it, of the lower end of
        /// `ω` over the box and of its upper end over the image (leaf `al`, `au`: SCHEMA.md).
        slopes: Option<Box<(String, String)>>,
    },
    /// Cannot decide: bisect along the given dimension (or the widest one).
    Split(Option<usize>),
    /// Give up on this box (with a reason).
    Unknown(String),
    /// Proved violation at `point`.
    Refuted { point: Vec<f64>, why: String },
}

impl<W> Verdict<W> {
    /// The leaf kind written to certificates (`None` for `Split`, which is not a leaf).
    pub fn kind(&self) -> Option<LeafKind> {
        Some(match self {
            Verdict::Excluded | Verdict::ExcludedBySlopes { .. } => LeafKind::Excluded,
            Verdict::Local => LeafKind::Local,
            Verdict::Proved { .. } => LeafKind::Proved,
            Verdict::Split(_) => return None,
            Verdict::Unknown(_) => LeafKind::Unknown,
            Verdict::Refuted { .. } => LeafKind::Refuted,
        })
    }
    /// Whether this leaf is a failure (unknown or refuted).
    pub fn is_failure(&self) -> bool {
        matches!(self, Verdict::Unknown(_) | Verdict::Refuted { .. })
    }
}

/// A property of boxes to prove by bisection.
pub trait Condition: Sync {
    type Witness: Clone + Send + Sync;
    /// Judge box `b` (at tree depth `depth`, the root is 0).
    fn assess(&self, b: &[Interval], depth: usize) -> Verdict<Self::Witness>;
    /// The witness as written to `Leaf.u`.
    fn witness_to_json(&self, w: &Self::Witness) -> Vec<f64>;
}

/// The reason of the leaves that a search's time limit cut off (`Verdict::Unknown`).
pub const TIME_LIMIT: &str = "time limit";

/// Limits of one search. `max_depth` is the deterministic budget; a `time_limit` makes the
/// result depend on machine speed and thread count (boxes left when it hits become
/// `Unknown("time limit")`), so it breaks run-to-run identity.
#[derive(Clone, Debug)]
pub struct Budget {
    pub max_depth: usize,
    pub time_limit: Option<Duration>,
    /// Stop at the first unknown or refuted leaf: all boxes not yet assessed become
    /// `Unknown("stopped after a failure")`. Whether the outcome has a failure is still
    /// deterministic (a failure exists iff the full search has one); which leaves are listed is
    /// not. Used by level searches that only need pass/fail.
    pub stop_on_failure: bool,
    /// The memory budget as a number of leaves (see `settings::leaf_budget`): once this many
    /// leaves exist, every box not yet assessed becomes `Unknown("memory budget")`. Like the
    /// time limit, which boxes are cut depends on scheduling; the outcome stays sound.
    pub max_leaves: Option<u64>,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            max_depth: 30,
            time_limit: None,
            stop_on_failure: false,
            max_leaves: None,
        }
    }
}

/// One node of the preorder bisection tree.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum BnbNode<W> {
    /// Bisect along this dimension; the two subtrees follow (lower half first).
    Split(usize),
    /// A leaf box with its verdict (never `Verdict::Split`).
    Leaf {
        lo: Vec<f64>,
        hi: Vec<f64>,
        verdict: Verdict<W>,
    },
}

/// Why the search ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Every leaf decided (proved / excluded / local).
    Complete,
    /// Some leaves unknown (depth limit or condition gave up) or refuted.
    Incomplete,
    /// The time limit turned remaining boxes into unknowns.
    TimeLimit,
    /// `stop_on_failure` cut the search at the first failure.
    StoppedOnFailure,
    /// The leaf (memory) budget turned remaining boxes into unknowns.
    MemoryBudget,
}

/// Counts and volumes of an outcome.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    pub excluded: u64,
    pub local: u64,
    pub proved: u64,
    pub unknown: u64,
    pub refuted: u64,
    pub splits: u64,
    /// Volumes (sums of `volume_down` per leaf).
    pub proved_volume: f64,
    pub excluded_volume: f64,
    pub local_volume: f64,
    pub unknown_volume: f64,
    pub max_depth_reached: usize,
    pub elapsed: Duration,
    pub leaves_per_sec: f64,
}

impl Stats {
    pub fn leaves(&self) -> u64 {
        self.excluded + self.local + self.proved + self.unknown + self.refuted
    }
}

/// The result of `solve`.
#[derive(Clone, Debug)]
pub struct Outcome<W> {
    pub partition_nodes: Vec<BnbNode<W>>,
    pub stats: Stats,
    pub stop: StopReason,
}

impl<W> Outcome<W> {
    /// No unknown or refuted leaf.
    pub fn complete(&self) -> bool {
        self.stop == StopReason::Complete
    }
}

struct Ctx<'a, C: Condition> {
    cond: &'a C,
    budget: &'a Budget,
    start: Instant,
    timed_out: AtomicBool,
    out_of_memory: AtomicBool,
    failed: AtomicBool,
    leaves: AtomicU64,
    progress: Option<&'a indicatif::ProgressBar>,
}

/// Bisection point of `[lo, hi]` per SCHEMA.md; `None` if it does not lie strictly inside.
#[inline]
pub fn split_point(lo: f64, hi: f64) -> Option<f64> {
    let m = 0.5 * (lo + hi);
    (lo < m && m < hi).then_some(m)
}

/// The widest dimension (first on ties) that can still be bisected.
pub fn widest_dim(b: &[Interval]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, x) in b.iter().enumerate() {
        if split_point(x.lo, x.hi).is_none() {
            continue;
        }
        let w = x.hi - x.lo;
        if best.is_none_or(|(_, bw)| w > bw) {
            best = Some((i, w));
        }
    }
    best.map(|(i, _)| i)
}

fn leaf<W>(b: &[Interval], verdict: Verdict<W>) -> BnbNode<W> {
    BnbNode::Leaf {
        lo: b.iter().map(|x| x.lo).collect(),
        hi: b.iter().map(|x| x.hi).collect(),
        verdict,
    }
}

/// What the engine does with one box: bisect it (dimension, lower half, upper half), or make it
/// a leaf with this verdict.
enum Step<W> {
    Split(usize, Vec<Interval>, Vec<Interval>),
    Leaf(Vec<Interval>, Verdict<W>),
}

/// The budget checks, the condition's verdict and the split rule for box `b` at `depth`: the
/// one decision that `rec` (whole trees) and `rec_top` (the top of a sharded tree) share.
#[inline]
fn step<C: Condition>(ctx: &Ctx<C>, b: Vec<Interval>, depth: usize) -> Step<C::Witness> {
    let verdict = if ctx.timed_out.load(Ordering::Relaxed) {
        Verdict::Unknown(TIME_LIMIT.into())
    } else if ctx.budget.stop_on_failure && ctx.failed.load(Ordering::Relaxed) {
        Verdict::Unknown("stopped after a failure".into())
    } else if ctx
        .budget
        .time_limit
        .is_some_and(|t| ctx.start.elapsed() > t)
    {
        ctx.timed_out.store(true, Ordering::Relaxed);
        Verdict::Unknown(TIME_LIMIT.into())
    } else if ctx
        .budget
        .max_leaves
        .is_some_and(|m| ctx.leaves.load(Ordering::Relaxed) >= m)
    {
        ctx.out_of_memory.store(true, Ordering::Relaxed);
        Verdict::Unknown("memory budget".into())
    } else {
        ctx.cond.assess(&b, depth)
    };
    let verdict = match verdict {
        Verdict::Split(pref) => {
            let dim = pref
                .filter(|&d| d < b.len() && split_point(b[d].lo, b[d].hi).is_some())
                .or_else(|| widest_dim(&b));
            match dim {
                Some(d) if depth < ctx.budget.max_depth => {
                    let m = split_point(b[d].lo, b[d].hi).expect("checked");
                    let mut lo_box = b.clone();
                    let mut hi_box = b;
                    lo_box[d].hi = m;
                    hi_box[d].lo = m;
                    return Step::Split(d, lo_box, hi_box);
                }
                Some(_) => Verdict::Unknown("depth limit".into()),
                None => Verdict::Unknown("box too small to bisect".into()),
            }
        }
        v => v,
    };
    Step::Leaf(b, verdict)
}

/// A decided box as a leaf node, counted (leaf budget, progress, the failure flag).
#[inline]
fn leaf_node<C: Condition>(
    ctx: &Ctx<C>,
    b: &[Interval],
    verdict: Verdict<C::Witness>,
) -> BnbNode<C::Witness> {
    if verdict.is_failure() {
        ctx.failed.store(true, Ordering::Relaxed);
    }
    let n = ctx.leaves.fetch_add(1, Ordering::Relaxed);
    if let Some(p) = ctx.progress {
        if n.is_multiple_of(1024) {
            p.set_position(n);
        }
    }
    leaf(b, verdict)
}

fn rec<C: Condition>(ctx: &Ctx<C>, b: Vec<Interval>, depth: usize) -> Vec<BnbNode<C::Witness>> {
    match step(ctx, b, depth) {
        Step::Split(d, lo_box, hi_box) => {
            let (mut l, r) = rayon::join(
                || rec(ctx, lo_box, depth + 1),
                || rec(ctx, hi_box, depth + 1),
            );
            let mut out = Vec::with_capacity(1 + l.len() + r.len());
            out.push(BnbNode::Split(d));
            out.append(&mut l);
            out.extend(r);
            out
        }
        Step::Leaf(b, verdict) => vec![leaf_node(ctx, &b, verdict)],
    }
}

fn context<'a, C: Condition>(
    cond: &'a C,
    budget: &'a Budget,
    progress: Option<&'a indicatif::ProgressBar>,
) -> Ctx<'a, C> {
    Ctx {
        cond,
        budget,
        start: Instant::now(),
        timed_out: AtomicBool::new(false),
        out_of_memory: AtomicBool::new(false),
        failed: AtomicBool::new(false),
        leaves: AtomicU64::new(0),
        progress,
    }
}

/// Why a search ended, from the flags its context raised and its leaves.
fn stop_reason(timed_out: bool, out_of_memory: bool, stopped: bool, stats: &Stats) -> StopReason {
    if timed_out {
        StopReason::TimeLimit
    } else if out_of_memory {
        StopReason::MemoryBudget
    } else if stopped {
        StopReason::StoppedOnFailure
    } else if stats.unknown + stats.refuted > 0 {
        StopReason::Incomplete
    } else {
        StopReason::Complete
    }
}

/// The outcome of a search that ran in `ctx` and produced `nodes`.
fn outcome_of<C: Condition>(ctx: &Ctx<C>, nodes: Vec<BnbNode<C::Witness>>) -> Outcome<C::Witness> {
    let elapsed = ctx.start.elapsed();
    let mut stats = stats_of(&nodes);
    stats.elapsed = elapsed;
    stats.leaves_per_sec = stats.leaves() as f64 / elapsed.as_secs_f64().max(1e-9);
    let stop = stop_reason(
        ctx.timed_out.load(Ordering::Relaxed),
        ctx.out_of_memory.load(Ordering::Relaxed),
        ctx.budget.stop_on_failure && ctx.failed.load(Ordering::Relaxed),
        &stats,
    );
    if let Some(p) = ctx.progress {
        p.set_position(stats.leaves());
    }
    Outcome {
        partition_nodes: nodes,
        stats,
        stop,
    }
}

/// Run branch-and-bound of `cond` over `region` within `budget`.
pub fn solve<C: Condition>(
    cond: &C,
    region: &[Interval],
    budget: &Budget,
    progress: Option<&indicatif::ProgressBar>,
) -> Outcome<C::Witness> {
    let ctx = context(cond, budget, progress);
    let nodes = rec(&ctx, region.to_vec(), 0);
    outcome_of(&ctx, nodes)
}

/// A box at the cut depth of a sharded tree: its subtree is solved apart (`solve_units`) and
/// goes into the top's preorder before `nodes[at]`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Unit {
    pub at: usize,
    pub depth: usize,
    pub region: Vec<Interval>,
}

/// The top of the tree that `solve` would build, cut at a depth: the nodes above the cut in
/// preorder (boxes decided above it are leaves here) and the boxes at the cut (the units).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Top<W> {
    pub nodes: Vec<BnbNode<W>>,
    pub units: Vec<Unit>,
}

fn rec_top<C: Condition>(
    ctx: &Ctx<C>,
    b: Vec<Interval>,
    depth: usize,
    cut: usize,
    top: &mut Top<C::Witness>,
) {
    if depth >= cut {
        top.units.push(Unit {
            at: top.nodes.len(),
            depth,
            region: b,
        });
        return;
    }
    match step(ctx, b, depth) {
        Step::Split(d, lo_box, hi_box) => {
            top.nodes.push(BnbNode::Split(d));
            rec_top(ctx, lo_box, depth + 1, cut, top);
            rec_top(ctx, hi_box, depth + 1, cut, top);
        }
        Step::Leaf(b, verdict) => top.nodes.push(leaf_node(ctx, &b, verdict)),
    }
}

/// The top of `solve(cond, region, budget)`'s tree down to depth `cut` (sequential: at most
/// `2^cut − 1` boxes are assessed). With the subtrees of its units from `solve_units`,
/// `splice` rebuilds exactly the node list of `solve` (no time limit, no budget cut).
pub fn top<C: Condition>(
    cond: &C,
    region: &[Interval],
    budget: &Budget,
    cut: usize,
) -> Top<C::Witness> {
    let ctx = context(cond, budget, None);
    let mut t = Top {
        nodes: Vec::new(),
        units: Vec::new(),
    };
    rec_top(&ctx, region.to_vec(), 0, cut, &mut t);
    t
}

/// Solve the subtrees of `units` (each from its box and depth, in parallel, as `solve` would
/// below the cut) within one budget: the outcome's nodes are the subtrees concatenated in the
/// order of `units`.
pub fn solve_units<C: Condition>(
    cond: &C,
    units: &[&Unit],
    budget: &Budget,
    progress: Option<&indicatif::ProgressBar>,
) -> Outcome<C::Witness> {
    use rayon::prelude::*;
    let ctx = context(cond, budget, progress);
    let trees: Vec<Vec<BnbNode<C::Witness>>> = units
        .par_iter()
        .map(|u| rec(&ctx, u.region.clone(), u.depth))
        .collect();
    outcome_of(&ctx, trees.into_iter().flatten().collect())
}

/// Split a concatenation of complete preorder subtrees into the subtrees (`None` if `nodes` is
/// not such a concatenation).
pub fn split_subtrees<W>(nodes: Vec<BnbNode<W>>) -> Option<Vec<Vec<BnbNode<W>>>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    let mut open = 0usize;
    for n in nodes {
        if cur.is_empty() {
            open = 1;
        }
        match n {
            BnbNode::Split(_) => open += 1,
            BnbNode::Leaf { .. } => open -= 1,
        }
        cur.push(n);
        if open == 0 {
            out.push(std::mem::take(&mut cur));
        }
    }
    cur.is_empty().then_some(out)
}

/// Whether `nodes` is one complete preorder tree over `region` whose leaves carry exactly the
/// boxes the bisection rule gives (a subtree read back from a shard's file is checked so).
pub fn tiles(region: &[Interval], nodes: &[BnbNode<impl Sized>]) -> bool {
    let mut stack = vec![region.to_vec()];
    for (i, n) in nodes.iter().enumerate() {
        let Some(b) = stack.pop() else {
            return false;
        };
        match n {
            BnbNode::Split(d) => {
                let Some(m) = b.get(*d).and_then(|x| split_point(x.lo, x.hi)) else {
                    return false;
                };
                let mut lo_box = b.clone();
                let mut hi_box = b;
                lo_box[*d].hi = m;
                hi_box[*d].lo = m;
                stack.push(hi_box);
                stack.push(lo_box);
            }
            BnbNode::Leaf { lo, hi, verdict } => {
                let same = lo.len() == b.len()
                    && hi.len() == b.len()
                    && b.iter().zip(lo.iter().zip(hi)).all(|(x, (l, h))| {
                        x.lo.to_bits() == l.to_bits() && x.hi.to_bits() == h.to_bits()
                    });
                if !same || verdict.kind().is_none() {
                    return false;
                }
            }
        }
        if stack.is_empty() {
            return i + 1 == nodes.len();
        }
    }
    false
}

/// The tree of `top` with the units' subtrees (`subtrees[j]` for `top.units[j]`) put in place,
/// as the outcome of one search; `memory_cut` says that a budget cut some subtree short.
pub fn splice<W>(top: Top<W>, subtrees: Vec<Vec<BnbNode<W>>>, memory_cut: bool) -> Outcome<W> {
    assert_eq!(top.units.len(), subtrees.len(), "one subtree per unit");
    let total = top.nodes.len() + subtrees.iter().map(Vec::len).sum::<usize>();
    let mut nodes = Vec::with_capacity(total);
    let mut units = top.units.iter().zip(subtrees).peekable();
    for (i, n) in top.nodes.into_iter().enumerate() {
        while let Some((_, t)) = units.next_if(|(u, _)| u.at == i) {
            nodes.extend(t);
        }
        nodes.push(n);
    }
    for (_, t) in units {
        nodes.extend(t);
    }
    let stats = stats_of(&nodes);
    let stop = stop_reason(false, memory_cut, false, &stats);
    Outcome {
        partition_nodes: nodes,
        stats,
        stop,
    }
}

/// Counts, volumes and depth of a preorder node list.
fn stats_of<W>(nodes: &[BnbNode<W>]) -> Stats {
    let mut s = Stats::default();
    // Depth by a stack of pending children counts.
    let mut stack: Vec<u8> = Vec::new();
    for node in nodes {
        let depth = stack.len();
        match node {
            BnbNode::Split(_) => {
                s.splits += 1;
                stack.push(2);
                continue;
            }
            BnbNode::Leaf { lo, hi, verdict } => {
                s.max_depth_reached = s.max_depth_reached.max(depth);
                let b: Vec<Interval> = lo
                    .iter()
                    .zip(hi)
                    .map(|(&l, &h)| Interval::new(l, h))
                    .collect();
                let v = interval::volume_down(&b);
                match verdict {
                    Verdict::Excluded | Verdict::ExcludedBySlopes { .. } => {
                        s.excluded += 1;
                        s.excluded_volume += v;
                    }
                    Verdict::Local => {
                        s.local += 1;
                        s.local_volume += v;
                    }
                    Verdict::Proved { .. } => {
                        s.proved += 1;
                        s.proved_volume += v;
                    }
                    Verdict::Unknown(_) => {
                        s.unknown += 1;
                        s.unknown_volume += v;
                    }
                    Verdict::Refuted { .. } => {
                        s.refuted += 1;
                        s.unknown_volume += v;
                    }
                    Verdict::Split(_) => unreachable!("leaves never carry Split"),
                }
            }
        }
        // A leaf completes one child of each finished ancestor.
        while let Some(top) = stack.last_mut() {
            *top -= 1;
            if *top == 0 {
                stack.pop();
            } else {
                break;
            }
        }
    }
    s
}

/// Convert an outcome to the certificate's `Partition` (leaf kinds and fields per SCHEMA.md).
pub fn to_partition<W>(
    cond: &impl Condition<Witness = W>,
    region: &[Interval],
    out: &Outcome<W>,
) -> Partition {
    to_partition_with(region, out, |w| cond.witness_to_json(w), |_, _, _| {})
}

/// As `to_partition`, with the witness encoding given directly and a hook that may annotate each
/// leaf from its box and verdict (the certifier sets C4's `d` flag this way).
pub fn to_partition_with<W>(
    region: &[Interval],
    out: &Outcome<W>,
    witness: impl Fn(&W) -> Vec<f64>,
    mut tag: impl FnMut(&[Interval], &Verdict<W>, &mut Leaf),
) -> Partition {
    let nodes = out
        .partition_nodes
        .iter()
        .map(|n| match n {
            BnbNode::Split(d) => Node::Split(*d),
            BnbNode::Leaf { lo, hi, verdict } => {
                let mut l = Leaf::bare(verdict.kind().expect("leaves never carry Split"));
                match verdict {
                    Verdict::Proved {
                        witness: w,
                        method,
                        slopes,
                    } => {
                        // An empty witness (a system without inputs) is written as no `u`,
                        // as SCHEMA.md requires.
                        l.u = w.as_ref().map(&witness).filter(|u| !u.is_empty());
                        l.m = Some(*method);
                        if let Some(s) = slopes {
                            l.al = Some(s.0.clone());
                            l.au = Some(s.1.clone());
                        }
                    }
                    Verdict::Unknown(why) => l.why = Some(why.clone()),
                    Verdict::ExcludedBySlopes { lower, hex } => {
                        *if *lower { &mut l.al } else { &mut l.au } = Some(hex.clone());
                    }
                    Verdict::Refuted { point, why } => {
                        l.why = Some(why.clone());
                        l.x = Some(point.clone());
                    }
                    _ => {}
                }
                let b: Vec<Interval> = lo
                    .iter()
                    .zip(hi)
                    .map(|(a, b)| Interval::new(*a, *b))
                    .collect();
                tag(&b, verdict, &mut l);
                Node::leaf(l)
            }
        })
        .collect();
    Partition {
        region: region.iter().map(|x| [x.lo, x.hi]).collect(),
        nodes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::partition::for_each_leaf;

    /// Proves `x² + y² ≥ 0.25` outside the disc, excludes boxes inside radius 0.5.
    struct Ring;
    impl Condition for Ring {
        type Witness = Vec<f64>;
        fn assess(&self, b: &[Interval], _d: usize) -> Verdict<Vec<f64>> {
            let r = b[0].sqr() + b[1].sqr();
            if r.hi < 0.25 {
                Verdict::Excluded
            } else if r.lo > 0.25 {
                Verdict::Proved {
                    witness: Some(vec![b[0].lo]),
                    method: Method::Ibp,
                    slopes: None,
                }
            } else {
                Verdict::Split(None)
            }
        }
        fn witness_to_json(&self, w: &Vec<f64>) -> Vec<f64> {
            w.clone()
        }
    }

    fn region() -> Vec<Interval> {
        vec![Interval::new(-1.0, 1.0), Interval::new(-1.0, 1.0)]
    }

    #[test]
    fn covers_region_and_is_thread_independent() {
        let budget = Budget {
            max_depth: 10,
            ..Budget::default()
        };
        let a = solve(&Ring, &region(), &budget, None);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| solve(&Ring, &region(), &budget, None));
        assert_eq!(a.partition_nodes, b.partition_nodes);
        // Boundary boxes hit the depth limit.
        assert_eq!(a.stop, StopReason::Incomplete);
        assert!(a.stats.unknown > 0 && a.stats.proved > 0 && a.stats.excluded > 0);
        let p = to_partition(&Ring, &region(), &a);
        let mut vol = 0.0;
        let mut count = 0;
        for_each_leaf(&p, |b, _| {
            vol += (b[0].hi - b[0].lo) * (b[1].hi - b[1].lo);
            count += 1;
        })
        .unwrap();
        assert_eq!(count, a.stats.leaves());
        assert!((vol - 4.0).abs() < 1e-12);
        assert_eq!(a.stats.max_depth_reached, 10);
        // Leaves rebuilt from the partition coincide with the engine's boxes.
        let mut boxes = Vec::new();
        for_each_leaf(&p, |b, _| boxes.push(b.to_vec())).unwrap();
        let engine: Vec<Vec<Interval>> = a
            .partition_nodes
            .iter()
            .filter_map(|n| match n {
                BnbNode::Leaf { lo, hi, .. } => Some(
                    lo.iter()
                        .zip(hi)
                        .map(|(&l, &h)| Interval::new(l, h))
                        .collect(),
                ),
                _ => None,
            })
            .collect();
        assert_eq!(boxes, engine);
    }

    #[test]
    fn top_units_and_splice_rebuild_the_tree_of_solve() {
        let budget = Budget {
            max_depth: 10,
            ..Budget::default()
        };
        let whole = solve(&Ring, &region(), &budget, None);
        for cut in [0, 1, 3, 6, 10, 14] {
            let t = top(&Ring, &region(), &budget, cut);
            if cut > 0 && cut < 10 {
                assert!(!t.units.is_empty() && !t.nodes.is_empty(), "cut {cut}");
            }
            // Units solved in two groups (as two shards would), then reassembled.
            let (even, odd): (Vec<&Unit>, Vec<&Unit>) = t.units.iter().partition(|u| u.at % 2 == 0);
            let mut trees = std::collections::BTreeMap::new();
            for group in [&even, &odd] {
                let out = solve_units(&Ring, group, &budget, None);
                let subs = split_subtrees(out.partition_nodes).expect("complete subtrees");
                assert_eq!(subs.len(), group.len());
                for (u, s) in group.iter().zip(subs) {
                    assert!(tiles(&u.region, &s));
                    trees.insert(t.units.iter().position(|v| v == *u).unwrap(), s);
                }
            }
            let subtrees: Vec<_> = trees.into_values().collect();
            let merged = splice(t.clone(), subtrees, false);
            assert_eq!(merged.partition_nodes, whole.partition_nodes, "cut {cut}");
            assert_eq!(merged.stop, whole.stop);
            assert_eq!(merged.stats.leaves(), whole.stats.leaves());
        }
        assert!(tiles(&region(), &whole.partition_nodes));
        let mut broken = whole.partition_nodes.clone();
        broken.pop();
        assert!(!tiles(&region(), &broken));
        assert!(split_subtrees(broken).is_none());
    }

    #[test]
    fn stop_on_failure_and_time_limit() {
        let budget = Budget {
            max_depth: 12,
            stop_on_failure: true,
            ..Budget::default()
        };
        let a = solve(&Ring, &region(), &budget, None);
        assert_eq!(a.stop, StopReason::StoppedOnFailure);
        let budget = Budget {
            max_depth: 40,
            time_limit: Some(Duration::ZERO),
            stop_on_failure: false,
            max_leaves: None,
        };
        let a = solve(&Ring, &region(), &budget, None);
        assert_eq!(a.stop, StopReason::TimeLimit);
        assert_eq!(a.stats.leaves(), 1);
    }

    #[test]
    fn leaf_budget_cuts_the_search_and_keeps_the_region_covered() {
        let full = solve(
            &Ring,
            &region(),
            &Budget {
                max_depth: 14,
                ..Budget::default()
            },
            None,
        );
        let cap = full.stats.leaves() / 10;
        let budget = Budget {
            max_depth: 14,
            max_leaves: Some(cap),
            ..Budget::default()
        };
        let a = solve(&Ring, &region(), &budget, None);
        assert_eq!(a.stop, StopReason::MemoryBudget);
        // Boxes already split when the budget ran out still get their two children: the tree
        // exceeds the cap by at most one leaf per open branch (bounded by the depth per thread).
        assert!(a.stats.leaves() <= cap + 2 * 14 * rayon::current_num_threads() as u64 + 2);
        assert!(a.stats.unknown > 0 && a.stats.proved > 0);
        let p = to_partition(&Ring, &region(), &a);
        let mut vol = 0.0;
        for_each_leaf(&p, |b, _| vol += (b[0].hi - b[0].lo) * (b[1].hi - b[1].lo)).unwrap();
        assert!((vol - 4.0).abs() < 1e-12);
    }
}
