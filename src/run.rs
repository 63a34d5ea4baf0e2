//! `dosverify run`: the whole pipeline on one system file — baseline → train → certify → check →
//! simulate → report — with progress, writing `DIR/baseline.json`, `DIR/model.json`,
//! `DIR/cert.json`, `DIR/timings.json` and `DIR/report/`, and ending in a short summary.
//! Guarantees: a failing stage stops the run with its message (never a fake result); the
//! summary's "certified" figure is the certificate's sound lower bound, and
//! the run exits non-zero unless the independent checker accepted the certificate.

use crate::baseline::BaselineResult;
use crate::clock::{weights, Clock};
use crate::controller::Controller;
use crate::error::{CliError, InputError};
use crate::partition::Cert;
use crate::reference::{self, ReferenceSettings};
use crate::report::{self, ReportOptions};
use crate::schema::{BaselineSpec, Certificate, ModelFile};
use crate::simulate::{self, Policy};
use crate::system::System;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// System description (JSON).
    pub file: PathBuf,
    /// Output directory.
    #[arg(short = 'o', long, default_value = "out")]
    pub out: PathBuf,
    /// Seed of every random choice (data, training, sampling, simulation).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Train and certify with this many training seeds (seed, seed+1, ...) and keep the model
    /// whose certified volume is largest. The certified level is sensitive to small defects of
    /// the learned ω, which vary with the seed; each extra seed costs one train + certify.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// No progress output (the summary is still printed).
    #[arg(long)]
    pub quiet: bool,
    /// Start from this certificate instead of running baseline, train and certify.
    #[arg(long, value_name = "CERT.json")]
    pub cert: Option<PathBuf>,
    /// Closed-loop trajectories sampled in D for the report.
    #[arg(long, default_value_t = 8)]
    pub samples: usize,
    /// Steps per trajectory.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Time budget of the whole run in seconds (default: the system file's `time_budget_s`,
    /// else 900 = 15 minutes), shared by the stages (baseline 15, training 20, certification
    /// 60, check + simulation + report 8, by weight; a stage's unused time passes on). A stage
    /// that runs out ends with what it proved and says so; a certificate cut short is still a
    /// valid, partial one.
    #[arg(long, value_name = "SECS")]
    pub time_budget: Option<f64>,
}

/// Baseline: `K`, `P`, certified `c1`, `c2`. Returns the result and the JSON written to
/// `baseline.json` (the same file `dosverify baseline -o` writes).
fn stage_baseline(sys: &System, clock: Clock) -> Result<(BaselineResult, String), CliError> {
    let mut settings = crate::baseline::BaselineSettings::from_system(sys)?;
    settings.clock = clock;
    let r = crate::baseline::compute(sys, &settings)?;
    let text = serde_json::to_string(&r.file(&sys.spec.name))
        .map_err(|e| CliError::Failed(e.to_string()))?;
    Ok((r, text))
}

/// Data generation and training.
fn stage_train(
    sys: &System,
    baseline: &BaselineSpec,
    seed: u64,
    quiet: bool,
    clock: Clock,
) -> Result<ModelFile, CliError> {
    let mut settings = crate::train::TrainSettings::from_system(sys)?;
    settings.clock = clock;
    crate::train::train_model(sys, baseline, &settings, seed, quiet)
}

/// Certification (settings from the system file's `certification` section), reusing the
/// baseline stage's proofs of C1 and C2.
fn stage_certify(
    model: &ModelFile,
    baseline: &BaselineResult,
    seed: u64,
    quiet: bool,
    clock: Clock,
) -> Result<Certificate, CliError> {
    let (mut cs, bs) = crate::settings::from_model(model, "model.json")?;
    cs.seed = seed;
    cs.validate("model.json")?;
    cs.clock = clock;
    let ell = Some(&baseline.proof);
    Ok(crate::certify::certify_with(model, &cs, &bs, ell, quiet)?.cert)
}

/// The independent checker on the written file (it reads it into its own structures, which are
/// gone before the report reads the file): (accepted, the theorem in words or the first
/// failure).
fn stage_check(path: &Path) -> Result<(bool, String), CliError> {
    let r = dosverify_check::check_file(path).map_err(CliError::Failed)?;
    let msg = if r.accepted {
        r.theorem.clone().unwrap_or_default()
    } else {
        r.failure.clone().unwrap_or_default()
    };
    Ok((r.accepted, msg))
}

fn write_json<T: serde::Serialize>(path: &Path, v: &T, pretty: bool) -> Result<(), CliError> {
    let text = if pretty {
        serde_json::to_string_pretty(v)
    } else {
        serde_json::to_string(v)
    }
    .map_err(|e| CliError::Failed(format!("cannot serialize {}: {e}", path.display())))?;
    crate::error::write_atomic(path, text)
}

struct Progress {
    quiet: bool,
    total: usize,
    k: usize,
    timings: Vec<(String, f64)>,
}

impl Progress {
    fn stage<T>(
        &mut self,
        name: &str,
        f: impl FnOnce() -> Result<T, CliError>,
    ) -> Result<T, CliError> {
        self.k += 1;
        if !self.quiet {
            eprintln!("[{}/{}] {name} ...", self.k, self.total);
        }
        let t = Instant::now();
        let r = f();
        let s = t.elapsed().as_secs_f64();
        if !self.quiet {
            match &r {
                Ok(_) => eprintln!("[{}/{}] {name} done in {s:.2} s", self.k, self.total),
                Err(e) => eprintln!(
                    "[{}/{}] {name} FAILED after {s:.2} s: {e}",
                    self.k, self.total
                ),
            }
        }
        if r.is_ok() {
            self.timings.push((name.to_string(), s));
        }
        r
    }
}

pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let t_all = Instant::now();
    let sys = System::load(&args.file)?;
    if args.steps == 0 {
        return Err(InputError::new("command line", "--steps", "must be at least 1").into());
    }
    if args.seeds == 0 || args.seeds > 1000 {
        return Err(InputError::new("command line", "--seeds", "must be in 1..=1000").into());
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::Failed(format!("cannot create {}: {e}", args.out.display())))?;
    let given = match &args.cert {
        Some(p) => {
            let c: Cert = crate::error::read_json(p)?;
            if c.model.system != sys.spec {
                return Err(InputError::new(
                    p.display().to_string(),
                    "model.system",
                    format!("the certificate is not for the system in {}", sys.file),
                )
                .into());
            }
            Some(p.clone())
        }
        None => None,
    };
    let mut pg = Progress {
        quiet: args.quiet,
        total: if given.is_some() {
            3
        } else {
            4 + 2 * args.seeds as usize
        },
        k: 0,
        timings: Vec::new(),
    };
    let budget = crate::clock::resolve_budget(args.time_budget, sys.spec.time_budget_s)?;
    let clock = Clock::with_budget(budget);
    // Weights of the stages still ahead (the check, simulation and report keep the last).
    let seeds = args.seeds as f64;
    let cert_path = args.out.join("cert.json");
    match given {
        Some(p) => {
            // The file as given (its SHA-256 is the one the controller names).
            if std::fs::canonicalize(&p).ok() != std::fs::canonicalize(&cert_path).ok() {
                std::fs::copy(&p, &cert_path).map_err(|e| {
                    CliError::Failed(format!("cannot write {}: {e}", cert_path.display()))
                })?;
            }
        }
        None => {
            let (base, btext) = pg.stage("baseline", || {
                let all = weights::BASELINE
                    + (weights::TRAIN + weights::CERTIFY) * seeds
                    + weights::FINISH;
                stage_baseline(&sys, clock.share(weights::BASELINE, all))
            })?;
            let bpath = args.out.join("baseline.json");
            crate::error::write_atomic(&bpath, btext)?;
            let mut best: Option<(ModelFile, Certificate)> = None;
            for k in 0..args.seeds {
                let seed = args.seed + k;
                let tag = |stage: &str| {
                    if args.seeds > 1 {
                        format!("{stage} (seed {seed})")
                    } else {
                        stage.to_string()
                    }
                };
                // The seeds left share the training and certification time equally.
                let left = seeds - k as f64;
                let rest = (weights::TRAIN + weights::CERTIFY) * left + weights::FINISH;
                let model = pg.stage(&tag("train"), || {
                    let c = clock.share(weights::TRAIN, rest);
                    stage_train(&sys, &base.spec, seed, args.quiet, c)
                })?;
                // Certification sampling keeps the run's seed: only the model varies.
                let rest = weights::CERTIFY
                    + (weights::TRAIN + weights::CERTIFY) * (left - 1.0)
                    + weights::FINISH;
                let cert = pg.stage(&tag("certify"), || {
                    let c = clock.share(weights::CERTIFY, rest);
                    stage_certify(&model, &base, args.seed, args.quiet, c)
                })?;
                if args.seeds > 1 && !args.quiet {
                    eprintln!(
                        "      seed {seed}: certified D {:.2} % of X (ω2 = {})",
                        100.0 * cert.summary.certified_volume_fraction,
                        report::num(cert.summary.omega2)
                    );
                }
                let better = best.as_ref().is_none_or(|(_, b)| {
                    cert.summary.certified_volume_fraction > b.summary.certified_volume_fraction
                });
                if better {
                    best = Some((model, cert));
                }
            }
            let (model, cert) = best.expect("at least one seed");
            let mpath = args.out.join("model.json");
            crate::error::write_atomic(&mpath, crate::train::model_to_string(&model))?;
            crate::certify::write_certificate(&cert, &cert_path)?;
            // `cert` (its trees as node lists) is dropped here: the checker and the report
            // read the file, each into its own compact structures.
        }
    }
    let check: Result<(bool, String), String> = pg
        .stage("check", || stage_check(&cert_path))
        .map_err(|e| e.to_string());
    let cert: Cert = crate::error::read_json(&cert_path)?;
    let ctrl = Controller::from_certificate_named(&cert, &cert_path.display().to_string())?;
    let (trajs, refest, sampled) = pg.stage("simulate", || {
        let x0s = simulate::sample_for_report(&ctrl, args.samples, args.seed, 20_000);
        let trajs = simulate::simulate_with(&ctrl, &x0s, args.steps, Policy::Certified, 1e-3);
        let refest = if ctrl.n <= 3 {
            reference::estimate_for_controller(&ctrl, &ReferenceSettings::default()).ok()
        } else {
            None
        };
        // n ≥ 4: the sampled reference, within the run's last share (at least 20 s).
        let sampled = (ctrl.n > 3).then(|| {
            let limit = (0.5 * clock.remaining_s()).clamp(20.0, 120.0);
            reference::sampled(
                &ctrl,
                &reference::SampledSettings {
                    seed: args.seed,
                    time_limit: Some(std::time::Duration::from_secs_f64(limit)),
                    ..Default::default()
                },
            )
        });
        Ok((trajs, refest, sampled))
    })?;
    let report_dir = args.out.join("report");
    let opts = ReportOptions {
        cert_name: cert_path.display().to_string(),
        cert_file: Some(cert_path.clone()),
        samples: args.samples,
        steps: args.steps,
        seed: args.seed,
        reference: refest.is_some() || sampled.is_some(),
        timings: Some(pg.timings.clone()),
        check: check.as_ref().ok().cloned(),
        trajectories: Some(trajs),
        reference_estimate: refest,
        sampled_reference: sampled,
    };
    let out = pg.stage("report", || report::write_report(&cert, &report_dir, &opts))?;
    pg.timings
        .push(("total".into(), t_all.elapsed().as_secs_f64()));
    let timings: serde_json::Map<String, serde_json::Value> = pg
        .timings
        .iter()
        .map(|(k, v)| (k.clone(), serde_json::json!(v)))
        .collect();
    write_json(&args.out.join("timings.json"), &timings, true)?;

    // Summary.
    let sm = &cert.summary;
    println!("dosverify run: {} ({})", sys.spec.name, sys.file);
    match &sm.extension {
        Some(e) => println!(
            "  certified D⁺      {:.2} % of X (sound lower bound; D alone {:.2} %, ω2 = {}, c2 = {}; {} C5 layers)",
            100.0 * sm.certified_volume_fraction,
            100.0 * sm.omega_volume_fraction,
            report::num(sm.omega2),
            report::num(sm.c2),
            e.layers
        ),
        None => println!(
            "  certified D       {:.2} % of X (sound lower bound; ω2 = {}, c2 = {})",
            100.0 * sm.certified_volume_fraction,
            report::num(sm.omega2),
            report::num(sm.c2)
        ),
    }
    println!(
        "  ellipsoid E_c2    {:.2} % of X",
        100.0 * sm.ellipsoid_volume_fraction
    );
    if let (Some(f), Some(c)) = (out.reference_fraction, out.reference_covered) {
        let how = if ctrl.n > 3 {
            "sampled closed-loop estimate"
        } else {
            "grid estimate"
        };
        println!(
            "  reference DOS     {:.2} % of X ({how}, non-formal); {} covers {:.1} % of it",
            100.0 * f,
            ctrl.set_name(),
            100.0 * c
        );
    }
    let conds: Vec<String> = sm
        .conditions
        .iter()
        .map(|(k, v)| format!("{} {}", k.to_uppercase(), v.status))
        .collect();
    println!("  conditions        {}", conds.join(", "));
    match &check {
        Ok((true, _)) => println!("  checker           ACCEPTED"),
        Ok((false, m)) => println!("  checker           REJECTED: {m}"),
        Err(e) => println!("  checker           NOT RUN: {e}"),
    }
    if out.trajectories == 0 {
        println!("  simulation        none: sampling found no state of D (nothing was simulated)");
    } else {
        // Convergence within the steps and safety apart: a slow contraction near x* is not a
        // violation of the theorem, leaving U or X would be.
        println!(
            "  simulation        {}/{} trajectories from D⁺ converged within {} steps; {}/{} kept inputs in U and states in X",
            out.trajectories_ok, out.trajectories, args.steps, out.trajectories_safe, out.trajectories
        );
    }
    let t: Vec<String> = pg
        .timings
        .iter()
        .map(|(k, v)| format!("{k} {v:.1} s"))
        .collect();
    println!("  timings           {}", t.join(", "));
    println!("  report            {}", out.html.display());
    for w in &out.warnings {
        eprintln!("warning: {w}");
    }
    match check {
        Ok((true, _)) => Ok(()),
        Ok((false, m)) => Err(CliError::Failed(format!(
            "the independent checker rejected {}: {m}",
            cert_path.display()
        ))),
        Err(e) => Err(CliError::Failed(format!(
            "{} was not checked: {e}",
            cert_path.display()
        ))),
    }
}
