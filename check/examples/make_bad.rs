//! Write the tampered variants of an accepted certificate, each with the reason its rejection
//! must contain: `cargo run --release -p dosverify-check --example make_bad -- CERT.json OUT_DIR`
//! (writes `OUT_DIR/STEM.NAME.json` and `OUT_DIR/STEM.NAME.reason`, re-checking every file);
//! `--equilibrium` writes only the variants of the centre box, Krawczyk and autonomous parts.
//! The tampering code lives with the tests (`tests/common/tamper.rs`), outside the hardened
//! checker library, and uses only its public API.

#[path = "../tests/common/tamper.rs"]
mod tamper;

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let eq = args.iter().any(|a| a == "--equilibrium");
    args.retain(|a| a != "--equilibrium");
    if args.len() != 2 {
        eprintln!("usage: make_bad CERT.json OUT_DIR [--equilibrium]");
        std::process::exit(2);
    }
    let which = if eq {
        tamper::equilibrium_variants
    } else {
        tamper::variants
    };
    match tamper::write_bad_set_of(
        std::path::Path::new(&args[0]),
        std::path::Path::new(&args[1]),
        which,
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
