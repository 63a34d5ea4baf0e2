//! The safety slack the certifier keeps between every proved bound and its threshold, in one
//! place. Why: the independent checker recomputes every bound with its own operation order (and
//! its own CROWN intermediate bounds), so its enclosures may be looser by a few ulps; a claim
//! that passes the certifier's test with no margin could fail the checker's. Guarantee: every
//! helper here only ever makes a test stricter (never more permissive) than the exact claim.

use crate::interval::round;

/// Relative slack of the ν-level tests of C1/C2 (`ν_lo > c·(1 + NU)`, decrease targets).
pub const NU: f64 = 1e-9;
/// Relative slack of the ω- and ν-level tests of C3, C4 and C5.
pub const LEVEL_REL: f64 = 1e-7;
/// Absolute slack of the same tests.
pub const LEVEL_ABS: f64 = 1e-9;
/// Relative widening of a region beyond the sound bounding box of an ellipsoid.
pub const REGION_PAD: f64 = 1e-9;
/// Relative shrinking of C1's local box for the `B ⊆ L` test.
pub const LOCAL_INNER: f64 = 1e-12;
/// Relative rounding-down of a claimed volume fraction below its proved lower bound.
pub const VOLUME: f64 = 1e-9;

/// `v` lies above `level` with the level slack.
#[inline]
pub fn above(v: f64, level: f64) -> bool {
    v > level + LEVEL_ABS + LEVEL_REL * level.abs()
}

/// `v` lies below `level` with the level slack.
#[inline]
pub fn below(v: f64, level: f64) -> bool {
    v < level - LEVEL_ABS - LEVEL_REL * level.abs()
}

/// `v ≤ level` with the level slack (a bound that must not exceed a level).
#[inline]
pub fn at_most(v: f64, level: f64) -> bool {
    v <= level - LEVEL_ABS - LEVEL_REL * level.abs()
}

/// A level strictly below the bound `m` that forced it, by twice the level slack (so that the
/// checker sees `bound > level`).
pub fn strictly_below(m: f64) -> f64 {
    round::down(m - 2.0 * (LEVEL_ABS + LEVEL_REL * m.abs()))
}

/// A claimed volume fraction, a little below its proved lower bound.
pub fn volume_claim(lower: f64) -> f64 {
    round::down(lower * (1.0 - VOLUME))
}
