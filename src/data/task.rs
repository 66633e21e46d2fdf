//! Task parameters of one toss-and-catch, shared by the robot expert and the human model.
//!
//! Both embodiments perform "the same task" when they share these numbers; unpaired
//! datasets draw them independently, a paired evaluation set reuses them.

use crate::rng::Rng;
use crate::sim::Ball;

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
    /// Release speeds of 1.1-1.6 m/s: what the Panda reaches upward at the toss region
    /// within its joint speed limits (2.175-2.61 rad/s); faster tosses are not feasible
    /// for the arm (apex 0.062-0.13 m above release).
    pub fn sample(rng: &mut Rng, ball: Ball) -> Self {
        Self {
            ball,
            release_speed: rng.range(1.1, 1.6),
            release_lift: rng.range(0.05, 0.15),
            lateral_offset: rng.range(-0.08, 0.08),
            release_phase: rng.range(0.30, 0.40),
        }
    }
}
