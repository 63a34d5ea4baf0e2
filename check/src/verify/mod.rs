//! Certificate verification: `check(&Certificate) -> Report` re-verifies every claim of a
//! certificate from its raw data, in the order of certs/SCHEMA.md ("Checker order"), one step per
//! file, and names the first claim that fails. Guarantee: `accepted` is true only if every step
//! passed in the checker's own outward-rounded arithmetic, so the theorem in `Report::theorem`
//! holds.
//!
//! Steps: (1) `input.rs`: formats, schema versions, every number finite, the model hash;
//! (2) `theorem.rs`: the system, the theorem's requirements, `P ≻ 0`, the fixed-point proof of the
//! centre box, the network's shapes; (3) `trees.rs`: every partition and the region checks;
//! (4) `local.rs`: C1's local argument and the ellipsoidal input bound; (5) `leaves.rs` (C1–C4 and
//! the unproved regions) and `extension.rs` (C5); (6) `summary.rs`: counts, statuses, volume
//! bounds and the theorem in words. `ctx.rs` holds the prepared data and the enclosures several
//! steps share. Hints (`m`) never make a check pass: all bounds are always available.

mod ctx;
mod extension;
mod input;
mod leaves;
mod local;
mod matrix;
mod summary;
mod theorem;
mod trees;

pub use input::{check_file, model_sha256};

use crate::interval::I;
use crate::schema::Certificate;
use std::collections::BTreeMap;
use std::time::Instant;

/// The outcome of a check.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub accepted: bool,
    /// The first failing item, precisely named.
    pub failure: Option<String>,
    /// What was verified, in words with numbers (in check order).
    pub facts: Vec<String>,
    /// The theorem in words (only when accepted).
    pub theorem: Option<String>,
    /// Leaf counts per condition and per bound that proved them; wall-clock seconds.
    pub stats: BTreeMap<String, f64>,
    /// What does not change the verdict but should be read, e.g. a certificate written by a newer
    /// tool than this checker (`crate::version`); the command lines print these on stderr.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl Report {
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// Human-readable text: ACCEPTED with the theorem, or REJECTED with the failing item.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        if self.accepted {
            s.push_str("ACCEPTED\n");
            if let Some(t) = &self.theorem {
                s.push_str(t);
                s.push('\n');
            }
            s.push_str("Verified:\n");
        } else {
            s.push_str("REJECTED\n");
            if let Some(f) = &self.failure {
                s.push_str(f);
                s.push('\n');
            }
            if !self.facts.is_empty() {
                s.push_str("Verified before the failure:\n");
            }
        }
        for f in &self.facts {
            s.push_str("  - ");
            s.push_str(f);
            s.push('\n');
        }
        s
    }

    /// A rejection before any fact was verified.
    pub(crate) fn rejected(failure: String) -> Report {
        Report {
            accepted: false,
            failure: Some(failure),
            facts: vec![],
            theorem: None,
            stats: BTreeMap::new(),
            warnings: vec![],
        }
    }
}

/// Check a certificate held in memory.
pub fn check(cert: &Certificate) -> Report {
    let t0 = Instant::now();
    let mut facts = Vec::new();
    let mut stats = BTreeMap::new();
    let res = run(cert, &mut facts, &mut stats);
    stats.insert("seconds".into(), t0.elapsed().as_secs_f64());
    match res {
        Ok(words) => Report {
            accepted: true,
            failure: None,
            facts,
            theorem: Some(words),
            stats,
            warnings: vec![],
        },
        Err(msg) => Report {
            accepted: false,
            failure: Some(msg),
            facts,
            theorem: None,
            stats,
            warnings: vec![],
        },
    }
}

/// The step sequence; the first `Err` is the report's failure.
fn run(
    cert: &Certificate,
    facts: &mut Vec<String>,
    stats: &mut BTreeMap<String, f64>,
) -> Result<String, String> {
    input::check(cert, facts)?; // (1)
    let mut ctx = theorem::check(cert, facts)?; // (2)
    let trees = trees::check(cert, &ctx, facts)?; // (3)
    local::check(cert, &mut ctx, facts)?; // (4)
    matrix::check(cert, &mut ctx, facts)?; // (4b) C2's matrix argument
    leaves::check(&ctx, &trees, facts, stats)?; // (5) C1–C4
    if let Some(c5) = &trees.c5 {
        extension::check(&ctx, c5, facts, stats)?; // (5) C5
    }
    leaves::check_unproved(cert, &ctx, facts)?; // (5) unproved regions
    summary::check(cert, &ctx, &trees, facts) // (6)
}

pub(crate) fn fmt_vec(v: &[f64]) -> String {
    let s: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
    format!("[{}]", s.join(", "))
}

pub(crate) fn fmt_box(b: &[I]) -> String {
    let s: Vec<String> = b.iter().map(|x| format!("[{}, {}]", x.lo, x.hi)).collect();
    s.join(" × ")
}

pub(crate) fn to_box(v: &[[f64; 2]]) -> Vec<I> {
    v.iter().map(|p| I { lo: p[0], hi: p[1] }).collect()
}

/// `a ⊆ b` componentwise (NaN fails).
pub(crate) fn box_subset(a: &[I], b: &[I]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.subset_of(*y))
}
