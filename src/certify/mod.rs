//! Certifier: conditions C1–C4 by bound propagation and branch-and-bound (not built yet: the command says so plainly).

use crate::error::CliError;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct CertifyArgs {
    /// Input file.
    pub file: PathBuf,
}

pub fn run(_args: &CertifyArgs) -> Result<(), CliError> {
    Err(CliError::Failed(
        "`dosverify certify` is not built yet".into(),
    ))
}
