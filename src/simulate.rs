//! Closed-loop simulation under the certified controller (not built yet: the command says so plainly).

use crate::error::CliError;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Input file.
    pub file: PathBuf,
}

pub fn run(_args: &SimulateArgs) -> Result<(), CliError> {
    Err(CliError::Failed(
        "`dosverify simulate` is not built yet".into(),
    ))
}
