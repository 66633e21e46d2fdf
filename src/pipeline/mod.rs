//! The main job's stages: datasets, training, evaluation, report.

pub mod baselines_stage;
pub mod behavior_stage;
pub mod cyclevae_stage;
pub mod datasets;
pub mod estimate;
pub mod figures;
pub mod run;

pub use baselines_stage::PairedBaseline;
pub use datasets::{DatasetSizes, Datasets, PairedSet};
