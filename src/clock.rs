//! The run-wide time budget: one deadline for `dosverify run` (or a single command), divided
//! among the stages by weights, with what a stage leaves unused passed on to the later ones.
//! Guarantee: a stage given a `Clock` never plans past its deadline; searches turn the
//! remaining time into their own time limits, so a budget that runs out ends each stage with
//! what it proved (the certificate shrinks its levels), never with a silent stop.

use std::time::{Duration, Instant};

/// The default run-wide budget of `--time-budget` (seconds): 15 minutes.
pub const DEFAULT_BUDGET_S: f64 = 900.0;

/// A deadline (or none). Settings carry one at run time (never serialized); it is not part of
/// their identity, so two settings that differ only in their clocks compare equal.
#[derive(Clone, Debug, Default)]
pub struct Clock {
    end: Option<Instant>,
    budget: Option<f64>,
}

impl PartialEq for Clock {
    fn eq(&self, _: &Clock) -> bool {
        true
    }
}

impl Clock {
    /// No deadline: every stage runs to its own limits (library calls, tests).
    pub fn unlimited() -> Clock {
        Clock {
            end: None,
            budget: None,
        }
    }

    /// A deadline `secs` seconds from now.
    pub fn with_budget(secs: f64) -> Clock {
        Clock {
            end: Some(Instant::now() + Duration::from_secs_f64(secs.max(0.0))),
            budget: Some(secs),
        }
    }

    /// From an optional budget in seconds (`None`: unlimited).
    pub fn from_budget(secs: Option<f64>) -> Clock {
        secs.map_or_else(Clock::unlimited, Clock::with_budget)
    }

    /// The budget this clock was made with (seconds), if any.
    pub fn budget(&self) -> Option<f64> {
        self.budget
    }

    /// Time left (`None`: unlimited; zero once the deadline passed).
    pub fn remaining(&self) -> Option<Duration> {
        self.end
            .map(|e| e.saturating_duration_since(Instant::now()))
    }

    /// Seconds left (`+∞` when unlimited).
    pub fn remaining_s(&self) -> f64 {
        self.remaining().map_or(f64::INFINITY, |d| d.as_secs_f64())
    }

    /// Whether the deadline has passed.
    pub fn expired(&self) -> bool {
        self.remaining().is_some_and(|d| d.is_zero())
    }

    /// The share of the time left for a stage of weight `w` when `rest` is the weight of this
    /// stage and all later ones: `remaining · w / rest`. Time an earlier stage did not use is
    /// thereby passed on. An unlimited clock gives an unlimited share.
    pub fn share(&self, w: f64, rest: f64) -> Clock {
        match self.end {
            None => Clock::unlimited(),
            Some(_) => {
                let left = self.remaining_s();
                let frac = if rest > 0.0 {
                    (w / rest).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                Clock::with_budget(left * frac)
            }
        }
    }

    /// The tighter of this clock's time left and an optional limit in seconds, as a limit for a
    /// search (`None`: no limit at all).
    pub fn limit(&self, own: Option<f64>) -> Option<Duration> {
        let left = self.remaining();
        let own = own.map(Duration::from_secs_f64);
        match (left, own) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// As `limit`, in seconds.
    pub fn limit_s(&self, own: Option<f64>) -> Option<f64> {
        self.limit(own).map(|d| d.as_secs_f64())
    }
}

/// The budget in seconds: the command line's `--time-budget`, else the system file's
/// `time_budget_s`, else `DEFAULT_BUDGET_S`. A flag that is not a positive number of seconds
/// is an input error naming it.
pub fn resolve_budget(
    flag: Option<f64>,
    file: Option<f64>,
) -> Result<f64, crate::error::InputError> {
    if let Some(t) = flag {
        if !(t.is_finite() && t > 0.0) {
            return Err(crate::error::InputError::new(
                "command line",
                "--time-budget",
                format!("{t} must be a positive number of seconds"),
            ));
        }
    }
    Ok(flag.or(file).unwrap_or(DEFAULT_BUDGET_S))
}

/// The stages of `dosverify run` and their weights in the budget (the check, simulation and
/// report keep the last share; each stage's unused time passes on).
pub mod weights {
    pub const BASELINE: f64 = 15.0;
    pub const TRAIN: f64 = 20.0;
    pub const CERTIFY: f64 = 60.0;
    /// The checker re-proves every C5 leaf, and the policy's reach leaves hold for up to 32
    /// steps: on the cart-pole's run with the faster policy images (257 k reach leaves) the
    /// check took 54 s of the 59 s that a weight of 5 left; 8 leaves about 90 s.
    pub const FINISH: f64 = 8.0;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_pass_unused_time_on() {
        let c = Clock::with_budget(100.0);
        let a = c.share(15.0, 100.0);
        assert!(a.remaining_s() <= 15.0 + 1e-6 && a.remaining_s() > 14.0);
        // Nothing was used: the next stage of weight 20 out of the 85 left gets 20 % of 100.
        let b = c.share(20.0, 85.0);
        assert!((b.remaining_s() - 100.0 * 20.0 / 85.0).abs() < 0.5);
        assert!(Clock::unlimited().share(1.0, 2.0).remaining().is_none());
        assert_eq!(Clock::unlimited().limit_s(Some(3.0)), Some(3.0));
        assert!(c.limit_s(Some(3.0)).unwrap() <= 3.0);
        assert!(c.limit_s(None).unwrap() <= 100.0);
        assert!(Clock::with_budget(0.0).expired());
    }
}
