//! Quadratic Lyapunov baseline (TEMPORARY interface shim in main until the baseline branch
//! lands: `prove_for` returns an error, nothing is claimed).

use crate::error::{CliError, InputError};
use crate::schema::{BaselineSpec, C1Proof, Partition, SystemSpec};
use crate::system::System;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct BaselineArgs {
    /// Input file.
    pub file: PathBuf,
}

#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct BaselineSettings {}

impl BaselineSettings {
    pub fn from_spec(_s: &SystemSpec, _file: &str) -> Result<BaselineSettings, InputError> {
        Ok(BaselineSettings {})
    }
}

pub struct BaselineResult {
    pub spec: BaselineSpec,
    pub c1_proof: C1Proof,
    pub c2_proof: Partition,
}

pub fn prove_for(
    _sys: &System,
    _p: &[Vec<f64>],
    _k: &[Vec<f64>],
    _s: &BaselineSettings,
) -> Result<BaselineResult, CliError> {
    Err(CliError::Failed(
        "`dosverify baseline` is not built yet".into(),
    ))
}

pub fn run(_args: &BaselineArgs) -> Result<(), CliError> {
    Err(CliError::Failed(
        "`dosverify baseline` is not built yet".into(),
    ))
}
