//! The `dosverify` binary: parses the command line and maps errors to exit codes.

use clap::Parser;

fn main() {
    let cli = dosverify::cli::Cli::parse();
    if let Err(e) = dosverify::cli::dispatch(&cli) {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}
