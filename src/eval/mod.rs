//! Evaluation: the paper's metrics, the harness that runs a method's trajectories in the
//! simulator, the baselines, result tables, MMD between latent sets, t-SNE pictures.

pub mod baselines;
pub mod execution;
pub mod harness;
pub mod metrics;
pub mod mmd;
pub mod tables;
pub mod trial_codec;
pub mod trial_rows;
pub mod tsne;

pub use execution::Execution;
pub use harness::{
    evaluate_method, ConditionEvaluation, MethodEvaluation, MethodResult, TrialInput, TrialRecord,
};
