//! `dosverify merge PLAN PART...`: the last job of a round of a sharded certification. Writes
//! the certificate (exit 0), or, when the round's pass failed and `ω2` must shrink, the next
//! round's plan (exit 3, `error::EXIT_NEXT_ROUND`): run the shards on it and merge again.

use crate::certify::shard::{self, Merged};
use crate::certify::write_certificate;
use crate::error::CliError;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The plan the parts were made from.
    pub plan: PathBuf,
    /// The parts of all shards of the round (any order).
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Where to write the certificate.
    #[arg(short = 'o', long, default_value = "cert.json")]
    pub output: PathBuf,
    /// Where to write the next round's plan if a level must shrink (default: beside the plan,
    /// `NAME.roundK.json`).
    #[arg(long, value_name = "FILE")]
    pub next_plan: Option<PathBuf>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Also write run facts (timings, unproved boxes) to this JSON file.
    #[arg(long)]
    pub facts: Option<PathBuf>,
}

pub fn run(args: &MergeArgs) -> Result<(), CliError> {
    let plan_file = args.plan.display().to_string();
    let (plan, sha) = shard::read_plan(&args.plan)?;
    let mut parts = Vec::with_capacity(args.parts.len());
    for p in &args.parts {
        parts.push((p.display().to_string(), shard::read_part(p)?));
    }
    let (merged, facts) = shard::merge(&plan, &sha, &plan_file, parts, args.quiet)?;
    let slowest = facts
        .shards
        .iter()
        .enumerate()
        .max_by(|a, b| a.1 .0.total_cmp(&b.1 .0));
    if let Some((i, (secs, leaves))) = slowest {
        println!(
            "round {}      {} shards, {} leaves, {} failing; slowest shard {i}/{}: {secs:.2} s ({leaves} leaves)",
            plan.round,
            facts.shards.len(),
            facts.leaves,
            facts.failures,
            facts.shards.len()
        );
    }
    match merged {
        Merged::Certificate(out) => {
            write_certificate(&out.cert, &args.output)?;
            super::print_outcome(&out, &args.output);
            if let Some(f) = &args.facts {
                super::certify::write_facts(&out, f)?;
            }
            Ok(())
        }
        Merged::NextPlan(next) => {
            let path = args
                .next_plan
                .clone()
                .unwrap_or_else(|| shard::default_next_plan(&args.plan, next.round));
            shard::write_plan(&next, &path)?;
            println!("next plan    {}", path.display());
            println!("             {}", shard::describe(&next));
            Err(CliError::NextRound(format!(
                "round {}: {} boxes failed, so ω2 shrinks and the pass runs again: no certificate \
                 yet. Run the shards on the next plan and merge again:\n  dosverify certify MODEL \
                 --plan {p} --shard i/N -o part_i.json   (i = 0..N-1)\n  dosverify merge {p} \
                 part_*.json -o {}\n(exit code {})",
                plan.round,
                facts.failures,
                args.output.display(),
                crate::error::EXIT_NEXT_ROUND,
                p = path.display(),
            )))
        }
    }
}
