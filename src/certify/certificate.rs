//! Assembling the certificate of `certs/SCHEMA.md` from the proved conditions: per-condition
//! summaries, the list of unproved regions, the model hash, writing the file. Guarantee: the
//! summaries are computed from the partitions themselves (counts, statuses), never from run
//! facts, so they agree with what the checker recounts.

use crate::bnb::{BnbNode, Outcome, Verdict};
use crate::error::CliError;
use crate::interval::Interval;
use crate::schema::{Certificate, ConditionSummary, LeafKind, ModelFile, Node, Partition};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;

/// A region the certifier could not prove (the schema's record).
pub use crate::schema::UnprovedRegion as Unproved;

/// At most this many unproved boxes per condition are listed (the most level-limiting first);
/// the count of the rest is reported.
pub const MAX_LISTED: usize = 100;

fn failures<W>(out: &Outcome<W>) -> Vec<(Vec<Interval>, &Verdict<W>)> {
    out.partition_nodes
        .iter()
        .filter_map(|n| match n {
            BnbNode::Leaf { lo, hi, verdict } if verdict.is_failure() => Some((
                lo.iter()
                    .zip(hi)
                    .map(|(a, b)| Interval::new(*a, *b))
                    .collect(),
                verdict,
            )),
            _ => None,
        })
        .collect()
}

/// Record the failing leaves of a pass; returns the least ω lower bound among them (`inf` if
/// none): the level must go strictly below it. With `refuted_at_point` a refuted leaf counts at
/// its point (listed as the degenerate box `[x, x]`, bound `ω(x)`), not over its box: "no input
/// works at `x`" only forces the level below `ω(x)`, while the rest of a wide box may still be
/// provable at a level above the box's lower bound. That is a hint for a pass that is not the
/// last: the last pass's tree is written at the shrunk level, where each failing leaf must be
/// excluded whole, so there the box bound is used. With `skip_time_cut` the leaves the clock cut
/// off are neither listed nor counted (a pass that is not the last chooses its next level
/// without them, `Problem::c4_record`); every listed box still forces the level below it.
pub fn record_failures<W>(
    net: &super::net::StateNet,
    out: &Outcome<W>,
    condition: &str,
    list: &mut Vec<Unproved>,
    refuted_at_point: bool,
    skip_time_cut: bool,
) -> f64 {
    let mut least = f64::INFINITY;
    for (b, v) in failures(out) {
        if skip_time_cut && matches!(v, Verdict::Unknown(why) if why == crate::bnb::TIME_LIMIT) {
            continue;
        }
        let b = match v {
            Verdict::Refuted { point, .. } if refuted_at_point => {
                point.iter().map(|&x| Interval::point(x)).collect()
            }
            _ => b,
        };
        let lo = net.bounds(&b).lo;
        least = least.min(lo);
        list.push(Unproved {
            condition: condition.into(),
            lo: b.iter().map(|i| i.lo).collect(),
            hi: b.iter().map(|i| i.hi).collect(),
            kind: v.kind().expect("a failure is a leaf"),
            why: why_of(v),
            forced_level: lo,
        });
    }
    least
}

/// Keep, per condition, the `MAX_LISTED / 2` most level-limiting boxes (lowest forced level, of
/// any kind: these are the ones that set the certified level), then fill up to `MAX_LISTED` with
/// the most level-limiting refuted boxes, then with the rest; listed by forced level, in a
/// deterministic order.
pub fn trim_unproved(mut list: Vec<Unproved>) -> Vec<Unproved> {
    let key = |a: &Unproved, b: &Unproved| {
        a.condition
            .cmp(&b.condition)
            .then(a.forced_level.total_cmp(&b.forced_level))
            .then((b.kind == LeafKind::Refuted).cmp(&(a.kind == LeafKind::Refuted)))
            .then(
                a.lo.iter()
                    .zip(&b.lo)
                    .map(|(x, y)| x.total_cmp(y))
                    .find(|o| o.is_ne())
                    .unwrap_or(std::cmp::Ordering::Equal),
            )
    };
    list.sort_by(key);
    let mut out = Vec::new();
    let mut by_cond: BTreeMap<String, Vec<Unproved>> = BTreeMap::new();
    for u in list {
        by_cond.entry(u.condition.clone()).or_default().push(u);
    }
    for (_, all) in by_cond {
        let (head, rest) = all.split_at(all.len().min(MAX_LISTED / 2));
        let mut keep: Vec<Unproved> = head.to_vec();
        let room = MAX_LISTED - keep.len();
        let (refuted, other): (Vec<&Unproved>, Vec<&Unproved>) =
            rest.iter().partition(|u| u.kind == LeafKind::Refuted);
        keep.extend(refuted.into_iter().chain(other).take(room).cloned());
        keep.sort_by(key);
        out.extend(keep);
    }
    out
}

fn why_of<W>(v: &Verdict<W>) -> String {
    match v {
        Verdict::Unknown(w) => w.clone(),
        Verdict::Refuted { why, .. } => why.clone(),
        _ => String::new(),
    }
}

/// Counts per leaf kind in a partition.
pub fn leaf_counts(p: &Partition) -> BTreeMap<LeafKind, u64> {
    let mut m = BTreeMap::new();
    for n in &p.nodes {
        if let Node::Leaf(l) = n {
            *m.entry(l.t).or_insert(0) += 1;
        }
    }
    m
}

/// The summary of one condition, counted from its partition (SCHEMA.md "Summary": `proved`
/// counts `proved`, `local`, `in_d` and `reach` leaves, `excluded` also counts C5's `none`).
pub fn condition_summary(p: &Partition, target: f64, certified: f64) -> ConditionSummary {
    let c = leaf_counts(p);
    let get = |k: LeafKind| c.get(&k).copied().unwrap_or(0);
    let status = if get(LeafKind::Refuted) > 0 {
        "refuted"
    } else if get(LeafKind::Unknown) > 0 {
        "partial"
    } else {
        "proved"
    };
    ConditionSummary {
        status: status.into(),
        proved: get(LeafKind::Proved)
            + get(LeafKind::Local)
            + get(LeafKind::InD)
            + get(LeafKind::Reach),
        excluded: get(LeafKind::Excluded) + get(LeafKind::None),
        unknown: get(LeafKind::Unknown),
        refuted: get(LeafKind::Refuted),
        target_level: target,
        certified_level: certified,
    }
}

/// SHA-256 (hex) of the compact JSON serialization of the model, as SCHEMA.md defines it.
pub fn model_hash(model: &ModelFile) -> String {
    let bytes = serde_json::to_vec(model).expect("model serializes");
    let d = Sha256::digest(&bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Write a certificate as compact JSON (floats read back bit for bit).
pub fn write_certificate(cert: &Certificate, path: &std::path::Path) -> Result<(), CliError> {
    let text = serde_json::to_string(cert).expect("certificate serializes");
    crate::error::write_atomic(path, text)
}
