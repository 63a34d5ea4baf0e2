//! dosverify-check: the independent checker for dosverify certificates. It depends on nothing of
//! the certifier: its interval arithmetic, expression evaluation, network evaluation and bounds
//! are its own; it shares only the plain-data schema, the strict JSON reader and the expression
//! syntax tree. Guarantee: a certificate is ACCEPTED only if every claim re-verifies (see
//! `verify` and certs/SCHEMA.md).
#![forbid(unsafe_code)]
// `!(a <= b)` is deliberate throughout: a NaN must make a claim fail, never pass.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Dense index arithmetic over small matrices reads better with explicit ranges.
#![allow(clippy::needless_range_loop)]

pub mod eval;
pub mod expr;
pub mod interval;
pub mod json;
pub mod linalg;
pub mod net;
pub mod nodes;
pub mod policy;
pub mod schema;
pub mod verify;
pub mod version;

pub use verify::{check, check_file, model_sha256, Report};

const USAGE: &str = "usage: dosverify-check CERT.json [--json] | --version";

/// The command line: `CERT.json [--json]`. Returns the exit code: 0 accepted, 1 rejected,
/// 2 unreadable input or bad usage. Output goes to stdout (report) and stderr (errors).
pub fn run_cli(args: &[String]) -> i32 {
    let mut json = false;
    let mut files = Vec::new();
    for a in args {
        match a.as_str() {
            "--json" => json = true,
            "-h" | "--help" => {
                println!("{USAGE}");
                return 0;
            }
            "-V" | "--version" => {
                println!("{}", version::describe());
                return 0;
            }
            s if s.starts_with('-') => {
                eprintln!("dosverify-check: unknown option {s}\n{USAGE}");
                return 2;
            }
            s => files.push(s.to_string()),
        }
    }
    if files.len() != 1 {
        eprintln!("{USAGE}");
        return 2;
    }
    match check_file(std::path::Path::new(&files[0])) {
        Err(e) => {
            eprintln!("dosverify-check: {e}");
            2
        }
        Ok(rep) => {
            for w in &rep.warnings {
                eprintln!("warning: {w}");
            }
            if json {
                println!("{}", rep.to_json());
            } else {
                print!("{}", rep.to_text());
            }
            if rep.accepted {
                0
            } else {
                1
            }
        }
    }
}
