//! Command-line interface: the subcommands of the pipeline and their exit codes (0 success,
//! 1 failure while running, 2 bad input, 3 a sharded certification's next round). The glue of
//! `baseline`, `certify`, `merge` and `diff` lives in this module's files (so the library modules
//! never import each other upwards); `train`, `simulate`, `report` and `run` own their argument
//! structs.

mod baseline;
mod certify;
mod deps;
mod diff;
mod interop;
mod merge;
pub use baseline::{run as run_baseline, BaselineArgs};
pub use certify::{print_outcome, run as run_certify, CertifyArgs};
pub use deps::{DepsArgs, DEPS_SCRIPT};
pub use diff::{run as run_diff, DiffArgs};
pub use interop::{value_model, vnnlib_answer, NetKind};
pub use merge::{run as run_merge, MergeArgs};

use crate::error::CliError;
use crate::system::{self, System};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "dosverify",
    version = version_text(),
    about = "Find, certify and use the domain of stabilization of x+ = f(x,u) with inputs in a box"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Validate a system file and print dimensions, equilibrium residual and linearization.
    System(SystemArgs),
    /// Quadratic Lyapunov baseline (K, P by SDP or LQR) with certified levels c1, c2.
    Baseline(baseline::BaselineArgs),
    /// Generate value-function data and train the neural value function.
    Train(crate::train::TrainArgs),
    /// Prove conditions C1–C5 for a trained model and write a certificate (or, with --plan and
    /// --shard, the plan and the shard jobs of a sharded certification).
    Certify(certify::CertifyArgs),
    /// Merge the parts of a round of sharded certification into the certificate (exit 0), or
    /// write the next round's plan when a level must shrink (exit 3).
    Merge(merge::MergeArgs),
    /// Re-verify a certificate with the independent checker.
    Check(CheckArgs),
    /// Compare two certificates (what got worse?) with optional regression gates.
    Diff(diff::DiffArgs),
    /// Simulate the certified closed loop.
    Simulate(crate::simulate::SimulateArgs),
    /// Write an audit report (HTML + Markdown + figures).
    Report(crate::report::ReportArgs),
    /// Everything: baseline, train, certify, check, simulate, report.
    Run(crate::run::RunArgs),
    /// Import an ONNX value network (or policy) into a model file, with the tool's baseline.
    Import(interop::ImportArgs),
    /// Write a model's value network (or policy) as ONNX.
    ExportOnnx(interop::ExportOnnxArgs),
    /// Verify a VNN-LIB property of an ONNX network (VNN-COMP style: unsat, sat, unknown, timeout).
    Vnnlib(interop::VnnlibArgs),
    /// Write a certificate's proof obligations as ONNX + VNN-LIB instances (with instances.csv).
    ExportVnnlib(interop::ExportVnnlibArgs),
    /// Write a certificate's controller for a device: C99 without heap, no_std Rust, or JSON
    /// tables (bit-identical to the tool's controller).
    ExportController(crate::export::ExportControllerArgs),
    /// The Debian packages the build (or, with --runtime, the binary) needs: report, list or
    /// install them (scripts/deps.sh of this version).
    Deps(deps::DepsArgs),
}

/// `dosverify --version`: the tool, the schema versions it reads and writes, and its checker.
/// Built once (clap wants a `'static` string); the versions are constants of the two crates.
pub fn version_text() -> &'static str {
    use dosverify_check::schema::{CERT_SCHEMA_VERSION, MODEL_SCHEMA_VERSION};
    static TEXT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TEXT.get_or_init(|| {
        format!(
            "{tool}\n\
             certificates: writes schema_version {CERT_SCHEMA_VERSION}; reads {reads} \
             (diff also reads 1 as OLD)\n\
             models: writes and reads schema_version {MODEL_SCHEMA_VERSION}\n\
             checker: {checker}",
            tool = crate::TOOL_VERSION,
            checker = dosverify_check::version::describe(),
            reads = dosverify_check::version::read_versions(),
        )
    })
}

#[derive(clap::Args, Debug)]
pub struct SystemArgs {
    /// System description (JSON).
    pub file: PathBuf,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug)]
pub struct CheckArgs {
    /// Certificate (JSON).
    pub file: PathBuf,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
    /// Also write a JUnit XML report (one test case per verified step or condition).
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
}

fn fmt_mat(m: &nalgebra::DMatrix<f64>) -> String {
    let rows: Vec<String> = (0..m.nrows())
        .map(|i| {
            let r: Vec<String> = (0..m.ncols())
                .map(|j| format!("{}", round_sig(m[(i, j)])))
                .collect();
            format!("[{}]", r.join(", "))
        })
        .collect();
    format!("[{}]", rows.join(", "))
}

fn round_sig(x: f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    let s = 10f64.powi(12 - x.abs().log10().ceil() as i32);
    (x * s).round() / s
}

fn run_system(args: &SystemArgs) -> Result<(), CliError> {
    let sys = System::load(&args.file)?;
    let (a, b) = sys.linearization();
    let eig = system::eigenvalues(&a);
    let stab = system::stabilizable(&a, &b);
    if args.json {
        let v = serde_json::json!({
            "name": sys.spec.name,
            "states": sys.spec.states,
            "inputs": sys.spec.inputs,
            "n": sys.n,
            "m": sys.m,
            "x_eq": sys.x_eq,
            "u_eq": sys.u_eq,
            "equilibrium_residual": sys.equilibrium_residual,
            "A": (0..sys.n).map(|i| (0..sys.n).map(|j| a[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "B": (0..sys.n).map(|i| (0..sys.m).map(|j| b[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "eigenvalues": eig.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
            "stabilizable": stab,
            "hull_exact": sys.hull_exact,
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
        return Ok(());
    }
    println!("system    {}  ({})", sys.spec.name, sys.file);
    println!("states    n = {}: {}", sys.n, sys.spec.states.join(", "));
    println!("inputs    m = {}: {}", sys.m, sys.spec.inputs.join(", "));
    let bx = |v: &[crate::interval::Interval]| {
        v.iter()
            .map(|i| format!("[{}, {}]", i.lo, i.hi))
            .collect::<Vec<_>>()
            .join(" x ")
    };
    println!("U         {}", bx(&sys.input_box));
    println!("X         {}", bx(&sys.domain));
    println!("x*        {:?}   u* {:?}", sys.x_eq, sys.u_eq);
    println!(
        "residual  |f(x*,u*) - x*| = {:.3e}",
        sys.equilibrium_residual
    );
    println!("A = {}", fmt_mat(&a));
    println!("B = {}ᵀ", fmt_mat(&b.transpose()));
    let es: Vec<String> = eig
        .iter()
        .map(|c| {
            if c.im.abs() < 1e-12 {
                format!("{:.4}", c.re)
            } else {
                format!("{:.4}{:+.4}i", c.re, c.im)
            }
        })
        .collect();
    println!(
        "eig(A)    {}   (|λ| max = {:.4})",
        es.join(", "),
        eig.iter().map(|c| c.norm()).fold(0.0, f64::max)
    );
    let unstable = eig.iter().any(|c| c.norm() >= 1.0);
    if sys.m == 0 {
        println!(
            "autonomous system (no inputs): x* is {} by its linearization; the certified set is \
             an inner estimate of its domain of attraction",
            if unstable {
                "NOT asymptotically stable"
            } else {
                "asymptotically stable"
            }
        );
        println!("F{{x}} = {{f(x)}} (a point: no inputs)");
        return Ok(());
    }
    println!(
        "x* is {} without control; (A, B) is {}",
        if unstable { "unstable" } else { "stable" },
        if stab {
            "stabilizable"
        } else {
            "NOT stabilizable"
        }
    );
    println!(
        "F{{x}} hull {}",
        if sys.hull_exact {
            "exact (each input enters each component once, affinely)"
        } else {
            "over-approximated by interval evaluation"
        }
    );
    Ok(())
}

fn run_check(args: &CheckArgs) -> Result<(), CliError> {
    if let Some(junit) = &args.junit {
        return run_check_junit(args, junit);
    }
    let mut a = vec![args.file.display().to_string()];
    if args.json {
        a.push("--json".into());
    }
    match dosverify_check::run_cli(&a) {
        0 => Ok(()),
        2 => Err(CliError::Input(crate::error::InputError::new(
            args.file.display().to_string(),
            "",
            "unreadable certificate",
        ))),
        _ => Err(CliError::Failed("certificate REJECTED".into())),
    }
}

/// `check --junit`: as `dosverify_check::run_cli` (same output, same exit codes), plus the
/// JUnit file (`crate::diff::render::junit_check`).
fn run_check_junit(args: &CheckArgs, junit: &std::path::Path) -> Result<(), CliError> {
    let file = args.file.display().to_string();
    let res = dosverify_check::check_file(&args.file);
    let xml = crate::diff::render::junit_check(&file, res.as_ref().map_err(|e| e.as_str()));
    std::fs::write(junit, xml)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", junit.display())))?;
    match res {
        Err(e) => Err(CliError::Input(crate::error::InputError::new(
            file,
            "",
            format!("unreadable certificate: {e}"),
        ))),
        Ok(rep) => {
            for w in &rep.warnings {
                eprintln!("warning: {w}");
            }
            if args.json {
                println!("{}", rep.to_json());
            } else {
                print!("{}", rep.to_text());
            }
            if rep.accepted {
                Ok(())
            } else {
                Err(CliError::Failed("certificate REJECTED".into()))
            }
        }
    }
}

/// `certify` validates the model's embedded system and network under the names `model.system`
/// and `model`; name the model file instead, with the field's full path in it.
fn in_model_file(e: CliError, file: &std::path::Path) -> CliError {
    match e {
        CliError::Input(mut ie) if ie.file == "model.system" || ie.file == "model" => {
            let prefix = if ie.file == "model.system" {
                "model.system"
            } else {
                ""
            };
            ie.field = match (prefix, ie.field.is_empty()) {
                ("", _) => ie.field,
                (p, true) => p.to_string(),
                (p, false) => format!("{p}.{}", ie.field),
            };
            ie.file = file.display().to_string();
            CliError::Input(ie)
        }
        e => e,
    }
}

/// Run the parsed command; the caller maps the error to an exit code.
pub fn dispatch(cli: &Cli) -> Result<(), CliError> {
    crate::progress::set_quiet(match &cli.command {
        Command::Baseline(a) => a.quiet || a.json,
        Command::Train(a) => a.quiet,
        Command::Certify(a) => a.quiet,
        Command::Merge(a) => a.quiet,
        Command::Run(a) => a.quiet,
        Command::Import(a) => a.quiet,
        Command::Vnnlib(a) => a.quiet,
        _ => false,
    });
    match &cli.command {
        Command::System(a) => run_system(a),
        Command::Baseline(a) => baseline::run(a),
        Command::Train(a) => crate::train::run(a),
        Command::Certify(a) => certify::run(a).map_err(|e| in_model_file(e, &a.file)),
        Command::Merge(a) => merge::run(a),
        Command::Check(a) => run_check(a),
        Command::Diff(a) => diff::run(a),
        Command::Simulate(a) => crate::simulate::run(a),
        Command::Report(a) => crate::report::run(a),
        Command::Run(a) => crate::run::run(a),
        Command::Import(a) => interop::run_import(a),
        Command::ExportOnnx(a) => interop::run_export_onnx(a),
        Command::Vnnlib(a) => interop::run_vnnlib(a),
        Command::ExportVnnlib(a) => interop::run_export_vnnlib(a),
        Command::ExportController(a) => crate::export::run(a),
        Command::Deps(a) => deps::run(a),
    }
}
