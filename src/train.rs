//! Value-function data generation and physics-informed training (not built yet: the command says so plainly).

use crate::error::CliError;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Input file.
    pub file: PathBuf,
}

pub fn run(_args: &TrainArgs) -> Result<(), CliError> {
    Err(CliError::Failed(
        "`dosverify train` is not built yet".into(),
    ))
}
