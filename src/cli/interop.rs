//! The interoperability commands: `import` (an ONNX value network or policy into a model file,
//! with the tool's own baseline), `export-onnx` (a model's network as ONNX), `vnnlib` (the
//! VNN-COMP-style verifier) and `export-vnnlib` (a certificate's obligations as VNN-COMP
//! instances). Input errors are exit 2 naming the file and the field (the ONNX node, the
//! VNN-LIB line).

use crate::error::{CliError, InputError};
use crate::onnx::{model as onnx_model, read};
use crate::schema::{ModelFile, PolicySpec, MODEL_SCHEMA_VERSION};
use crate::system::System;
use crate::vnnlib::verify::{self, Answer};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NetKind {
    /// The value network ω̃ (input 2n) or ω (input n).
    Value,
    /// The closed-loop policy π̃ (input n, output m).
    Policy,
}

#[derive(clap::Args, Debug)]
pub struct ImportArgs {
    /// The ONNX network.
    pub file: PathBuf,
    /// What the network is.
    #[arg(long = "as", value_enum)]
    pub kind: NetKind,
    /// The system file (required for `--as value`; for `--as policy` it must equal the model's).
    #[arg(long)]
    pub system: Option<PathBuf>,
    /// `--as policy`: the model (value network, baseline) the policy is added to.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// `--as policy`: an ONNX value network to import along with the policy (instead of --model).
    #[arg(long)]
    pub value: Option<PathBuf>,
    /// `--as policy`: "none" (u = clamp_U(π̃(x))) or "equilibrium" (u = clamp_U(u* + π̃(x) − π̃(x*))).
    #[arg(long, default_value = "none")]
    pub centre: String,
    /// Compute baseline and α even when the file carries the metadata of `export-onnx`.
    #[arg(long)]
    pub recompute_baseline: bool,
    /// Output model file.
    #[arg(short, long)]
    pub output: PathBuf,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(clap::Args, Debug)]
pub struct ExportOnnxArgs {
    /// The model file.
    pub file: PathBuf,
    /// Which network.
    #[arg(long = "as", value_enum)]
    pub kind: NetKind,
    /// Output ONNX file.
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct VnnlibArgs {
    /// The ONNX network.
    pub onnx: PathBuf,
    /// The VNN-LIB property (the violation to search for).
    pub property: PathBuf,
    /// Time limit in seconds (the answer is then `timeout`).
    #[arg(long)]
    pub timeout: Option<f64>,
    /// Result file in VNN-COMP's format.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Seed of the falsification samples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Memory budget of the branch-and-bound queue (MiB; default a quarter of the machine).
    #[arg(long)]
    pub memory_mb: Option<u64>,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(clap::Args, Debug)]
pub struct ExportVnnlibArgs {
    /// The certificate.
    pub file: PathBuf,
    /// Output directory (onnx/, vnnlib/, instances.csv).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Leaves per instance.
    #[arg(long, default_value_t = 16)]
    pub group: usize,
    /// The per-instance timeout written to instances.csv (seconds).
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
}

fn onnx_error(file: &Path, e: String) -> CliError {
    InputError::new(file.display().to_string(), "graph", e).into()
}

/// The model of an ONNX value network for `sys`: the network, and baseline, `α` and training
/// metadata either from the file's `dosverify.model` entry (when it was written by
/// `export-onnx` for this very system and `recompute` is off) or computed as `train` does.
pub fn value_model(
    file: &Path,
    sys: &System,
    recompute: bool,
) -> Result<(ModelFile, String), CliError> {
    let imp = read::read(file)?;
    let (network, how) = onnx_model::value_network(&imp, sys.n).map_err(|e| onnx_error(file, e))?;
    crate::certify::net::StateNet::new(&network, sys.n).map_err(|e| onnx_error(file, e))?;
    let meta: Option<serde_json::Value> = imp
        .meta(onnx_model::META_KEY)
        .and_then(|s| serde_json::from_str(s).ok());
    let reuse = meta.filter(|m| {
        !recompute
            && serde_json::from_value::<crate::schema::SystemSpec>(m["system"].clone()).ok()
                == Some(sys.spec.clone())
    });
    let (alpha, baseline, training, note) = match reuse {
        Some(m) => {
            let parse = |k: &str| {
                m.get(k).cloned().ok_or_else(|| {
                    InputError::new(
                        file.display().to_string(),
                        format!("metadata {}.{k}", onnx_model::META_KEY),
                        "missing",
                    )
                })
            };
            let alpha = serde_json::from_value(parse("alpha")?).map_err(|e| {
                InputError::new(file.display().to_string(), "metadata alpha", e.to_string())
            })?;
            let baseline = serde_json::from_value(parse("baseline")?).map_err(|e| {
                InputError::new(
                    file.display().to_string(),
                    "metadata baseline",
                    e.to_string(),
                )
            })?;
            (
                alpha,
                baseline,
                parse("training")?,
                "baseline, α and training metadata from the file (written by export-onnx for \
                 this system)"
                    .to_string(),
            )
        }
        None => {
            let baseline = crate::train::baseline_for_training(sys)?;
            let settings = crate::train::TrainSettings::from_system(sys)?;
            let alpha = crate::train::alpha_spec(sys, &baseline, &settings)?;
            let training = serde_json::json!({
                "source": "onnx",
                "file": file.display().to_string(),
                "embedding": how,
                "baseline_source": baseline.design,
            });
            (
                alpha,
                baseline,
                training,
                "baseline and α computed by the tool (as train does)".to_string(),
            )
        }
    };
    Ok((
        ModelFile {
            format: "dosverify-model".into(),
            schema_version: MODEL_SCHEMA_VERSION,
            tool_version: crate::TOOL_VERSION.into(),
            system: sys.spec.clone(),
            alpha,
            baseline,
            embedding: "hyper-interval".into(),
            network,
            training,
            policy: None,
        },
        format!("{how}; {note}"),
    ))
}

pub fn run_import(a: &ImportArgs) -> Result<(), CliError> {
    let say = |m: &str| {
        if !a.quiet {
            println!("{m}");
        }
    };
    let sys_of = |p: &Path| System::load(p);
    let model = match a.kind {
        NetKind::Value => {
            let sp = a.system.as_ref().ok_or_else(|| {
                InputError::new("command line", "--system", "--as value needs --system FILE")
            })?;
            let sys = sys_of(sp)?;
            let (model, how) = value_model(&a.file, &sys, a.recompute_baseline)?;
            say(&format!(
                "import     {} as the value network: {how}",
                a.file.display()
            ));
            model
        }
        NetKind::Policy => {
            if a.centre != "none" && a.centre != "equilibrium" {
                return Err(InputError::new(
                    "command line",
                    "--centre",
                    format!("\"{}\" is not one of none, equilibrium", a.centre),
                )
                .into());
            }
            let mut model = match (&a.model, &a.value) {
                (Some(mp), None) => {
                    let m: ModelFile = crate::error::read_json(mp)?;
                    if let Some(sp) = &a.system {
                        let sys = sys_of(sp)?;
                        if sys.spec != m.system {
                            return Err(InputError::new(
                                sp.display().to_string(),
                                "",
                                format!("differs from the system of {}", mp.display()),
                            )
                            .into());
                        }
                    }
                    m
                }
                (None, Some(vp)) => {
                    let sp = a.system.as_ref().ok_or_else(|| {
                        InputError::new("command line", "--system", "--value needs --system FILE")
                    })?;
                    let sys = sys_of(sp)?;
                    value_model(vp, &sys, a.recompute_baseline)?.0
                }
                _ => {
                    return Err(InputError::new(
                        "command line",
                        "--model",
                        "--as policy needs the value network: --model MODEL.json or --value \
                         VALUE.onnx (with --system)",
                    )
                    .into())
                }
            };
            let sys = System::from_spec(model.system.clone(), "model.system")?;
            let imp = read::read(&a.file)?;
            let net = onnx_model::policy_network(&imp, sys.n, sys.m)
                .map_err(|e| onnx_error(&a.file, e))?;
            // Informational: where the network's own range leaves U, clamp_U changes it.
            let range = imp.graph.outputs_interval(&sys.domain);
            if range
                .iter()
                .zip(&sys.input_box)
                .any(|(r, u)| !r.subset_of(u))
            {
                say("note       the network's outputs over X (interval bounds) reach outside U: the \
                     policy is clamp_U of the network, as the model format defines");
            }
            say(&format!(
                "import     {} as the policy (centre \"{}\"): {} → {} ({} layers)",
                a.file.display(),
                a.centre,
                sys.n,
                sys.m,
                net.layers.len()
            ));
            model.policy = Some(PolicySpec {
                network: net,
                centre: a.centre.clone(),
            });
            model
        }
    };
    crate::error::write_atomic(&a.output, crate::train::model_to_string(&model))?;
    say(&format!("model      {}", a.output.display()));
    Ok(())
}

pub fn run_export_onnx(a: &ExportOnnxArgs) -> Result<(), CliError> {
    let model: ModelFile = crate::error::read_json(&a.file)?;
    let bytes = match a.kind {
        NetKind::Value => onnx_model::export_value(&model),
        NetKind::Policy => onnx_model::export_policy(&model).ok_or_else(|| {
            InputError::new(
                a.file.display().to_string(),
                "policy",
                "the model has no policy",
            )
        })?,
    };
    crate::error::write_atomic(&a.output, bytes)?;
    println!("onnx       {}", a.output.display());
    Ok(())
}

/// Read a network and a property and verify it.
pub fn vnnlib_answer(
    onnx: &Path,
    property: &Path,
    st: &verify::Settings,
) -> Result<(Answer, verify::Stats), CliError> {
    let imp = read::read(onnx)?;
    let pfile = property.display().to_string();
    let text = std::fs::read_to_string(property)
        .map_err(|e| InputError::new(&pfile, "", format!("cannot read: {e}")))?;
    let prop = crate::vnnlib::parse(&text, &pfile, imp.graph.n_inputs, imp.graph.outputs.len())?;
    Ok(verify::verify(&imp.graph, &prop, st))
}

pub fn run_vnnlib(a: &VnnlibArgs) -> Result<(), CliError> {
    let mut st = verify::Settings {
        timeout: a.timeout.map(Duration::from_secs_f64),
        seed: a.seed,
        progress: !a.quiet,
        ..Default::default()
    };
    if let Some(mb) = a.memory_mb {
        st.memory_mb = mb.max(1);
    }
    if a.timeout.is_some_and(|t| !(t > 0.0) || !t.is_finite()) {
        return Err(
            InputError::new("command line", "--timeout", "must be a positive number").into(),
        );
    }
    let (ans, stats) = vnnlib_answer(&a.onnx, &a.property, &st)?;
    if let Some(o) = &a.output {
        crate::error::write_atomic(o, ans.result_file())?;
    }
    let why = match &ans {
        Answer::Unknown(w) => format!(" ({w})"),
        _ => String::new(),
    };
    println!("{}{why}", ans.word());
    if !a.quiet {
        eprintln!(
            "vnnlib: {} boxes ({} refuted), queue at most {}, {:.2} s",
            stats.boxes, stats.refuted_boxes, stats.max_queue, stats.seconds
        );
    }
    Ok(())
}

pub fn run_export_vnnlib(a: &ExportVnnlibArgs) -> Result<(), CliError> {
    let cert: crate::schema::Certificate = crate::error::read_json(&a.file)?;
    let file = a.file.display().to_string();
    let inst = crate::vnnlib::export::export(&cert, &file, &a.output, a.group, a.timeout)?;
    let count = |c: &str| {
        inst.iter()
            .filter(|i| i.condition == c)
            .map(|i| i.leaves)
            .sum::<usize>()
    };
    println!(
        "export     {} instances in {} (leaves: C2 {}, C3 {}, C4 {}, C4 excluded {}); instances.csv",
        inst.len(),
        a.output.display(),
        count("C2"),
        count("C3"),
        count("C4"),
        count("C4-excluded")
    );
    use crate::partition::AsIndex;
    let n = cert.theorem.x_eq.len();
    let with_policy = cert
        .conditions
        .c4
        .index(n, &file, "conditions.c4")?
        .leaves()
        .iter()
        .filter(|(_, l)| l.t == crate::schema::LeafKind::Proved && l.w.is_some())
        .count();
    if with_policy > 0 {
        println!(
            "           {with_policy} proved C4 leaves with the policy as witness are not exported (the step graph takes a constant input)"
        );
    }
    Ok(())
}
