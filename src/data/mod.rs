//! Data: channel layouts, trajectories and datasets, MCAP I/O, synthetic demonstrations.

pub mod channels;
pub mod task;
pub mod trajectory;

pub use channels::{Embodiment, HUMAN_CHANNELS, HUMAN_DIM, ROBOT_CHANNELS, ROBOT_DIM, STEPS};
pub use task::TaskParams;
pub use trajectory::Trajectory;
