//! dosverify: find, certify and use the domain of stabilization (DOS) of an input-constrained
//! discrete-time system `x+ = f(x, u)`. Every "proved" claim rests on outward-rounded interval
//! arithmetic; solver and sampling results are hints that are re-verified.
// `!(a <= b)` is deliberate throughout (as in the checker): a NaN must make a claim fail, never
// pass. Clippy 1.95 flags it, and tuple-of-matrices return types as too complex.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![allow(clippy::type_complexity)]

pub mod baseline;
pub mod bnb;
pub mod certify;
pub mod cli;
pub mod clock;
pub mod controller;
pub mod data;
pub mod diff;
pub mod error;
pub mod export;
pub mod expr;
pub mod graph;
pub mod grid;
pub mod interval;
pub mod linalg;
pub mod nn;
pub mod onnx;
pub mod partition;
pub mod policy;
pub mod progress;
pub mod quadratic;
pub mod reference;
pub mod report;
pub mod run;
pub mod settings;
pub mod simulate;
pub mod system;
pub mod tape;
pub mod train;
pub mod vnnlib;

pub use dosverify_check::schema;

/// The tool version written into models and certificates.
pub const TOOL_VERSION: &str = env!("CARGO_PKG_VERSION");
