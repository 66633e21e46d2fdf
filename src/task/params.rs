//! Task parameters of one toss-and-catch, shared by the robot expert and the human model.
//!
//! Both embodiments perform "the same task" when they share these numbers; unpaired
//! datasets draw them independently, a paired evaluation set reuses them.

use super::ball::Ball;
use crate::rng::Rng;

/// One toss-and-catch, described independently of the body that performs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskParams {
    /// The ball tossed.
    pub ball: Ball,
    /// Upward ball speed at release, m/s (apex above release = v^2 / 2g).
    pub release_speed: f64,
    /// Height of the release point above the starting hold point, m.
    pub release_lift: f64,
    /// Horizontal (lateral) displacement of the ball between release and catch, m.
    pub lateral_offset: f64,
    /// Time of release as a fraction of the trajectory duration, in (0, 1).
    pub release_phase: f64,
}

impl TaskParams {
    /// Draws task parameters from the ranges used for the datasets.
    ///
    /// Release speeds of 1.15-1.35 m/s: what the Panda's stroke reaches inside every
    /// joint limit with 5 % margin (`sim::expert`; apex 0.067-0.093 m above release);
    /// release lifts of 0.10-0.16 m above the hold point: the stroke's own rise is
    /// 0.15-0.19 m, so the expert dips by 0-0.09 m first.
    pub fn sample(rng: &mut Rng, ball: Ball) -> Self {
        Self {
            ball,
            release_speed: rng.range(1.15, 1.30),
            release_lift: rng.range(0.10, 0.16),
            lateral_offset: rng.range(-0.08, 0.08),
            release_phase: rng.range(0.33, 0.43),
        }
    }
}
