//! Simulation: the Panda arm with a two-synergy hand in rapier, and the toss-and-catch task.

pub mod cartesian_limits;
pub mod checked_commands;
pub mod cholesky;
pub mod display_urdf;
pub mod dynamics;
pub mod episode;
pub mod episode_replay;
pub mod expert;
pub mod fold_fixed;
pub mod hand;
pub mod ik;
pub mod interpolate;
pub mod kinematic_tree;
pub mod limit_projection;
pub mod limits;
pub mod panda;
pub mod perturbation;
pub mod rate_limit;
pub mod render;
pub mod spline;
pub mod spline_operator;
pub mod time_law;
pub mod toss_line;
pub mod world;

pub use crate::task::Ball;
pub use checked_commands::CheckedCommands;
pub use episode::{Episode, EpisodeOptions, EpisodeOutcome, Failure};
pub use episode_replay::{outcome_json, write_episode_replay};
pub use limits::{LimitKind, LimitReport, LimitViolation};
pub use panda::{JointLimit, Panda, DOF};
