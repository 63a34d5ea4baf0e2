//! Stand-alone checker binary: `dosverify-check CERT.json [--json]` (exit 0 accepted, 1 rejected,
//! 2 unreadable input). Auditors can build only this crate.
#![forbid(unsafe_code)]

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::process::exit(dosverify_check::run_cli(&args));
}
