//! Write the tampered variants of an accepted certificate, each with the reason its rejection
//! must contain: `cargo run --release -p dosverify-check --example make_bad -- CERT.json OUT_DIR`
//! (writes `OUT_DIR/STEM.NAME.json` and `OUT_DIR/STEM.NAME.reason`, re-checking every file).
//! The tampering code lives with the tests (`tests/common/tamper.rs`), outside the hardened
//! checker library, and uses only its public API.

#[path = "../tests/common/tamper.rs"]
mod tamper;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 2 {
        eprintln!("usage: make_bad CERT.json OUT_DIR");
        std::process::exit(2);
    }
    match tamper::write_bad_set(
        std::path::Path::new(&args[0]),
        std::path::Path::new(&args[1]),
    ) {
        Ok(names) => {
            for n in names {
                println!("wrote {n}");
            }
        }
        Err(e) => {
            eprintln!("make_bad: {e}");
            std::process::exit(2);
        }
    }
}
