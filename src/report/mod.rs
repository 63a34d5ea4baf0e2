//! Audit report of a certificate: a self-contained HTML page (figures inlined as SVG), a Markdown
//! summary, the figures as SVG and PNG, the controller as data and the simulated trajectories as
//! CSV. Guarantees: every number called "certified" or "proved" is read from the certificate
//! (whose claims the checker verifies); everything computed here — the reference DOS estimate,
//! closed-loop simulations, f64 level sets in the figures — is labelled as an estimate or as
//! evidence. Timings appear only when given (certificates carry none, so they stay
//! byte-identical across runs). Output is deterministic for a given certificate and seed.

mod contour;
mod figures;
mod render;

pub use render::num;

use crate::controller::Controller;
use crate::error::{CliError, InputError};
use crate::partition::PartitionIndex;
use crate::reference::{self, ReferenceEstimate, ReferenceSettings};
use crate::schema::{Certificate, Leaf, LeafKind, Partition};
use crate::simulate::{self, Policy, Trajectory};
use figures::{build_panels, draw_dos, draw_inputs, draw_norms, figure};
use plotters::prelude::*;
use render::{boxs, mat, pct, render_html, render_markdown, vecs, vol, Block};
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
    /// Closed-loop trajectories sampled in D.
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
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            cert_name: "certificate".into(),
            samples: 8,
            steps: 1000,
            seed: 0,
            reference: true,
            timings: None,
            check: None,
            trajectories: None,
            reference_estimate: None,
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
    /// Figures that could not be drawn (e.g. no font installed), with the reason.
    pub warnings: Vec<String>,
}

/// Volume by leaf kind of a partition, as fractions of its region.
fn kind_volumes(idx: &PartitionIndex) -> Vec<(String, usize, f64)> {
    let total = vol(&idx.region);
    let mut acc: Vec<(String, usize, f64)> = Vec::new();
    for (b, l) in idx.leaves() {
        let v = vol(&b) / total;
        match acc.iter_mut().find(|(k, _, _)| k == l.t.name()) {
            Some(e) => {
                e.1 += 1;
                e.2 += v;
            }
            None => acc.push((l.t.name().to_string(), 1, v)),
        }
    }
    acc.sort_by(|a, b| a.0.cmp(&b.0));
    acc
}

pub(super) fn unproved(l: &Leaf) -> bool {
    l.t == LeafKind::Unknown || l.t == LeafKind::Refuted
}

// ---------------------------------------------------------------------------------------------
// The report.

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
    let th = &cert.theorem;
    let sm = &cert.summary;
    let sys = &ctrl.system;
    let spec = &sys.spec;

    // Evidence computed here.
    let trajs = match &opts.trajectories {
        Some(t) => t.clone(),
        None => {
            let x0s = simulate::sample_for_report(&ctrl, opts.samples, opts.seed, 20_000);
            simulate::simulate_with(&ctrl, &x0s, opts.steps, Policy::Certified, 1e-3)
        }
    };
    let traj_ok = trajs.iter().filter(|t| t.ok()).count();
    let reference = if let Some(e) = &opts.reference_estimate {
        Some(e.clone())
    } else if opts.reference && ctrl.n <= 3 {
        match reference::estimate_for_controller(&ctrl, &ReferenceSettings::default()) {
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

    // The theorem.
    let bound_steps = ((th.omega2 - th.omega1) / th.delta_omega).ceil().max(0.0)
        + ((th.c2 - th.c1) / th.delta_nu).ceil().max(0.0);
    let ubox = spec
        .input_box
        .iter()
        .map(|[a, c]| format!("[{}, {}]", num(*a), num(*c)))
        .collect::<Vec<_>>()
        .join(" × ");
    b.push(Block::H(2, "The theorem".into()));
    b.push(Block::P(format!(
        "System `{}`: x+ = f(x, u) with states ({}) and inputs ({}), f = ({}), inputs in U = {}, states in X = {}.",
        spec.name,
        spec.states.join(", "),
        spec.inputs.join(", "),
        spec.dynamics.join("; "),
        ubox,
        boxs(&spec.domain)
    )));
    b.push(Block::P(format!(
        "**Claim.** Every initial state in D = {{x ∈ X : ω(x) ≤ ω2}} ∪ E_c2, where ω is the certificate's neural network evaluated at (x, x) and E_c = {{x : (x−x*)ᵀP(x−x*) ≤ c}}, is steered to x* = {} by the switching controller — u = u* + K(x−x*) while ν(x) ≤ c1, the witness input of the C2 leaf containing x while c1 < ν(x) ≤ c2, and the witness input of the C4 leaf containing x otherwise — with every input in U and every state in X. It enters E_c1 within at most ⌈(ω2−ω1)/δω⌉ + ⌈(c2−c1)/δν⌉ = {} steps, after which ν decreases by the factor 1−κ = {} per step. D covers at least **{}** of X (sound lower bound from the proved C4 leaves marked `d`).",
        vecs(&th.x_eq),
        num(bound_steps),
        num(1.0 - th.kappa),
        pct(sm.certified_volume_fraction)
    )));
    b.push(Block::Table(
        vec!["quantity".into(), "value".into(), "meaning".into()],
        vec![
            vec![
                "x*, u*".into(),
                format!("{}, {}", vecs(&th.x_eq), vecs(&th.u_eq)),
                "equilibrium, f(x*, u*) = x*".into(),
            ],
            vec!["P".into(), mat(&th.p), "ν(x) = (x−x*)ᵀP(x−x*)".into()],
            vec![
                "K".into(),
                mat(&th.k),
                "local linear feedback u = u* + K(x−x*)".into(),
            ],
            vec![
                "c1".into(),
                num(th.c1),
                "C1: linear feedback contracts ν on E_c1".into(),
            ],
            vec!["κ".into(), num(th.kappa), "C1 contraction margin".into()],
            vec![
                "c2".into(),
                num(th.c2),
                "C2: a witness decreases ν on E_c2 \\ E_c1".into(),
            ],
            vec!["δν".into(), num(th.delta_nu), "C2 decrease per step".into()],
            vec![
                "ω1".into(),
                num(th.omega1),
                "C3: ω ≤ ω1 implies ν ≤ c2".into(),
            ],
            vec![
                "ω2".into(),
                num(th.omega2),
                "C4: a witness decreases ω on ω1 ≤ ω ≤ ω2".into(),
            ],
            vec![
                "δω".into(),
                num(th.delta_omega),
                "C4 decrease per step".into(),
            ],
        ],
    ));

    // Conditions.
    b.push(Block::H(2, "Conditions".into()));
    let parts: [(&str, &Partition, &str); 4] = [
        (
            "c1",
            &cert.conditions.c1.partition,
            "linear feedback on E_c1",
        ),
        ("c2", &cert.conditions.c2, "ellipsoid annulus c1 ≤ ν ≤ c2"),
        ("c3", &cert.conditions.c3, "inclusion {ω ≤ ω1} ⊆ E_c2"),
        (
            "c4",
            &cert.conditions.c4,
            "value-function annulus ω1 ≤ ω ≤ ω2",
        ),
    ];
    let mut rows = Vec::new();
    let mut vrows = Vec::new();
    let mut indices = Vec::new();
    for (name, p, what) in parts {
        let idx = PartitionIndex::new(p, ctrl.n, &opts.cert_name, &format!("conditions.{name}"))?;
        let s = sm.conditions.get(name);
        rows.push(vec![
            name.to_uppercase(),
            what.into(),
            s.map(|s| s.status.clone()).unwrap_or_else(|| "?".into()),
            s.map(|s| s.proved.to_string()).unwrap_or_default(),
            s.map(|s| s.excluded.to_string()).unwrap_or_default(),
            s.map(|s| s.unknown.to_string()).unwrap_or_default(),
            s.map(|s| s.refuted.to_string()).unwrap_or_default(),
            s.map(|s| num(s.target_level)).unwrap_or_default(),
            s.map(|s| num(s.certified_level)).unwrap_or_default(),
        ]);
        let kv = kind_volumes(&idx);
        let g = |k: &str| kv.iter().find(|e| e.0 == k).map(|e| e.2).unwrap_or(0.0);
        vrows.push(vec![
            name.to_uppercase(),
            boxs(&p.region),
            pct(g("proved") + g("local")),
            pct(g("excluded")),
            pct(g("unknown")),
            pct(g("refuted")),
        ]);
        indices.push((name, idx));
    }
    b.push(Block::Table(
        [
            "condition",
            "statement",
            "status",
            "proved",
            "excluded",
            "unknown",
            "refuted",
            "target level",
            "certified level",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    ));
    b.push(Block::P(format!(
        "C1 proves the contraction ν(f) ≤ (1−κ)ν on the local box x* ± {} from an interval closed-loop Jacobian (LMI with margin), and on the rest of E_c1 by boxes.",
        vecs(&cert.conditions.c1.local_radius)
    )));
    b.push(Block::P(
        "Leaf counts as the certificate states them (`proved` includes C1's `local` leaves). Excluded leaves lie outside the condition's level band; unknown and refuted leaves are admissible only because they are excluded at the certified (shrunk) levels.".into(),
    ));

    // Volumes.
    b.push(Block::H(2, "Volumes".into()));
    b.push(Block::P(
        "Share of each condition's region by leaf kind:".into(),
    ));
    b.push(Block::Table(
        [
            "condition",
            "region",
            "proved",
            "excluded",
            "unknown",
            "refuted",
        ]
        .map(String::from)
        .to_vec(),
        vrows,
    ));
    let mut vol_rows = vec![
        vec![
            "certified D (C4 leaves proved inside ω ≤ ω2)".into(),
            pct(sm.certified_volume_fraction),
            "**proved** lower bound".into(),
        ],
        vec![
            "{ω ≤ ω2} ∪ E_c2, Monte Carlo".into(),
            pct(sm.estimated_volume_fraction),
            "estimate (certifier)".into(),
        ],
        vec![
            "ellipsoid E_c2".into(),
            pct(sm.ellipsoid_volume_fraction),
            "analytic".into(),
        ],
    ];
    if let (Some(e), Some(c)) = (&reference, covered) {
        vol_rows.push(vec![
            format!(
                "reference DOS estimate ({} grid, {} seed cells)",
                e.cells
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join("×"),
                e.seed_cells
            ),
            pct(e.volume_fraction),
            "**non-formal** estimate".into(),
        ]);
        vol_rows.push(vec![
            "share of the reference estimate inside D".into(),
            pct(c),
            "f64 evaluation at cell centres".into(),
        ]);
    }
    b.push(Block::P("Fractions of vol(X):".into()));
    b.push(Block::Table(
        vec!["set".into(), "fraction".into(), "kind".into()],
        vol_rows,
    ));
    if let Some(e) = &reference {
        b.push(Block::P(format!(
            "The reference estimate is a grid dynamic program, not a proof: a cell of X joins when the image of its centre under some input of a grid of U (sized from the interval hull of f(x, U)) lands in a cell already in the set, starting from the cells in E_c1; deepest cell {} steps. It shows how much of the true domain of stabilization the certified set covers.",
            e.max_depth
        )));
    }

    // Unproved regions.
    b.push(Block::H(2, "Unproved regions".into()));
    let mut any_unproved = false;
    for (name, idx) in &indices {
        let leaves: Vec<(Vec<[f64; 2]>, &Leaf)> = idx
            .leaves()
            .into_iter()
            .filter(|(_, l)| unproved(l))
            .collect();
        if leaves.is_empty() {
            continue;
        }
        any_unproved = true;
        let xvol = sys.domain_volume();
        let total: f64 = leaves.iter().map(|(b, _)| vol(b)).sum();
        let mut hull: Vec<[f64; 2]> = leaves[0].0.clone();
        for (bx, _) in &leaves {
            for (h, v) in hull.iter_mut().zip(bx) {
                h[0] = h[0].min(v[0]);
                h[1] = h[1].max(v[1]);
            }
        }
        b.push(Block::H(
            3,
            format!("{}: {} leaves", name.to_uppercase(), leaves.len()),
        ));
        b.push(Block::P(format!(
            "Total volume {} of X, all within {}.",
            pct(total / xvol),
            boxs(&hull)
        )));
        let mut reasons: Vec<(String, usize, f64)> = Vec::new();
        for (bx, l) in &leaves {
            let why = format!(
                "{}: {}",
                l.t,
                l.why.clone().unwrap_or_else(|| "(no reason given)".into())
            );
            match reasons.iter_mut().find(|r| r.0 == why) {
                Some(r) => {
                    r.1 += 1;
                    r.2 += vol(bx);
                }
                None => reasons.push((why, 1, vol(bx))),
            }
        }
        reasons.sort_by(|a, c| c.2.total_cmp(&a.2).then(a.0.cmp(&c.0)));
        b.push(Block::Table(
            vec!["why".into(), "leaves".into(), "volume (of X)".into()],
            reasons
                .iter()
                .map(|(w, c, v)| vec![w.clone(), c.to_string(), pct(v / xvol)])
                .collect(),
        ));
        let mut largest = leaves.clone();
        largest.sort_by(|a, c| vol(&c.0).total_cmp(&vol(&a.0)));
        let shown = largest.len().min(20);
        b.push(Block::P(format!(
            "The {shown} largest (ν and ω at the centre in f64, to show where they sit relative to the levels):"
        )));
        b.push(Block::Table(
            [
                "box",
                "volume (of X)",
                "kind",
                "ν(centre)",
                "ω(centre)",
                "why",
                "counterexample x",
            ]
            .map(String::from)
            .to_vec(),
            largest[..shown]
                .iter()
                .map(|(bx, l)| {
                    let c: Vec<f64> = bx.iter().map(|[a, d]| 0.5 * (a + d)).collect();
                    vec![
                        boxs(bx),
                        pct(vol(bx) / xvol),
                        l.t.name().to_string(),
                        num(ctrl.nu(&c)),
                        num(ctrl.omega(&c)),
                        l.why.clone().unwrap_or_default(),
                        l.x.as_ref().map(|x| vecs(x)).unwrap_or_default(),
                    ]
                })
                .collect(),
        ));
    }
    if !cert.unproved.is_empty() {
        any_unproved = true;
        let xvol = sys.domain_volume();
        let ub = |r: &crate::schema::UnprovedRegion| -> Vec<[f64; 2]> {
            r.lo.iter().zip(&r.hi).map(|(a, c)| [*a, *c]).collect()
        };
        b.push(Block::H(
            3,
            format!(
                "Boxes the certifier gave up on: {} (listed in the certificate's `unproved`)",
                cert.unproved.len()
            ),
        ));
        let mut groups: Vec<(String, usize, f64, f64)> = Vec::new();
        for r in &cert.unproved {
            let key = format!("{} {}: {}", r.condition, r.kind, r.why);
            let v = vol(&ub(r));
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => {
                    g.1 += 1;
                    g.2 += v;
                    g.3 = g.3.min(r.forced_level);
                }
                None => groups.push((key, 1, v, r.forced_level)),
            }
        }
        groups.sort_by(|a, c| c.2.total_cmp(&a.2).then(a.0.cmp(&c.0)));
        b.push(Block::Table(
            [
                "condition, kind: why",
                "boxes",
                "volume (of X)",
                "lowest forced level",
            ]
            .map(String::from)
            .to_vec(),
            groups
                .iter()
                .map(|(k, c, v, f)| vec![k.clone(), c.to_string(), pct(v / xvol), num(*f)])
                .collect(),
        ));
        let mut largest: Vec<&crate::schema::UnprovedRegion> = cert.unproved.iter().collect();
        largest.sort_by(|a, c| vol(&ub(c)).total_cmp(&vol(&ub(a))));
        let shown = largest.len().min(20);
        b.push(Block::P(format!(
            "The {shown} largest; each lies outside the certified set at the final levels (the checker verifies this), and `forced level` is the bound that made the level shrink:"
        )));
        b.push(Block::Table(
            [
                "condition",
                "box",
                "volume (of X)",
                "kind",
                "forced level",
                "ω(centre)",
                "why",
            ]
            .map(String::from)
            .to_vec(),
            largest[..shown]
                .iter()
                .map(|r| {
                    let bx = ub(r);
                    let c: Vec<f64> = bx.iter().map(|[a, d]| 0.5 * (a + d)).collect();
                    vec![
                        r.condition.clone(),
                        boxs(&bx),
                        pct(vol(&bx) / xvol),
                        r.kind.name().to_string(),
                        num(r.forced_level),
                        if c.len() == ctrl.n {
                            num(ctrl.omega(&c))
                        } else {
                            "(wrong dimension)".into()
                        },
                        r.why.clone(),
                    ]
                })
                .collect(),
        ));
    }
    if !any_unproved {
        b.push(Block::P(
            "None: every leaf of every condition is proved or excluded.".into(),
        ));
    } else {
        b.push(Block::P(
            "These regions are not part of the certified set: the levels were shrunk until every unproved leaf is excluded, so they do not weaken the theorem, only the size of D.".into(),
        ));
    }

    // Figures.
    b.push(Block::H(2, "Figures".into()));
    let panels = build_panels(
        &ctrl,
        &indices[0].1,
        &cert.unproved,
        reference.as_ref(),
        &trajs,
    );
    if !panels.is_empty() {
        let w = 720 * panels.len() as u32;
        let hgt = if panels.len() == 1 { 788 } else { 740 };
        let svg = figure!(figdir, "dos", (w, hgt), files, warnings, |root| draw_dos(
            root, &panels
        ));
        let what = if ctrl.n == 2 {
            "the state plane".to_string()
        } else {
            format!(
                "sections of the state space ({} fixed)",
                spec.states[2..].join(", ")
            )
        };
        b.push(Block::Figure {
            file: "figures/dos.png".into(),
            caption: format!(
                "Domain-of-stabilization estimates in {what}: neural estimate boundary ω = ω2 (black), ellipsoid E_c2 (red; E_c1 light red), proved C4 leaves (green: dark where ω ≤ ω2 is proved), unknown leaves (orange) and refuted leaves (magenta), the non-formal reference estimate (blue outline){}.",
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
            draw_norms(root, &ctrl, &trajs)
        });
        b.push(Block::Figure {
            file: "figures/norms.png".into(),
            caption: format!(
                "State-norm profiles |x_k − x*| of {} closed-loop trajectories from states sampled in D (seed {}).",
                trajs.len(),
                opts.seed
            ),
            svg,
        });
        let svg = figure!(
            figdir,
            "inputs",
            (900, 420 * ctrl.m as u32),
            files,
            warnings,
            |root| draw_inputs(root, &ctrl, &trajs)
        );
        b.push(Block::Figure {
            file: "figures/inputs.png".into(),
            caption:
                "Control inputs of the same trajectories; dashed red lines are the bounds of U."
                    .into(),
            svg,
        });
    }

    // Simulation.
    b.push(Block::H(2, "Closed-loop simulation".into()));
    if trajs.is_empty() {
        b.push(Block::P(
            "No initial state of D was found by sampling X; nothing simulated.".into(),
        ));
    } else {
        b.push(Block::P(format!(
            "{} initial states drawn uniformly in X and kept when the controller has an input there (x ∈ D in f64; for the figures, half of them from D \\ E_c2 when possible), {} steps each under the certified switching controller: **{traj_ok} of {} converged** (|x_T − x*| < 1e-3) with every input in U and every state in X (`ν↓`: after entering E_c1, ν shrank by the factor 1−κ at every step, as C1 promises). Simulation is evidence, not proof. All steps are in `trajectories.csv`.",
            trajs.len(),
            opts.steps,
            trajs.len()
        )));
        b.push(Block::Pre(simulate::table(&trajs)));
    }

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
    b.push(Block::P(
        "`report.html` (this page, self-contained), `report.md`, `figures/*.svg` and `figures/*.png`, `controller.json` (the switching controller as data: K, the levels, every witness box with its input), `trajectories.csv`.".into(),
    ));
    if !warnings.is_empty() {
        b.push(Block::H(2, "Warnings".into()));
        b.push(Block::Pre(warnings.join("\n")));
    }

    let md = dir.join("report.md");
    write(&md, &render_markdown(&b))?;
    let html = dir.join("report.html");
    write(&html, &render_html(&title, &b))?;
    let cj = dir.join("controller.json");
    write(
        &cj,
        &serde_json::to_string_pretty(&ctrl.to_json()).expect("json"),
    )?;
    let csv = dir.join("trajectories.csv");
    write(&csv, &simulate::to_csv(&ctrl, &trajs))?;
    files.extend([md.clone(), html.clone(), cj, csv]);
    files.sort();
    Ok(ReportOutput {
        html,
        markdown: md,
        files,
        reference_fraction: reference.as_ref().map(|e| e.volume_fraction),
        reference_covered: covered,
        trajectories: trajs.len(),
        trajectories_ok: traj_ok,
        warnings,
    })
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
        samples: args.samples,
        steps: args.steps,
        seed: args.seed,
        reference: !args.no_reference,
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
