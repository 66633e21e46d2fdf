//! Simulation: the Panda arm with a two-synergy hand in rapier, and the toss-and-catch task.

pub mod ball;

pub use ball::Ball;
