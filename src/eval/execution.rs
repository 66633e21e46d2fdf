//! How the arm executes a generated trajectory: the conditions of the result tables, the
//! same for every method.

use crate::error::Result;
use crate::platform::AdaptiveCatch;
use crate::sim::{Ball, EpisodeOptions};

/// One way of executing a method's trajectories (a column set of the report's tables).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Execution {
    /// The trajectory as generated, interpolated to 1 kHz; a command beyond a joint limit
    /// aborts the trial, as libfranka does (the headline table).
    OpenLoop,
    /// The 1 kHz commands through libfranka's rate limiter first (`sim::rate_limit`).
    RateLimiter,
    /// The trajectory as generated, re-planned during the flight by the platform's
    /// adaptive catch (camera, EKF tracker, catch planner: `platform`), as the paper's
    /// platform ran every method.
    AdaptiveCatch,
}

impl Execution {
    /// Every execution, in the report's order.
    pub const ALL: [Execution; 3] = [
        Execution::OpenLoop,
        Execution::RateLimiter,
        Execution::AdaptiveCatch,
    ];

    /// Name in tables and text.
    pub fn name(self) -> &'static str {
        match self {
            Execution::OpenLoop => "open loop",
            Execution::RateLimiter => "rate limiter",
            Execution::AdaptiveCatch => "adaptive catch",
        }
    }

    /// Value of the `execution` column of results.csv.
    pub fn csv_name(self) -> &'static str {
        match self {
            Execution::OpenLoop => "open_loop",
            Execution::RateLimiter => "rate_limiter",
            Execution::AdaptiveCatch => "adaptive_catch",
        }
    }

    /// The execution named `name` ([`Self::name`] or [`Self::csv_name`]).
    pub fn parse(name: &str) -> Option<Execution> {
        Execution::ALL
            .into_iter()
            .find(|e| e.name() == name || e.csv_name() == name)
    }

    /// The episode settings of trial `trial` on `ball` from the shared `base`: the rate
    /// limiter on or off, and for the adaptive catch the platform of `base` (the bench's,
    /// [`AdaptiveCatch::bench`], when it has none) with the camera noise seeded by the
    /// ball and the trial, so every method's trial `i` sees the same camera noise.
    pub fn episode_options(
        self,
        base: &EpisodeOptions,
        ball: Ball,
        trial: usize,
    ) -> Result<EpisodeOptions> {
        let adaptive_catch = match self {
            Execution::AdaptiveCatch => {
                let mut platform = match &base.adaptive_catch {
                    Some(p) => p.clone(),
                    None => AdaptiveCatch::bench(0)?,
                };
                platform.seed ^= camera_seed(ball, trial);
                Some(platform)
            }
            Execution::OpenLoop | Execution::RateLimiter => None,
        };
        Ok(EpisodeOptions {
            rate_limiter: self == Execution::RateLimiter,
            adaptive_catch,
            ..base.clone()
        })
    }
}

/// Camera-noise seed of trial `trial` on `ball` (distinct for every pair).
fn camera_seed(ball: Ball, trial: usize) -> u64 {
    let ball_index = Ball::ALL.iter().position(|b| *b == ball).unwrap_or(0) as u64;
    (ball_index << 32 | trial as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_are_distinct() {
        for e in Execution::ALL {
            assert_eq!(Execution::parse(e.name()), Some(e));
            assert_eq!(Execution::parse(e.csv_name()), Some(e));
        }
        assert_eq!(Execution::parse("filtered"), None);
    }

    #[test]
    fn options_set_one_condition_each_and_seed_the_camera_per_trial() {
        let base = EpisodeOptions::default();
        let open = Execution::OpenLoop
            .episode_options(&base, Ball::Light, 3)
            .unwrap();
        assert!(!open.rate_limiter && open.adaptive_catch.is_none());
        let limited = Execution::RateLimiter
            .episode_options(&base, Ball::Light, 3)
            .unwrap();
        assert!(limited.rate_limiter && limited.adaptive_catch.is_none());
        let seed = |ball, trial| {
            Execution::AdaptiveCatch
                .episode_options(&base, ball, trial)
                .unwrap()
                .adaptive_catch
                .unwrap()
                .seed
        };
        let adaptive = Execution::AdaptiveCatch
            .episode_options(&base, Ball::Light, 3)
            .unwrap();
        assert!(!adaptive.rate_limiter && adaptive.adaptive_catch.is_some());
        assert_eq!(seed(Ball::Light, 3), seed(Ball::Light, 3));
        assert_ne!(seed(Ball::Light, 3), seed(Ball::Light, 4));
        assert_ne!(seed(Ball::Light, 3), seed(Ball::Tennis, 3));
    }
}
