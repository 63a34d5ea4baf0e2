//! `dosverify baseline`: design `K`, `P`, prove `c1`, `c2`, print or write the result.

use crate::baseline::{BaselineSettings, Design};
use crate::certify::quadratic::LeafCounts;
use crate::error::CliError;
use crate::system::System;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct BaselineArgs {
    /// System description (JSON).
    pub file: PathBuf,
    /// Write the baseline (spec, proofs, report) as JSON.
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
    /// Machine-readable report on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override the design of the system file's `baseline` section.
    #[arg(long, value_enum)]
    pub design: Option<Design>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Time budget in seconds (default: the system file's `time_budget_s`, else 900): the
    /// design takes at most 30 % of it, the proofs of the candidates share the rest.
    #[arg(long, value_name = "SECS")]
    pub time_budget: Option<f64>,
}

fn fmt_rows(m: &[Vec<f64>]) -> String {
    let r: Vec<String> = m
        .iter()
        .map(|row| {
            let v: Vec<String> = row.iter().map(|x| format!("{x:.6}")).collect();
            format!("[{}]", v.join(", "))
        })
        .collect();
    format!("[{}]", r.join(", "))
}

pub fn run(args: &BaselineArgs) -> Result<(), CliError> {
    let sys = System::load(&args.file)?;
    let mut settings = BaselineSettings::from_system(&sys)?;
    if let Some(d) = args.design {
        settings.design = d;
    }
    let budget = crate::clock::resolve_budget(args.time_budget, sys.spec.time_budget_s)?;
    settings.clock = crate::clock::Clock::with_budget(budget);
    let res = crate::baseline::compute(&sys, &settings)?;
    let rep = &res.report;
    if let Some(path) = &args.output {
        let f = res.file(&sys.spec.name);
        let text = serde_json::to_string(&f).map_err(|e| CliError::Failed(e.to_string()))?;
        crate::error::write_atomic(path, text)?;
    }
    if args.json {
        let v = serde_json::json!({"baseline": res.spec, "report": rep});
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(());
    }
    println!("system     {}  ({})", sys.spec.name, sys.file);
    println!("design     {}  ({})", rep.design, rep.design_status);
    println!("K = {}", fmt_rows(&res.spec.k));
    println!("P = {}", fmt_rows(&res.spec.p));
    println!("fixed pt   {}", res.proof.centre.describe());
    println!(
        "local box  x* ± {:?}  (level {:.6})",
        rep.local_radius, rep.local_level
    );
    println!(
        "c1 = {:.6}  (kappa = {}, certified; caps: inputs {:.6}, domain {:.6})",
        rep.c1, rep.kappa, rep.c_input_cap, rep.c_domain_cap
    );
    println!(
        "c2 = {:.6}  (delta_nu = {}, certified)   grid c2 = {:.6} (non-formal)",
        rep.c2, rep.delta_nu, rep.c2_grid
    );
    println!(
        "vol/vol(X) E_c1 {:.4}  E_c2 {:.4}  E_c2(grid, capped to X) {:.4}",
        rep.volume_fraction_c1, rep.volume_fraction_c2, rep.volume_fraction_c2_grid
    );
    let lc = |l: &LeafCounts| {
        format!(
            "{} proved, {} excluded, {} local, max depth {}",
            l.proved, l.excluded, l.local, l.max_depth
        )
    };
    println!(
        "C1 leaves  {}   ({} attempts)",
        lc(&rep.c1_leaves),
        rep.c1_attempts.len()
    );
    println!(
        "C2 leaves  {}   ({} attempts)",
        lc(&rep.c2_leaves),
        rep.c2_attempts.len()
    );
    println!(
        "time       design {:.3}s  local {:.3}s  c1 {:.3}s  c2 {:.3}s  grid {:.3}s  total {:.3}s",
        rep.seconds_design,
        rep.seconds_local,
        rep.seconds_c1,
        rep.seconds_c2,
        rep.seconds_grid,
        rep.seconds_total
    );
    Ok(())
}
