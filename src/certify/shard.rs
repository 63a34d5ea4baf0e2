//! Sharded certification for job arrays (Slurm): a **plan** proves C1–C3 and holds C4's next
//! pass with the top of its tree cut at a fixed depth; a **shard** `i/N` solves the subtrees of
//! the units (boxes at the cut) assigned to it; a **merge** splices the subtrees into the top and
//! either finishes the certificate (C4's result, C5, the assembly) or, when the pass failed and
//! `ω2` must shrink, writes the next round's plan. Guarantees: a pass's tree does not depend on N
//! or on the assignment (`bnb::top`, `solve_units` and `splice` rebuild `bnb::solve`'s tree), and
//! the level search advances by the same code as `certify` (`C4Search`, `ShrinkState`), so the
//! merged certificate is byte-identical to the single-process one whenever no memory budget cut
//! a tree short; parts are accepted only for their own plan, complete, once each, with subtrees
//! that tile their units.

use super::{
    certify_finish, C3Result, C4Pass, C4Search, CertifyOutcome, EllipsoidProof, Problem, Unproved,
};
use crate::bnb::{self, BnbNode, Top};
use crate::error::{CliError, InputError};
use crate::schema::ModelFile;
use crate::settings::{BaselineSettings, CertifySettings};
use sha2::{Digest, Sha256};
use std::path::Path;
use std::time::Instant;

pub const PLAN_FORMAT: &str = "dosverify-plan";
pub const PART_FORMAT: &str = "dosverify-part";
/// Version of the plan and part formats (both change together).
pub const SHARD_VERSION: u32 = 1;
/// Depth of the cut between a plan's top tree and its units: at most `2^8 = 256` units, whatever
/// the number of shards, so the tree is the same for any N.
pub const DEFAULT_UNIT_DEPTH: usize = 8;

/// A round of a sharded certification (`dosverify certify MODEL --plan -o plan.json`, or written
/// by `dosverify merge` for the next round).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub format: String,
    pub version: u32,
    pub tool_version: String,
    /// 1 for the plan of `certify --plan`, one more for each plan a merge writes.
    pub round: usize,
    pub model_sha256: String,
    pub model: ModelFile,
    /// The settings as given (flags applied); the defaults that depend on the model are resolved
    /// by every process alike.
    pub certification: CertifySettings,
    pub baseline: BaselineSettings,
    /// C1 and C2, proved by the plan.
    pub ellipsoids: EllipsoidProof,
    /// C3, proved by the plan (all its passes: it is cheap next to C4).
    c3: C3Result,
    /// The failing boxes of C3 (C4's are in `c4`).
    unproved: Vec<Unproved>,
    /// C4's level search before this round's pass.
    c4: C4Search,
    /// This round's pass (`c4`'s next pass).
    pass: C4Pass,
    /// The cut depth of `top`.
    pub unit_depth: usize,
    /// The top of this pass's tree; its units are the shards' work.
    top: Top<Vec<f64>>,
}

/// What one shard proved (`dosverify certify MODEL --plan plan.json --shard i/N -o part_i.json`).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Part {
    pub format: String,
    pub version: u32,
    pub tool_version: String,
    /// SHA-256 of the plan file's bytes.
    pub plan_sha256: String,
    pub round: usize,
    pub shard: usize,
    pub shards: usize,
    /// The units solved (indices into the plan's units, `shard_units`).
    pub units: Vec<usize>,
    /// Their subtrees, concatenated in the order of `units`.
    nodes: Vec<BnbNode<Vec<f64>>>,
    /// The shard's memory budget cut its search short (the rest of its boxes are unknown).
    pub memory_cut: bool,
    /// Run facts (not used by the merge): leaves and seconds of the shard's search.
    pub leaves: u64,
    pub seconds: f64,
}

/// The units of shard `i` of `n` among `units` units: every `n`-th in preorder, starting at `i`
/// (neighbouring boxes, which tend to cost alike, go to different shards).
pub fn shard_units(units: usize, i: usize, n: usize) -> Vec<usize> {
    (i..units).step_by(n.max(1)).collect()
}

/// Parse `i/N` (`0 ≤ i < N`).
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}` is not of the form i/N (e.g. 0/4)"))?;
    let i: usize = a
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: the shard index `{a}` is not a non-negative integer"))?;
    let n: usize = b
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: the shard count `{b}` is not a positive integer"))?;
    if n == 0 {
        return Err(format!("`{s}`: the shard count must be at least 1"));
    }
    if i >= n {
        return Err(format!(
            "`{s}`: the shard index must lie in 0..{n} (shards are numbered from 0, as \
             $SLURM_ARRAY_TASK_ID with --array=0-{})",
            n - 1
        ));
    }
    Ok((i, n))
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// Lower-case hex of a digest.
pub fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Settings a sharded certification cannot reproduce faithfully, as an input error.
fn refuse_unshardable(cs: &CertifySettings, file: &str) -> Result<(), InputError> {
    if cs.time_limit_s.is_some() {
        return Err(InputError::new(
            file,
            "certification.time_limit_s",
            "a time limit makes the trees depend on machine speed and on the schedule, so the \
             shards of a pass would not add up to one tree: remove it (the memory budget and the \
             depth limits are deterministic), or run certify without --plan",
        ));
    }
    Ok(())
}

/// The problem of a plan, with C1/C2 taken from it.
fn problem(plan: &Plan, quiet: bool) -> Result<(Problem<'_>, EllipsoidProof), CliError> {
    let mut pr = Problem::new(&plan.model, &plan.certification, quiet)?;
    let ell = pr.c1_c2(&plan.baseline, Some(&plan.ellipsoids))?;
    Ok((pr, ell))
}

/// The plan of round `round` for C4's search `c4` (its next pass and the pass's top tree).
#[allow(clippy::too_many_arguments)]
fn plan_of(
    pr: &Problem<'_>,
    round: usize,
    bs: &BaselineSettings,
    cs: &CertifySettings,
    ellipsoids: EllipsoidProof,
    c3: C3Result,
    unproved: Vec<Unproved>,
    c4: C4Search,
    unit_depth: usize,
) -> Plan {
    let pass = c4.next_pass();
    let budget = pr.budget(pr.settings.max_depth_c4);
    let top = bnb::top(
        &pr.c4_at(pass.omega1, pass.omega2),
        &pr.region,
        &budget,
        unit_depth,
    );
    Plan {
        format: PLAN_FORMAT.into(),
        version: SHARD_VERSION,
        tool_version: crate::TOOL_VERSION.into(),
        round,
        model_sha256: super::model_hash(pr.model),
        model: pr.model.clone(),
        certification: cs.clone(),
        baseline: bs.clone(),
        ellipsoids,
        c3,
        unproved,
        c4,
        pass,
        unit_depth,
        top,
    }
}

/// Round 1: prove C1–C3 (as `certify` does) and plan C4's first pass.
pub fn make_plan(
    model: &ModelFile,
    cs: &CertifySettings,
    bs: &BaselineSettings,
    unit_depth: usize,
    file: &str,
    quiet: bool,
) -> Result<Plan, CliError> {
    refuse_unshardable(cs, file)?;
    if unit_depth > 20 {
        return Err(InputError::new(
            "command line",
            "--unit-depth",
            format!("{unit_depth} must lie in 0..=20 (at most 2^20 units)"),
        )
        .into());
    }
    let mut pr = Problem::new(model, cs, quiet)?;
    // The margins resolved for the system, as `certify` records them.
    let bs = &bs.resolved(&pr.sys);
    let ell = pr.c1_c2(bs, None)?;
    let c3 = pr.c3(ell.c2);
    let c4 = pr.c4_start(&c3);
    let unproved = std::mem::take(&mut pr.unproved);
    Ok(plan_of(&pr, 1, bs, cs, ell, c3, unproved, c4, unit_depth))
}

/// Write a plan (atomically); returns its SHA-256.
pub fn write_plan(plan: &Plan, path: &Path) -> Result<String, CliError> {
    let bytes = serde_json::to_vec(plan).expect("plan serializes");
    crate::error::write_atomic(path, &bytes)?;
    Ok(sha256_hex(&bytes))
}

/// Read and validate a plan; returns it with its SHA-256.
pub fn read_plan(path: &Path) -> Result<(Plan, String), CliError> {
    let file = path.display().to_string();
    let bytes =
        std::fs::read(path).map_err(|e| InputError::new(&file, "", format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes.clone())
        .map_err(|_| InputError::new(&file, "", "not UTF-8 text"))?;
    let head: serde_json::Value = crate::error::parse_json(&text, &file)?;
    if head.get("format").and_then(|v| v.as_str()) != Some(PLAN_FORMAT) {
        return Err(InputError::new(&file, "format", "not a dosverify plan file").into());
    }
    let plan: Plan = crate::error::parse_json(&text, &file)?;
    let err = |field: &str, m: String| CliError::Input(InputError::new(&file, field, m));
    if plan.version != SHARD_VERSION {
        return Err(err(
            "version",
            format!("version {} (this tool reads {SHARD_VERSION})", plan.version),
        ));
    }
    if plan.tool_version != crate::TOOL_VERSION {
        return Err(err(
            "tool_version",
            format!(
                "made by dosverify {}, this is {}: every round must run the same tool",
                plan.tool_version,
                crate::TOOL_VERSION
            ),
        ));
    }
    if super::model_hash(&plan.model) != plan.model_sha256 {
        return Err(err(
            "model_sha256",
            "does not match the embedded model".into(),
        ));
    }
    plan.certification.validate(&file)?;
    plan.baseline.validate(&file)?;
    refuse_unshardable(&plan.certification, &file)?;
    if plan.pass != plan.c4.next_pass() {
        return Err(err("pass", "is not the next pass of `c4`".into()));
    }
    let units_ok = plan.top.units.windows(2).all(|w| w[0].at <= w[1].at)
        && plan.top.units.iter().all(|u| u.at <= plan.top.nodes.len());
    if !units_ok {
        return Err(err("top.units", "out of order".into()));
    }
    Ok((plan, sha256_hex(&bytes)))
}

/// The model given to a shard must be the plan's.
pub fn check_model(plan: &Plan, model: &ModelFile, model_file: &str) -> Result<(), CliError> {
    if super::model_hash(model) != plan.model_sha256 {
        return Err(InputError::new(
            model_file,
            "",
            format!(
                "is not the model of the plan (model_sha256 {} in the plan)",
                plan.model_sha256
            ),
        )
        .into());
    }
    Ok(())
}

/// One line about the plan's round, for the console.
pub fn describe(plan: &Plan) -> String {
    format!(
        "round {}: {}; {} units at depth {} (top tree {} nodes); C1–C3 proved (c2 = {:.6}, ω1 = {:.6})",
        plan.round,
        plan.pass.message(),
        plan.top.units.len(),
        plan.unit_depth,
        plan.top.nodes.len(),
        plan.ellipsoids.c2,
        plan.c3.omega1
    )
}

/// Run shard `i` of `n` of the plan's pass.
pub fn run_shard(
    plan: &Plan,
    plan_sha256: &str,
    i: usize,
    n: usize,
    quiet: bool,
) -> Result<Part, CliError> {
    let t = Instant::now();
    let (pr, _) = problem(plan, quiet)?;
    let idx = shard_units(plan.top.units.len(), i, n);
    let units: Vec<&bnb::Unit> = idx.iter().map(|&j| &plan.top.units[j]).collect();
    let budget = pr.budget(pr.settings.max_depth_c4);
    let cond = pr.c4_at(plan.pass.omega1, plan.pass.omega2);
    let msg = format!(
        "{}, shard {i}/{n}: {} of {} units",
        plan.pass.message(),
        units.len(),
        plan.top.units.len()
    );
    let out = crate::progress::search(quiet, &msg, |pb| {
        bnb::solve_units(&cond, &units, &budget, pb)
    });
    Ok(Part {
        format: PART_FORMAT.into(),
        version: SHARD_VERSION,
        tool_version: crate::TOOL_VERSION.into(),
        plan_sha256: plan_sha256.into(),
        round: plan.round,
        shard: i,
        shards: n,
        units: idx,
        memory_cut: out.stop == bnb::StopReason::MemoryBudget,
        leaves: out.stats.leaves(),
        nodes: out.partition_nodes,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// Write a part (atomically).
pub fn write_part(part: &Part, path: &Path) -> Result<(), CliError> {
    let bytes = serde_json::to_vec(part).expect("part serializes");
    crate::error::write_atomic(path, bytes)
}

/// Read a part (checked against its plan by `merge`).
pub fn read_part(path: &Path) -> Result<Part, CliError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError::new(&file, "", format!("cannot read: {e}")))?;
    let head: serde_json::Value = crate::error::parse_json(&text, &file)?;
    if head.get("format").and_then(|v| v.as_str()) != Some(PART_FORMAT) {
        return Err(InputError::new(&file, "format", "not a dosverify part file").into());
    }
    let part: Part = crate::error::parse_json(&text, &file)?;
    if part.version != SHARD_VERSION {
        return Err(InputError::new(
            &file,
            "version",
            format!("version {} (this tool reads {SHARD_VERSION})", part.version),
        )
        .into());
    }
    Ok(part)
}

/// What a merge produced.
pub enum Merged {
    /// The pass was clean (or the search is over): the certificate.
    Certificate(Box<CertifyOutcome>),
    /// The pass failed and `ω2` shrinks: the next round's plan.
    NextPlan(Box<Plan>),
}

/// Facts of a merged round, for the console.
pub struct RoundFacts {
    /// Per shard: seconds and leaves.
    pub shards: Vec<(f64, u64)>,
    pub leaves: u64,
    pub failures: usize,
}

/// Merge the parts (`(file name, part)`) of the plan's round: every shard once, all from this
/// plan; then the search advances as in `certify`.
pub fn merge(
    plan: &Plan,
    plan_sha256: &str,
    plan_file: &str,
    parts: Vec<(String, Part)>,
    quiet: bool,
) -> Result<(Merged, RoundFacts), CliError> {
    let t = Instant::now();
    let n = parts.first().map(|(_, p)| p.shards).unwrap_or(0);
    let mut by_shard: std::collections::BTreeMap<usize, (String, Part)> = Default::default();
    for (file, part) in parts {
        let err = |field: &str, m: String| CliError::Input(InputError::new(&file, field, m));
        if part.plan_sha256 != plan_sha256 {
            return Err(err(
                "plan_sha256",
                format!(
                    "made from another plan (round {}), not from {plan_file} (round {}): \
                     merge the parts of this plan's shards",
                    part.round, plan.round
                ),
            ));
        }
        if part.tool_version != plan.tool_version {
            return Err(err(
                "tool_version",
                format!(
                    "made by dosverify {}, the plan by {}",
                    part.tool_version, plan.tool_version
                ),
            ));
        }
        if part.shards != n {
            return Err(err(
                "shards",
                format!("{} shards, the first part has {n}", part.shards),
            ));
        }
        if part.shard >= n {
            return Err(err("shard", format!("{} is not below {n}", part.shard)));
        }
        if let Some((other, _)) = by_shard.get(&part.shard) {
            return Err(err(
                "shard",
                format!("shard {}/{n} is also given by {other}", part.shard),
            ));
        }
        if part.units != shard_units(plan.top.units.len(), part.shard, n) {
            return Err(err(
                "units",
                format!("are not the units of shard {}/{n}", part.shard),
            ));
        }
        by_shard.insert(part.shard, (file, part));
    }
    if by_shard.len() < n {
        // The first few missing shards (n may be large: no table of n entries is built).
        let missing: Vec<String> = (0..n)
            .filter(|i| !by_shard.contains_key(i))
            .take(8)
            .map(|i| format!("{i}/{n}"))
            .collect();
        return Err(InputError::new(
            plan_file,
            "parts",
            format!(
                "no part for shard {}{}: give the parts of all shards of this round",
                missing.join(", "),
                if n - by_shard.len() > missing.len() {
                    " and more"
                } else {
                    ""
                }
            ),
        )
        .into());
    }
    // Subtrees in unit order, each checked to tile its unit.
    let mut subtrees: Vec<Option<Vec<BnbNode<Vec<f64>>>>> = vec![None; plan.top.units.len()];
    let mut memory_cut = false;
    let mut facts = RoundFacts {
        shards: Vec::new(),
        leaves: 0,
        failures: 0,
    };
    for (file, part) in by_shard.into_values() {
        let err = |m: String| CliError::Input(InputError::new(&file, "nodes", m));
        memory_cut |= part.memory_cut;
        facts.shards.push((part.seconds, part.leaves));
        let trees = bnb::split_subtrees(part.nodes)
            .ok_or_else(|| err("not a list of complete subtrees".into()))?;
        if trees.len() != part.units.len() {
            return Err(err(format!(
                "{} subtrees for {} units",
                trees.len(),
                part.units.len()
            )));
        }
        for (j, tree) in part.units.iter().zip(trees) {
            if !bnb::tiles(&plan.top.units[*j].region, &tree) {
                return Err(err(format!(
                    "the subtree of unit {j} does not tile its box"
                )));
            }
            subtrees[*j] = Some(tree);
        }
    }
    let subtrees: Vec<_> = subtrees
        .into_iter()
        .map(|s| s.expect("all units"))
        .collect();
    let out = bnb::splice(plan.top.clone(), subtrees, memory_cut);
    facts.leaves = out.stats.leaves();
    facts.failures = (out.stats.unknown + out.stats.refuted) as usize;

    let (mut pr, ell) = problem(plan, quiet)?;
    if !bnb::tiles(&pr.region, &out.partition_nodes) {
        return Err(InputError::new(
            plan_file,
            "top",
            "the top tree with its units does not tile X",
        )
        .into());
    }
    pr.unproved = plan.unproved.clone();
    let mut search = plan.c4.clone();
    if !pr.c4_record(&mut search, &plan.pass, &out) {
        let next = plan_of(
            &pr,
            plan.round + 1,
            &plan.baseline,
            &plan.certification,
            ell,
            plan.c3.clone(),
            plan.unproved.clone(),
            search,
            plan.unit_depth,
        );
        return Ok((Merged::NextPlan(Box::new(next)), facts));
    }
    let c4 = pr.c4_finish(ell.c2, search, out, t);
    let mut out = certify_finish(pr, &plan.baseline, ell, plan.c3.clone(), c4);
    let slowest = facts.shards.iter().map(|s| s.0).fold(0.0, f64::max);
    out.timings
        .push(("merge total".to_string(), t.elapsed().as_secs_f64()));
    out.timings
        .push(("slowest shard (last round)".to_string(), slowest));
    Ok((Merged::Certificate(Box::new(out)), facts))
}

/// Where the next plan goes by default: beside the plan, `NAME.roundK.json` (a `.roundJ`
/// suffix of the plan's name is replaced).
pub fn default_next_plan(plan_path: &Path, next_round: usize) -> std::path::PathBuf {
    let stem = plan_path
        .file_stem()
        .map_or_else(|| "plan".into(), |s| s.to_string_lossy().into_owned());
    let base = match stem.rsplit_once(".round") {
        Some((b, k)) if !k.is_empty() && k.chars().all(|c| c.is_ascii_digit()) => b.to_string(),
        _ => stem,
    };
    plan_path.with_file_name(format!("{base}.round{next_round}.json"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_strings() {
        assert_eq!(parse_shard("0/4"), Ok((0, 4)));
        assert_eq!(parse_shard("3/4"), Ok((3, 4)));
        for bad in ["4/4", "5/4", "0/0", "a/b", "1", "-1/4", "1/-4", ""] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn units_are_dealt_round_robin_and_exactly_once() {
        for units in [0, 1, 5, 256] {
            for n in 1..6 {
                let mut all: Vec<usize> = (0..n).flat_map(|i| shard_units(units, i, n)).collect();
                all.sort_unstable();
                assert_eq!(all, (0..units).collect::<Vec<_>>());
            }
        }
    }

    #[test]
    fn next_plan_names() {
        let p = Path::new("/x/plan.json");
        assert_eq!(default_next_plan(p, 2), Path::new("/x/plan.round2.json"));
        let p = Path::new("/x/plan.round2.json");
        assert_eq!(default_next_plan(p, 3), Path::new("/x/plan.round3.json"));
    }
}
