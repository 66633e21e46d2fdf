//! The main job's stages: datasets, training, evaluation, report.

pub mod datasets;

pub use datasets::{DatasetSizes, Datasets};
