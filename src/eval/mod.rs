//! Evaluation: the paper's metrics, the harness that runs a method's trajectories in the
//! simulator, the baselines, result tables, MMD between latent sets, t-SNE pictures.

pub mod baselines;
pub mod harness;
pub mod metrics;
pub mod mmd;
pub mod tables;
pub mod tsne;

pub use harness::{evaluate_method, MethodEvaluation, MethodResult, TrialInput, TrialRecord};
