//! The main job's stages: datasets, training, evaluation, report.

pub mod alignment;
pub mod baselines_stage;
pub mod behavior_stage;
pub mod config;
pub mod cyclevae_stage;
pub mod data_shard;
pub mod datasets;
pub mod estimate;
pub mod evaluation;
pub mod evaluation_shard;
pub mod expert_shard;
pub mod figures;
pub mod method;
pub mod methods;
pub mod models;
pub mod platform_figures;
pub mod report;
pub mod resident_memory;
pub mod run;
pub mod shard;
pub mod stage;

pub use baselines_stage::PairedBaseline;
pub use config::{PipelineConfig, Scale};
pub use cyclevae_stage::{TrainingBudget, VariantId};
pub use datasets::{DatasetSizes, Datasets, PairedSet};
pub use method::{Method, MethodId, PairedTasks};
pub use run::run;
pub use stage::Stage;
