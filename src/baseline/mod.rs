//! Quadratic Lyapunov baseline by SDP with certified levels c1, c2 (not built yet: the command says so plainly).

use crate::error::CliError;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct BaselineArgs {
    /// Input file.
    pub file: PathBuf,
}

pub fn run(_args: &BaselineArgs) -> Result<(), CliError> {
    Err(CliError::Failed(
        "`dosverify baseline` is not built yet".into(),
    ))
}
