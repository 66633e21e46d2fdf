//! The return the Decision Transformer is conditioned on: one scalar per executed episode,
//! from the simulator's outcome.
//!
//! R = [`SUCCESS_WEIGHT`] * success + [`APEX_WEIGHT`] * apex + [`CATCH_WEIGHT`] * catch, with
//! - success: 1 when the toss and catch succeeded ([`EpisodeOutcome::success`]), else 0;
//! - apex: the ball's rise above its release height over the success threshold
//!   ([`EpisodeOptions::min_apex`]), clamped to [0, 1]; 0 when the ball never left the hand;
//! - catch: 1 - (distance of the ball from the cup point at the catch) / the capture
//!   catch radius, clamped to [0, 1]; 0 when the ball was not caught, never left the hand,
//!   touched something before the catch, or the motion was aborted at a limit.
//!
//! So R lies in [0, [`MAX_RETURN`]] = [0, 2]: a success with a full toss and a centred catch
//! approaches 2, a good toss that is dropped earns up to 1, a hand that never opens earns 0.
//! The shaped terms give failed episodes a graded return (a toss that was high enough but
//! missed is better than no toss), which is the contrast return conditioning learns from.
//!
//! The reward arrives once, at the end of the episode (the outcome is only known then), so
//! the return-to-go equals R at every frame of a trajectory.

use crate::sim::hand::CATCH_RADIUS;
use crate::sim::{EpisodeOptions, EpisodeOutcome, Failure};

/// Weight of the success indicator in the return.
pub const SUCCESS_WEIGHT: f64 = 1.0;
/// Weight of the apex term in the return.
pub const APEX_WEIGHT: f64 = 0.5;
/// Weight of the catch-accuracy term in the return.
pub const CATCH_WEIGHT: f64 = 0.5;
/// The largest return an episode can earn.
pub const MAX_RETURN: f64 = SUCCESS_WEIGHT + APEX_WEIGHT + CATCH_WEIGHT;

/// What of an episode's outcome enters the return.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReturnTerms {
    /// Whether the toss and catch succeeded.
    pub success: bool,
    /// The first reason it failed, if it did.
    pub failure: Option<Failure>,
    /// Rise of the ball above its release height, m.
    pub apex_above_release: Option<f64>,
    /// Distance of the ball from the cup point at the catch, m.
    pub catch_position_error: Option<f64>,
}

impl ReturnTerms {
    /// The terms of an executed episode.
    pub fn of(outcome: &EpisodeOutcome) -> ReturnTerms {
        ReturnTerms {
            success: outcome.success,
            failure: outcome.failure,
            apex_above_release: outcome.apex_above_release,
            catch_position_error: outcome.catch_position_error,
        }
    }

    /// Whether the ball left the hand after the release.
    fn ball_left_hand(&self) -> bool {
        !matches!(
            self.failure,
            Some(Failure::Limit { .. }) | Some(Failure::NotReleased) | Some(Failure::NeverLeftHand)
        )
    }

    /// The apex term in [0, 1].
    pub fn apex_term(&self, min_apex: f64) -> f64 {
        if !self.ball_left_hand() || min_apex <= 0.0 {
            return 0.0;
        }
        self.apex_above_release
            .map_or(0.0, |a| (a / min_apex).clamp(0.0, 1.0))
    }

    /// The catch-accuracy term in [0, 1].
    pub fn catch_term(&self) -> f64 {
        if !self.ball_left_hand() || self.failure == Some(Failure::TouchedOther) {
            return 0.0;
        }
        self.catch_position_error
            .map_or(0.0, |e| (1.0 - e / CATCH_RADIUS).clamp(0.0, 1.0))
    }

    /// The return R (see the module notes).
    pub fn value(&self, options: &EpisodeOptions) -> f64 {
        let success = if self.success { 1.0 } else { 0.0 };
        SUCCESS_WEIGHT * success
            + APEX_WEIGHT * self.apex_term(options.min_apex)
            + CATCH_WEIGHT * self.catch_term()
    }
}

/// The return of an executed episode (see the module notes).
pub fn episode_return(outcome: &EpisodeOutcome, options: &EpisodeOptions) -> f64 {
    ReturnTerms::of(outcome).value(options)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn terms(failure: Option<Failure>, apex: Option<f64>, err: Option<f64>) -> ReturnTerms {
        ReturnTerms {
            success: failure.is_none(),
            failure,
            apex_above_release: apex,
            catch_position_error: err,
        }
    }

    #[test]
    fn returns_match_hand_computed_values() {
        // min_apex 0.06 m; capture radius 0.03 m.
        let o = EpisodeOptions::default();
        // Success, apex 0.09 m (term clamps to 1), caught 0.01 m off: 1 + 0.5 + 0.5 * 2/3.
        let r = terms(None, Some(0.09), Some(0.01)).value(&o);
        assert!((r - (1.5 + 1.0 / 3.0)).abs() < 1e-12, "{r}");
        // Too low (0.03 m of 0.06: 0.5), caught 0.02 m off (1/3): 0.25 + 1/6.
        let r = terms(Some(Failure::TooLow), Some(0.03), Some(0.02)).value(&o);
        assert!((r - (0.25 + 1.0 / 6.0)).abs() < 1e-12, "{r}");
        // High enough toss, never caught: 0.5 * 1.
        let r = terms(Some(Failure::NotCaught), Some(0.07), None).value(&o);
        assert!((r - 0.5).abs() < 1e-12, "{r}");
        // Touched the table before the catch: the catch term does not count.
        let r = terms(Some(Failure::TouchedOther), Some(0.03), Some(0.0)).value(&o);
        assert!((r - 0.25).abs() < 1e-12, "{r}");
        // The ball never left the hand: whatever the apex and "catch", nothing.
        let r = terms(Some(Failure::NeverLeftHand), Some(0.2), Some(0.0)).value(&o);
        assert_eq!(r, 0.0);
        assert_eq!(terms(Some(Failure::NotReleased), None, None).value(&o), 0.0);
        assert_eq!(MAX_RETURN, 2.0);
    }
}
