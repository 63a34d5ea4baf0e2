//! Expression syntax (re-exported from the checker crate, which owns the parser so that both
//! implementations read dynamics identically); the tool compiles it with `crate::tape`.

pub use dosverify_check::expr::*;
