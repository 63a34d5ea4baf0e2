//! dosverify-check: the independent checker for dosverify certificates. It depends on nothing of
//! the certifier: its interval arithmetic, network evaluation and bounds are its own.
#![forbid(unsafe_code)]

pub mod expr;
pub mod schema;
