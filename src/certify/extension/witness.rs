//! C5's witness search: the candidates ranked by `ω` at the box centre's images (memoized per
//! box in `CentreMemo`, a hint only), the reach test of one witness held for up to `hold` steps,
//! and the join of a box (bisected while no witness proves it). Guarantee: a box joins layer `k`
//! only when the SCHEMA.md `reach` rule holds in outward-rounded interval arithmetic against the
//! set after layer `k − 1`.

use super::*;

/// Per box, what does not change from layer to layer: `ω` at its centre's images under the
/// candidates, computed the first time a ranking needs it, and its image hull (`hull`), computed
/// the first time a `fresh` test needs it. A failed box is searched again in later layers (most
/// searches are); without this every search would evaluate the network once per candidate, and
/// every `fresh` test would recompute the hull (with the policy, up to `policy_hold` closed-loop
/// images: a fifth of a cart-pole layer, measured). Only pure functions of the box are stored
/// (so the result does not depend on which thread stored what); bounded by a number of entries.
pub(super) struct CentreMemo {
    pub(super) shards: Vec<std::sync::Mutex<std::collections::HashMap<Vec<u64>, Memo>>>,
    pub(super) per_shard: usize,
    pub(super) candidates: usize,
}

/// One box's entry: `ω` at the centre's image per candidate, as f64 bits (`UNKNOWN` until
/// computed), and the image hull once computed.
pub(super) struct BoxMemo {
    pub(super) scores: Box<[std::sync::atomic::AtomicU64]>,
    pub(super) hull: std::sync::OnceLock<Option<Vec<Interval>>>,
}

pub(super) type Memo = std::sync::Arc<BoxMemo>;

/// A NaN payload no evaluation produces (a network's NaN is the canonical one).
pub(super) const UNKNOWN: u64 = 0x7ff4_0000_0000_0001;

impl CentreMemo {
    pub(super) fn new(capacity: u64, candidates: usize) -> CentreMemo {
        let shards = 64;
        CentreMemo {
            shards: (0..shards).map(|_| Default::default()).collect(),
            per_shard: (capacity / shards as u64).max(1) as usize,
            candidates,
        }
    }

    /// The entry of box `b` (a fresh, unstored one when the memo is full).
    pub(super) fn entry(&self, b: &[Interval]) -> Memo {
        let fresh = || -> Memo {
            std::sync::Arc::new(BoxMemo {
                scores: (0..self.candidates)
                    .map(|_| std::sync::atomic::AtomicU64::new(UNKNOWN))
                    .collect(),
                hull: std::sync::OnceLock::new(),
            })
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

impl ExtensionProblem<'_> {
    /// Candidate witnesses for box `b`, best first, each with the holds `s` (bit `s − 1`) at
    /// which the centre's `s`-step image is certified (an image containing an uncertified point
    /// cannot pass), by the greedy rule (least `ω` there, over those holds); `None` when no
    /// candidate maps the centre or a corner into the certified set (the box is not worth
    /// splitting either).
    pub(super) fn ranked(
        &self,
        grid: &Grid,
        entry: &Memo,
        b: &[Interval],
        k: u32,
        corners: bool,
    ) -> Option<Vec<(usize, u64)>> {
        let n = self.n();
        let c: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let mut y = vec![0.0; n];
        let mut x = vec![0.0; n];
        let scores = &entry.scores;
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
    pub(super) fn reaches(
        &self,
        grid: &Grid,
        b: &[Interval],
        w: Witness,
        k: u32,
        holds: u64,
    ) -> Option<u32> {
        let steps = 64 - holds.leading_zeros() as usize;
        let mut found = None;
        crate::certify::held::images(self.sys, w, b, steps, |j, y| {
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
    pub(super) fn lands(&self, grid: &Grid, y: &[Interval], k: u32) -> bool {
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
    pub(super) fn join(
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
        if past(deadline) {
            return none();
        }
        // One memo lookup per box, for both the `fresh` test and the ranking.
        let entry = memo.entry(b);
        if since > 0 && !self.fresh(grid, &entry, b, since) {
            return none();
        }
        JOINS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let Some(order) = self.ranked(grid, &entry, b, k, depth < max) else {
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
}
