//! Data: channel layouts, trajectories and datasets, MCAP I/O, synthetic demonstrations.

pub mod channels;
pub mod dataset;
pub mod human;
pub mod import;
pub mod lerobot;
pub mod mcap;
pub mod normalize;
pub mod trajectory;

pub use crate::task::TaskParams;
pub use channels::{Embodiment, DT, HUMAN_CHANNELS, HUMAN_DIM, ROBOT_CHANNELS, ROBOT_DIM, STEPS};
pub use dataset::{Dataset, ItemInfo};
pub use normalize::NormStats;
pub use trajectory::Trajectory;
