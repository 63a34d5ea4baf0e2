//! Stand-alone checker binary (not built yet).
#![forbid(unsafe_code)]
fn main() {
    eprintln!("dosverify-check: not built yet");
    std::process::exit(2);
}
