//! Audit report of a certificate: a self-contained HTML page (figures inlined as SVG), a Markdown
//! summary, the figures as SVG and PNG, the controller as data and the simulated trajectories as
//! CSV. This file holds the arguments and options, the order of the document's sections, and the
//! files written. Guarantees: every number called "certified" or "proved" is read from the
//! certificate (whose claims the checker verifies); everything computed here — the reference DOS
//! estimate, closed-loop simulations, tree statistics, f64 level sets in the figures — is
//! labelled as an estimate or as evidence. A system without inputs is reported as a domain of
//! attraction (no inputs, no controller tables, no inputs figure). Timings appear only when given
//! (certificates carry none, so they stay byte-identical across runs). Output is deterministic
//! for a given certificate and seed.

mod contour;
mod extension;
mod figures;
mod panels;
mod render;
mod sections;

pub use render::num;

use crate::controller::Controller;
use crate::error::{CliError, InputError};
use crate::partition::Cert as Certificate;
use crate::reference::{self, ReferenceEstimate, ReferenceSettings};
use crate::simulate::{self, Policy, Trajectory};
use extension::Bands;
use figures::{dos_size, draw_dos, draw_inputs, draw_norms, figure};
use plotters::prelude::*;
use render::{render_html, render_markdown, Block};
use sections::unproved;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Certificate (JSON).
    pub file: PathBuf,
    /// Output directory.
    #[arg(short = 'o', long = "out", default_value = "report")]
    pub out: PathBuf,
    /// Stage timings to show (JSON object: stage name → seconds).
    #[arg(long)]
    pub timings: Option<PathBuf>,
    /// Closed-loop trajectories sampled in the certified set (D, or D⁺ with an extension).
    #[arg(long, default_value_t = 8)]
    pub samples: usize,
    /// Steps per trajectory.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Seed of the initial-state sampler.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip the (non-formal) reference DOS estimate.
    #[arg(long)]
    pub no_reference: bool,
}

/// What the report is given besides the certificate.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// How the certificate is referred to (its path).
    pub cert_name: String,
    /// The certificate's file, when there is one: `controller.json` names its SHA-256.
    pub cert_file: Option<PathBuf>,
    pub samples: usize,
    pub steps: usize,
    pub seed: u64,
    pub reference: bool,
    /// Stage name → seconds, shown in a section of their own.
    pub timings: Option<Vec<(String, f64)>>,
    /// Result of the independent checker, if it was run: (accepted, message).
    pub check: Option<(bool, String)>,
    /// Trajectories already simulated (by `run`); otherwise `samples` are drawn here.
    pub trajectories: Option<Vec<Trajectory>>,
    /// A reference estimate already computed (by `run`); otherwise computed here if asked.
    pub reference_estimate: Option<ReferenceEstimate>,
    /// The sampled reference (`n ≥ 4`) already computed (by `run`); otherwise computed here if
    /// asked.
    pub sampled_reference: Option<reference::SampledReference>,
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            cert_name: "certificate".into(),
            cert_file: None,
            samples: 8,
            steps: 1000,
            seed: 0,
            reference: true,
            timings: None,
            check: None,
            trajectories: None,
            reference_estimate: None,
            sampled_reference: None,
        }
    }
}

/// What was written, and the numbers `run` prints.
#[derive(Clone, Debug)]
pub struct ReportOutput {
    pub html: PathBuf,
    pub markdown: PathBuf,
    pub files: Vec<PathBuf>,
    pub reference_fraction: Option<f64>,
    /// Fraction of the reference estimate's cells whose centre is in the certified set.
    pub reference_covered: Option<f64>,
    pub trajectories: usize,
    pub trajectories_ok: usize,
    /// Trajectories whose inputs stayed in `U` and states in `X` with every promised layer
    /// drop and no controller failure (converged or not within the steps).
    pub trajectories_safe: usize,
    /// Figures that could not be drawn (e.g. no font installed), with the reason.
    pub warnings: Vec<String>,
}

/// What the report computed itself (evidence and estimates, not claims).
pub(super) struct Evidence {
    pub trajs: Vec<Trajectory>,
    pub reference: Option<ReferenceEstimate>,
    /// Share of the reference estimate's cells whose centre is in the certified set.
    pub covered: Option<f64>,
    /// The sampled reference (`n ≥ 4`).
    pub sampled: Option<reference::SampledReference>,
}

fn evidence(ctrl: &Controller, opts: &ReportOptions, warnings: &mut Vec<String>) -> Evidence {
    let trajs = match &opts.trajectories {
        Some(t) => t.clone(),
        None => {
            let x0s = simulate::sample_for_report(ctrl, opts.samples, opts.seed, 20_000);
            simulate::simulate_with(ctrl, &x0s, opts.steps, Policy::Certified, 1e-3)
        }
    };
    let reference = if let Some(e) = &opts.reference_estimate {
        Some(e.clone())
    } else if opts.reference && ctrl.n <= 3 {
        match reference::estimate_for_controller(ctrl, &ReferenceSettings::default()) {
            Ok(e) => Some(e),
            Err(e) => {
                warnings.push(format!("reference estimate: {e}"));
                None
            }
        }
    } else {
        None
    };
    let covered = reference
        .as_ref()
        .map(|e| e.covered_fraction(|x| ctrl.in_certified_set(x)));
    let sampled = match &opts.sampled_reference {
        Some(r) => Some(r.clone()),
        None if opts.reference && ctrl.n > 3 => Some(reference::sampled(
            ctrl,
            &reference::SampledSettings {
                seed: opts.seed,
                ..Default::default()
            },
        )),
        None => None,
    };
    Evidence {
        trajs,
        reference,
        covered,
        sampled,
    }
}

/// Write the report for `cert` into `dir` (created if needed).
pub fn write_report(
    cert: &Certificate,
    dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportOutput, CliError> {
    let ctrl = Controller::from_certificate_named(cert, &opts.cert_name)?;
    let figdir = dir.join("figures");
    std::fs::create_dir_all(&figdir)
        .map_err(|e| CliError::Failed(format!("cannot create {}: {e}", figdir.display())))?;
    let write = |p: &Path, s: &str| {
        std::fs::write(p, s)
            .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", p.display())))
    };
    let mut files = Vec::new();
    let mut warnings = Vec::new();
    let spec = &ctrl.system.spec;
    let auto = ctrl.m == 0;
    let set = ctrl.set_name();
    let ev = evidence(&ctrl, opts, &mut warnings);
    let trajs = &ev.trajs;
    let traj_ok = trajs.iter().filter(|t| t.ok()).count();
    let traj_safe = trajs
        .iter()
        .filter(|t| t.error.is_none() && t.inputs_in_u && t.states_in_x && t.layers_drop())
        .count();

    let mut b: Vec<Block> = Vec::new();
    let title = format!("dosverify report: {}", spec.name);
    b.push(Block::H(1, title.clone()));
    b.push(Block::P(format!(
        "Certificate `{}` (tool {}, schema {}), model SHA-256 `{}`.",
        opts.cert_name, cert.tool_version, cert.schema_version, cert.model_sha256
    )));
    b.push(Block::P(match &opts.check {
        Some((true, msg)) => format!("**Independent checker: ACCEPTED.** {msg}"),
        Some((false, msg)) => format!(
            "**Independent checker: REJECTED.** {msg} Nothing below is proved until the checker accepts the certificate."
        ),
        None => format!(
            "The independent checker was not run by this report: the statements below hold once `dosverify check {}` accepts the certificate.",
            opts.cert_name
        ),
    }));
    sections::theorem(&mut b, cert, &ctrl);
    let (indices, vrows) = sections::conditions(&mut b, cert, &ctrl, &opts.cert_name)?;
    sections::volumes(&mut b, cert, &ctrl, &ev, vrows);
    let bands = Bands::new(ctrl.extension_layers);
    if let Some((_, idx)) = indices.iter().find(|(name, _)| *name == "c5") {
        let facts = extension::analyse(idx, ctrl.extension_layers, ctrl.system.domain_volume());
        extension::section(&mut b, cert, &ctrl, &facts, &bands);
    }
    sections::unproved_regions(&mut b, cert, &ctrl, &indices);

    // Figures.
    b.push(Block::H(2, "Figures".into()));
    let panels = panels::build_panels(
        &ctrl,
        &indices[0].1,
        &cert.unproved,
        ev.reference.as_ref(),
        trajs,
        &bands,
    );
    if !panels.is_empty() {
        let size = dos_size(&panels, &bands, auto);
        let svg = figure!(figdir, "dos", size, files, warnings, |root| draw_dos(
            root, &panels, &bands, auto
        ));
        let what = if ctrl.n == 2 {
            "the state plane".to_string()
        } else {
            format!(
                "sections of the state space ({} fixed)",
                spec.states[2..].join(", ")
            )
        };
        let layers = if bands.count() > 0 {
            format!(
                ", the C5 reach leaves outside the proved parts of D by layer (purple, dark for the layers next to D; {} band{} of {} layer{})",
                bands.count(),
                if bands.count() == 1 { "" } else { "s" },
                bands.width,
                if bands.width == 1 { "" } else { "s" }
            )
        } else {
            String::new()
        };
        b.push(Block::Figure {
            file: "figures/dos.png".into(),
            caption: format!(
                "{} estimates in {what}: neural estimate boundary ω = ω2 (black), ellipsoid E_c2 (red; E_c1 light red), proved C4 leaves (green: dark where ω ≤ ω2 is proved){layers}, unknown leaves (orange) and refuted leaves (magenta), the non-formal reference estimate (blue outline){}.",
                if auto { "Domain-of-attraction" } else { "Domain-of-stabilization" },
                if ctrl.n == 2 { ", closed-loop trajectories (grey, dots at the start)" } else { "" }
            ),
            svg,
        });
    } else {
        b.push(Block::P(
            "No state-space figure for a one-dimensional state.".into(),
        ));
    }
    if !trajs.is_empty() {
        let svg = figure!(figdir, "norms", (900, 500), files, warnings, |root| {
            draw_norms(root, &ctrl, trajs)
        });
        b.push(Block::Figure {
            file: "figures/norms.png".into(),
            caption: format!(
                "State-norm profiles |x_k − x*| of {} closed-loop trajectories from states sampled in {set} (seed {}).",
                trajs.len(),
                opts.seed
            ),
            svg,
        });
        if auto {
            b.push(Block::P(
                "No inputs figure: the system has no inputs (x+ = f(x)).".into(),
            ));
        } else {
            let svg = figure!(
                figdir,
                "inputs",
                (900, 420 * ctrl.m as u32),
                files,
                warnings,
                |root| draw_inputs(root, &ctrl, trajs)
            );
            b.push(Block::Figure {
                file: "figures/inputs.png".into(),
                caption:
                    "Control inputs of the same trajectories; dashed red lines are the bounds of U."
                        .into(),
                svg,
            });
        }
    }

    simulation(&mut b, &ctrl, opts, trajs, traj_ok);

    // Timings.
    if let Some(t) = &opts.timings {
        b.push(Block::H(2, "Timings".into()));
        b.push(Block::Table(
            vec!["stage".into(), "seconds".into()],
            t.iter()
                .map(|(k, v)| vec![k.clone(), format!("{v:.2}")])
                .collect(),
        ));
    }
    b.push(Block::H(2, "Files".into()));
    b.push(Block::P(if auto {
        "`report.html` (this page, self-contained), `report.md`, `figures/*.svg` and `figures/*.png`, `controller.json` (the certified set as data, the tables of `dosverify export-controller --format json`: the levels and the C2, C4 and C5 trees in the certificate's preorder form, with no inputs since the system has none), `trajectories.csv`.".into()
    } else {
        "`report.html` (this page, self-contained), `report.md`, `figures/*.svg` and `figures/*.png`, `controller.json` (the switching controller as data, the tables of `dosverify export-controller --format json`: K, the levels, the C2, C4 and C5 trees in the certificate's preorder form, the witnesses, the C5 layers), `trajectories.csv`.".into()
    }));
    if !warnings.is_empty() {
        b.push(Block::H(2, "Warnings".into()));
        b.push(Block::Pre(warnings.join("\n")));
    }

    let md = dir.join("report.md");
    write(&md, &render_markdown(&b))?;
    let html = dir.join("report.html");
    write(&html, &render_html(&title, &b))?;
    // The compact tables of `export-controller --format json`, streamed.
    let cj = dir.join("controller.json");
    let sha = match &opts.cert_file {
        Some(p) => crate::export::sha256_file(p)
            .map_err(|e| CliError::Failed(format!("cannot read {}: {e}", p.display())))?,
        None => String::new(),
    };
    crate::export::write_json_file(&crate::export::tables(cert, &ctrl, sha), &cj)?;
    let csv = dir.join("trajectories.csv");
    write(&csv, &simulate::to_csv(&ctrl, trajs))?;
    files.extend([md.clone(), html.clone(), cj, csv]);
    files.sort();
    Ok(ReportOutput {
        html,
        markdown: md,
        files,
        reference_fraction: ev
            .reference
            .as_ref()
            .map(|e| e.volume_fraction)
            .or(ev.sampled.as_ref().map(|r| r.volume_fraction)),
        reference_covered: ev.covered.or(ev.sampled.as_ref().map(|r| r.covered)),
        trajectories: trajs.len(),
        trajectories_ok: traj_ok,
        trajectories_safe: traj_safe,
        warnings,
    })
}

/// "Closed-loop simulation": what was simulated, the checks, the table.
fn simulation(
    b: &mut Vec<Block>,
    ctrl: &Controller,
    opts: &ReportOptions,
    trajs: &[Trajectory],
    traj_ok: usize,
) {
    let set = ctrl.set_name();
    b.push(Block::H(2, "Closed-loop simulation".into()));
    if trajs.is_empty() {
        b.push(Block::P(format!(
            "No initial state of {set} was found by sampling X; nothing simulated."
        )));
        return;
    }
    let picks = if ctrl.has_extension() {
        "for the figures, a third of them from D⁺ \\ D (the C5 reach leaves) and half of the rest from D \\ E_c2 when possible"
    } else {
        "for the figures, half of them from D \\ E_c2 when possible"
    };
    let under = if ctrl.m == 0 {
        "under x+ = f(x) (no inputs; the modes name the condition that applies)"
    } else {
        "under the certified switching controller"
    };
    let inputs = if ctrl.m == 0 {
        "every state in X"
    } else {
        "every input in U and every state in X"
    };
    b.push(Block::P(format!(
        "{} initial states drawn in X and kept when the certified set contains them (x ∈ {set} in f64; {picks}), {} steps each {under}: **{traj_ok} of {} converged** (|x_T − x*| < 1e-3) with {inputs} (`ν↓`: after entering E_c1, ν shrank by the factor 1−κ at every step, as C1 promises). Simulation is evidence, not proof. All steps are in `trajectories.csv`.",
        trajs.len(),
        opts.steps,
        trajs.len()
    )));
    let checked: usize = trajs.iter().map(|t| t.extension_checked).sum();
    if ctrl.has_extension() {
        let bad: usize = trajs.iter().map(|t| t.layer_violations.len()).sum();
        let started = trajs
            .iter()
            .filter(|t| {
                t.modes
                    .first()
                    .is_some_and(|m| m.is_some_and(|m| !m.in_d()))
            })
            .count();
        let most = trajs.iter().map(|t| t.mode_counts().c5).max().unwrap_or(0);
        b.push(Block::P(format!(
            "Extension (C5): {started} trajectories started in D⁺ \\ D; **{} of {checked} extension steps reached D or a strictly lower layer** (`L↓`; C5 promises all of them), at most {most} step{} spent in the extension (the theorem allows {}). `c5` counts extension steps, `L0` is the starting layer, `→D` the first step in D.",
            checked - bad,
            if most == 1 { " was" } else { "s were" },
            ctrl.extension_layers
        )));
    }
    b.push(Block::Pre(simulate::table(trajs)));
}

/// Read a timings file: a JSON object of stage name → seconds.
pub fn read_timings(path: &Path) -> Result<Vec<(String, f64)>, InputError> {
    let v: serde_json::Map<String, serde_json::Value> = crate::error::read_json(path)?;
    v.into_iter()
        .map(|(k, x)| match x.as_f64() {
            Some(s) => Ok((k, s)),
            None => Err(InputError::new(
                path.display().to_string(),
                k,
                "must be a number of seconds",
            )),
        })
        .collect()
}

pub fn run(args: &ReportArgs) -> Result<(), CliError> {
    let name = args.file.display().to_string();
    let cert: Certificate = crate::error::read_json(&args.file)?;
    if args.steps == 0 {
        return Err(InputError::new("command line", "--steps", "must be at least 1").into());
    }
    let timings = match &args.timings {
        Some(p) => Some(read_timings(p)?),
        None => None,
    };
    let opts = ReportOptions {
        cert_name: name,
        cert_file: Some(args.file.clone()),
        samples: args.samples,
        steps: args.steps,
        seed: args.seed,
        reference: !args.no_reference,
        sampled_reference: None,
        timings,
        check: None,
        trajectories: None,
        reference_estimate: None,
    };
    let out = write_report(&cert, &args.out, &opts)?;
    for w in &out.warnings {
        eprintln!("warning: {w}");
    }
    println!("wrote {}", out.html.display());
    println!("wrote {}", out.markdown.display());
    Ok(())
}
