//! Training machinery shared by the CycleVAE and the behavior transformer.

pub mod clip;
pub mod curves;
pub mod schedule;
pub mod trainer;

pub use clip::{clip_grad_norm, global_grad_norm};
pub use curves::CurveLog;
pub use schedule::LrSchedule;
pub use trainer::{
    checkpoint_path, train, LossTerms, Resume, TrainConfig, TrainReport, TrainTask, FINE_TUNED_FROM,
};
