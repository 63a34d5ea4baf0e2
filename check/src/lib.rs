//! dosverify-check: the independent checker for dosverify certificates. It depends on nothing of
//! the certifier (the tool depends on it, never the reverse): its interval arithmetic (`iv`),
//! expression evaluation (`eval`), network bounds (`net`), linear algebra (`linalg`) and the
//! verification itself (`verify`) are its own. It shares only the plain-data `schema` and the
//! expression syntax (`expr`).
#![forbid(unsafe_code)]

pub mod eval;
pub mod expr;
pub mod iv;
pub mod linalg;
pub mod net;
pub mod schema;
pub mod verify;

/// Command-line entry shared by the stand-alone binary and `dosverify check`:
/// `CERT.json [--json]`. Returns the exit code: 0 accepted, 1 rejected, 2 unreadable input.
pub fn run_cli(args: &[String]) -> i32 {
    let json = args.iter().any(|a| a == "--json");
    let files: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    let [file] = files.as_slice() else {
        eprintln!("usage: dosverify-check CERT.json [--json]");
        return 2;
    };
    let t = std::time::Instant::now();
    match verify::check_file(std::path::Path::new(file.as_str())) {
        Err(e) => {
            eprintln!("error: {e}");
            2
        }
        Ok(r) => {
            if json {
                println!("{}", r.to_json());
            } else if r.accepted {
                println!(
                    "ACCEPTED  {file}  ({} leaves re-verified in {:.2}s)",
                    r.leaves_checked,
                    t.elapsed().as_secs_f64()
                );
                for f in &r.facts {
                    println!("  {f}");
                }
            } else {
                println!("REJECTED  {file}");
                println!("  {}", r.failure.as_deref().unwrap_or("unknown failure"));
            }
            if r.accepted {
                0
            } else {
                1
            }
        }
    }
}
