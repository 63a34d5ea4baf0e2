//! Audit report with figures (not built yet: the command says so plainly).

use crate::error::CliError;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Input file.
    pub file: PathBuf,
}

pub fn run(_args: &ReportArgs) -> Result<(), CliError> {
    Err(CliError::Failed(
        "`dosverify report` is not built yet".into(),
    ))
}
