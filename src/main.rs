//! The `dosverify` binary: parses the command line and maps errors to exit codes (0, 1, 2, and
//! 3 for a sharded certification's next round).

use clap::Parser;

fn main() {
    let cli = dosverify::cli::Cli::parse();
    if let Err(e) = dosverify::cli::dispatch(&cli) {
        match &e {
            // Not an error: the next round of a sharded certification.
            dosverify::error::CliError::NextRound(m) => eprintln!("{m}"),
            e => eprintln!("error: {e}"),
        }
        std::process::exit(e.exit_code());
    }
}
