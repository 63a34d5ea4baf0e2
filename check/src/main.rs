//! Stand-alone checker binary `dosverify-check CERT.json [--json]` (exit 0 accepted, 1 rejected,
//! 2 unreadable input), so auditors can build only the checker crate.
#![forbid(unsafe_code)]

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::process::exit(dosverify_check::run_cli(&args));
}
