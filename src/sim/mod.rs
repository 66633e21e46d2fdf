//! Simulation: the Panda arm with a two-synergy hand in rapier, and the toss-and-catch task.

pub mod ball;
pub mod episode;
pub mod expert;
pub mod hand;
pub mod ik;
pub mod interpolate;
pub mod limits;
pub mod panda;
pub mod render;
pub mod spline;
pub mod world;

pub use ball::Ball;
pub use episode::{Episode, EpisodeOptions, EpisodeOutcome, Failure};
pub use limits::{LimitKind, LimitReport, LimitViolation};
pub use panda::{JointLimit, Panda, DOF};
