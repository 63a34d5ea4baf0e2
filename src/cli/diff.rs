//! `dosverify diff OLD NEW`: read both certificates, run the checker on NEW (unless
//! `--checked`), compare (`crate::diff`), evaluate the `--fail-on` gates, print the report
//! (text or `--json`) and write `--markdown` / `--junit` files. Exit codes: 0 no gate tripped,
//! 1 a gate tripped or NEW is rejected, 2 unreadable input or a bad `--fail-on`.

use crate::diff::{self, render, CheckOutcome};
use crate::error::CliError;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct DiffArgs {
    /// The reference certificate (e.g. the committed golden one).
    pub old: PathBuf,
    /// The certificate to judge (e.g. a fresh `dosverify certify` of the changed model).
    pub new: PathBuf,
    /// Print the comparison as JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Regression gates, comma-separated (repeatable): volume-drop=F (NEW's
    /// certified_volume_fraction more than F relative below OLD's), volume-drop-abs=F,
    /// lost-volume=F, status, level-drop=NAME[:NAME...] (c1 c2 kappa delta-nu omega1 omega2
    /// delta-omega omega-volume certified-volume extension-volume ellipsoid-volume).
    #[arg(long, value_name = "GATES")]
    pub fail_on: Vec<String>,
    /// NEW was verified before (`dosverify check`): do not run the checker on it again.
    #[arg(long)]
    pub checked: bool,
    /// Write a JUnit XML report (one test case per condition and per gate, and the checker).
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
    /// Write a Markdown report (a CI job summary or review comment).
    #[arg(long, value_name = "FILE")]
    pub markdown: Option<PathBuf>,
    /// How many of the largest lost and gained boxes to list (the totals are always complete).
    #[arg(long, default_value_t = 8, value_name = "N")]
    pub top: usize,
}

fn write(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))
}

pub fn run(args: &DiffArgs) -> Result<(), CliError> {
    let gates = diff::parse_gates(&args.fail_on)?;
    // OLD must at least exist before the checker's pass over NEW is spent.
    if !args.old.is_file() {
        diff::load(&args.old, "OLD")?;
    }
    // The checker reads NEW itself, before the tool reads OLD and NEW, so that its structures
    // and theirs are never in memory together.
    let check = if args.checked {
        CheckOutcome {
            ran: false,
            accepted: true,
            failure: None,
            seconds: 0.0,
        }
    } else {
        let t0 = std::time::Instant::now();
        let (accepted, failure) = match dosverify_check::check_file(&args.new) {
            Ok(rep) => (rep.accepted, rep.failure),
            Err(e) => (false, Some(e)),
        };
        CheckOutcome {
            ran: true,
            accepted,
            failure,
            seconds: t0.elapsed().as_secs_f64(),
        }
    };
    let old = diff::load(&args.old, "OLD")?;
    let new = diff::load(&args.new, "NEW")?;
    // As `check` does: a NEW written by a newer tool than this checker is a warning only.
    if let Some(w) = dosverify_check::version::newer_tool_warning(&new.cert.tool_version) {
        eprintln!("warning: NEW ({}): {w}", new.file);
    }
    let mut cmp = diff::compare(&old, &new, args.top, !check.accepted)?;
    cmp.gates = diff::evaluate(&gates, &cmp, &old, &new);
    cmp.passed = check.accepted && cmp.gates.iter().all(|g| g.passed);
    let rejected = (!check.accepted).then(|| check.failure.clone().unwrap_or_default());
    cmp.check = Some(check);
    if args.json {
        println!("{}", render::json(&cmp));
    } else {
        print!("{}", render::text(&cmp));
    }
    if let Some(p) = &args.markdown {
        write(p, &render::markdown(&cmp))?;
    }
    if let Some(p) = &args.junit {
        write(p, &render::junit_diff(&cmp, &gates))?;
    }
    if let Some(f) = rejected {
        return Err(CliError::Failed(format!(
            "NEW ({}) is REJECTED by the checker, so no gate approves it: {f}",
            new.file
        )));
    }
    let tripped: Vec<String> = cmp
        .gates
        .iter()
        .filter(|g| !g.passed)
        .map(|g| format!("{}: {}", g.gate, g.message))
        .collect();
    if !tripped.is_empty() {
        return Err(CliError::Failed(format!(
            "regression: {} gate{} tripped: {}",
            tripped.len(),
            if tripped.len() == 1 { "" } else { "s" },
            tripped.join("; ")
        )));
    }
    Ok(())
}
