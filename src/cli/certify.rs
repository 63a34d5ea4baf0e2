//! `dosverify certify`: read a model, prove the theorem's conditions, write the certificate and
//! print what was proved and what was not; with `--plan` / `--plan FILE --shard i/N`, the plan
//! and the shard jobs of a sharded certification (`certify/shard.rs`, merged by `merge.rs`).

use crate::certify::shard;
use crate::certify::{write_certificate, CertifyOutcome};
use crate::error::{CliError, InputError};
use crate::schema::ModelFile;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct CertifyArgs {
    /// Model file written by `dosverify train`.
    pub file: PathBuf,
    /// Where to write the certificate (default `cert.json`; with `--plan`: the plan,
    /// default `plan.json`; with `--shard i/N`: the part, default `part_i.json`).
    #[arg(short = 'o', long)]
    pub output: Option<PathBuf>,
    /// Sharded certification: without a value, prove C1–C3 and write the plan of the first
    /// round (`-o plan.json`); with a plan file and `--shard i/N`, run one shard of its round.
    #[arg(long, value_name = "PLAN", num_args = 0..=1)]
    pub plan: Option<Option<PathBuf>>,
    /// Which shard of the plan to run: `i/N` with `0 ≤ i < N` (e.g. `$SLURM_ARRAY_TASK_ID/4`).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// With `--plan`: depth of the cut between the plan's top tree and the shards' units (at
    /// most `2^D` units; the same for any number of shards).
    #[arg(long, value_name = "D")]
    pub unit_depth: Option<usize>,
    /// Required decrease of ω per step (overrides the model's certification settings).
    #[arg(long)]
    pub delta_omega: Option<f64>,
    /// Depth limit of the C4 bisection tree.
    #[arg(long)]
    pub max_depth: Option<usize>,
    /// Depth to which C4 bisects boxes straddling ω2 (tightens the certified volume; 0: off).
    #[arg(long)]
    pub volume_depth: Option<usize>,
    /// Seed for level sampling and the Monte Carlo estimate.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Skip the extension C5: the certificate proves D = {ω ≤ ω2} ∪ E_c2 only (C1–C4).
    #[arg(long)]
    pub no_extension: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Also write run facts (timings, unproved boxes) to this JSON file.
    #[arg(long)]
    pub facts: Option<PathBuf>,
    /// Time budget in seconds (default: the system file's `time_budget_s`, else 900), shared by
    /// C1/C2, C3, C4 and C5: a condition that runs out of its share ends with what it proved
    /// (the levels shrink) and says so. Not with --plan or --shard (shards must not depend on
    /// timing).
    #[arg(long, value_name = "SECS")]
    pub time_budget: Option<f64>,
}

/// Print the outcome for a person.
pub fn print_outcome(out: &CertifyOutcome, path: &std::path::Path) {
    let s = &out.cert.summary;
    let th = &out.cert.theorem;
    println!("certificate  {}", path.display());
    println!(
        "levels       c1 = {:.6}  c2 = {:.6}  ω1 = {:.6}  ω2 = {:.6}  (κ = {}, δν = {:.1e}, δω = {:.1e})",
        th.c1, th.c2, th.omega1, th.omega2, th.kappa, th.delta_nu, th.delta_omega
    );
    let centre: Vec<crate::interval::Interval> = th
        .centre
        .iter()
        .map(|[lo, hi]| crate::interval::Interval::new(*lo, *hi))
        .collect();
    println!(
        "fixed point  {}",
        crate::certify::fixed_point::describe(&centre, &th.fixed_point)
    );
    for (name, c) in &s.conditions {
        println!(
            "{:<4} {:<8} proved {:>7}  excluded {:>7}  unknown {:>5}  refuted {:>5}  level {:.6} (target {:.6})",
            name.to_uppercase(),
            c.status,
            c.proved,
            c.excluded,
            c.unknown,
            c.refuted,
            c.certified_level,
            c.target_level
        );
    }
    match &s.extension {
        Some(e) => {
            println!(
                "volume       certified D⁺ ≥ {:.2}% of X (sound lower bound; D alone ≥ {:.2}%), estimated D {:.2}%, ellipsoid E_c2 {:.2}%",
                100.0 * s.certified_volume_fraction,
                100.0 * s.omega_volume_fraction,
                100.0 * s.estimated_volume_fraction,
                100.0 * s.ellipsoid_volume_fraction
            );
            println!(
                "extension    {} layers, {} reach leaves ({:.2}% of X), stopped: {}",
                e.layers,
                e.reach_per_layer.iter().sum::<u64>(),
                100.0 * e.reach_volume_fraction,
                e.stop
            );
        }
        None => println!(
            "volume       certified D ≥ {:.2}% of X (sound lower bound), estimated {:.2}%, ellipsoid E_c2 {:.2}%",
            100.0 * s.certified_volume_fraction,
            100.0 * s.estimated_volume_fraction,
            100.0 * s.ellipsoid_volume_fraction
        ),
    }
    let t: Vec<String> = out
        .timings
        .iter()
        .map(|(k, v)| format!("{k} {v:.2}s"))
        .collect();
    println!("time         {}", t.join(", "));
    let r: Vec<String> = out
        .rates
        .iter()
        .map(|(k, v)| format!("{k} {v:.0} leaves/s"))
        .collect();
    println!("rate         {}", r.join(", "));
    if out.unproved.is_empty() {
        println!("unproved     none");
    } else {
        println!(
            "unproved     {} boxes (the levels were shrunk below them):",
            out.unproved.len()
        );
        for u in out.unproved.iter().take(20) {
            let b: Vec<String> =
                u.lo.iter()
                    .zip(&u.hi)
                    .map(|(a, b)| format!("[{a:.4}, {b:.4}]"))
                    .collect();
            println!(
                "  {} {} {}  ω ≥ {:.6}: {}",
                u.condition,
                u.kind,
                b.join("×"),
                u.forced_level,
                u.why
            );
        }
        if out.unproved.len() > 20 {
            println!("  ... {} more (see --facts)", out.unproved.len() - 20);
        }
    }
}

pub fn run(args: &CertifyArgs) -> Result<(), CliError> {
    let file = args.file.display().to_string();
    let model: ModelFile = crate::error::read_json(&args.file)?;
    if model.format != "dosverify-model" {
        return Err(InputError::new(&file, "format", "not a dosverify model file").into());
    }
    // The checker's limits, before any stage sizes anything by the model.
    crate::system::check_limits(&model.system, &file, "system.")?;
    let cli = |field: &str, m: &str| CliError::Input(InputError::new("command line", field, m));
    if args.unit_depth.is_some() && !matches!(args.plan, Some(None)) {
        return Err(cli("--unit-depth", "only goes with --plan (making a plan)"));
    }
    if args.facts.is_some() && args.plan.is_some() {
        return Err(cli(
            "--facts",
            "goes with certify or merge, not with --plan or --shard",
        ));
    }
    match (&args.plan, &args.shard) {
        (Some(Some(plan)), Some(spec)) => return run_shard(args, &model, plan, spec),
        (Some(Some(_)), None) => {
            return Err(cli(
                "--plan",
                "a plan file needs --shard i/N (make a plan with --plan and no file)",
            ))
        }
        (Some(None), Some(_)) | (None, Some(_)) => {
            return Err(cli("--shard", "needs --plan PLAN (the plan file to shard)"))
        }
        _ => {}
    }
    let (mut cs, bs) = crate::settings::from_model(&model, &file)?;
    if let Some(d) = args.delta_omega {
        cs.delta_omega = d;
    }
    if let Some(d) = args.max_depth {
        cs.max_depth_c4 = d;
    }
    if let Some(d) = args.volume_depth {
        cs.volume_depth = Some(d);
    }
    if let Some(s) = args.seed {
        cs.seed = s;
    }
    if args.no_extension {
        cs.extension = false;
    }
    cs.validate(&file)?;
    if args.plan.is_some() && args.time_budget.is_some() {
        return Err(cli(
            "--time-budget",
            "a sharded certification takes no time budget (its trees must not depend on timing)",
        ));
    }
    if matches!(args.plan, Some(None)) {
        let output = args.output.clone().unwrap_or_else(|| "plan.json".into());
        let depth = args.unit_depth.unwrap_or(shard::DEFAULT_UNIT_DEPTH);
        let plan = shard::make_plan(&model, &cs, &bs, depth, &file, args.quiet)?;
        shard::write_plan(&plan, &output)?;
        println!("plan         {}", output.display());
        println!("             {}", shard::describe(&plan));
        println!(
            "next         dosverify certify {file} --plan {} --shard i/N -o part_i.json   (i = 0..N-1)",
            output.display()
        );
        println!(
            "             dosverify merge {} part_*.json -o CERT.json",
            output.display()
        );
        return Ok(());
    }
    let budget = crate::clock::resolve_budget(args.time_budget, model.system.time_budget_s)?;
    cs.clock = crate::clock::Clock::with_budget(budget);
    let out = crate::certify::certify(&model, &cs, &bs, args.quiet)?;
    let output = args.output.clone().unwrap_or_else(|| "cert.json".into());
    write_certificate(&out.cert, &output)?;
    print_outcome(&out, &output);
    if let Some(f) = &args.facts {
        write_facts(&out, f)?;
    }
    Ok(())
}

/// Run facts (timings, rates, unproved boxes, C3's passes and MILP refutations) as JSON.
pub fn write_facts(out: &CertifyOutcome, f: &std::path::Path) -> Result<(), CliError> {
    let v = serde_json::json!({
        "timings": out.timings,
        "rates": out.rates,
        "unproved": out.unproved,
        "c3_search": out.c3_search,
    });
    std::fs::write(f, serde_json::to_string_pretty(&v).expect("json"))
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", f.display())))
}

/// `certify MODEL --plan PLAN --shard i/N`: the settings come from the plan, so the flags that
/// set them are refused.
fn run_shard(
    args: &CertifyArgs,
    model: &ModelFile,
    plan_path: &std::path::Path,
    spec: &str,
) -> Result<(), CliError> {
    let cli = |field: &str, m: String| CliError::Input(InputError::new("command line", field, m));
    let (i, n) = shard::parse_shard(spec).map_err(|m| cli("--shard", m))?;
    let flags = [
        ("--delta-omega", args.delta_omega.is_some()),
        ("--max-depth", args.max_depth.is_some()),
        ("--volume-depth", args.volume_depth.is_some()),
        ("--seed", args.seed.is_some()),
        ("--no-extension", args.no_extension),
    ];
    if let Some((flag, _)) = flags.iter().find(|(_, set)| *set) {
        return Err(cli(
            flag,
            "a shard takes its settings from the plan: give the flag when making the plan".into(),
        ));
    }
    let (plan, sha) = shard::read_plan(plan_path)?;
    shard::check_model(&plan, model, &args.file.display().to_string())?;
    let part = shard::run_shard(&plan, &sha, i, n, args.quiet)?;
    let output = args
        .output
        .clone()
        .unwrap_or_else(|| format!("part_{i}.json").into());
    shard::write_part(&part, &output)?;
    println!(
        "part         {} (shard {i}/{n} of round {}: {} units, {} leaves, {:.2} s)",
        output.display(),
        plan.round,
        part.units.len(),
        part.leaves,
        part.seconds
    );
    Ok(())
}
