//! The main job's stages: datasets, training, evaluation, report.

pub mod behavior_stage;
pub mod cyclevae_stage;
pub mod datasets;
pub mod figures;
pub mod run;

pub use datasets::{DatasetSizes, Datasets};
