//! Generates the ONNX protobuf types (`prost`) from the vendored `proto/onnx.proto` (ONNX 1.24,
//! Apache-2.0). Needs `protoc` (Debian's `protobuf-compiler`, installed by `scripts/deps.sh`).

fn main() {
    println!("cargo:rerun-if-changed=proto/onnx.proto");
    println!("cargo:rerun-if-changed=build.rs");
    if let Err(e) = prost_build::Config::new().compile_protos(&["proto/onnx.proto"], &["proto"]) {
        eprintln!(
            "error: cannot compile proto/onnx.proto ({e}); protoc is needed: run scripts/deps.sh \
             (Debian package protobuf-compiler)"
        );
        std::process::exit(1);
    }
}
