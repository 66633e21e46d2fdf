//! Evaluation: the paper's metrics, MMD between latent sets, t-SNE pictures.

pub mod metrics;
pub mod mmd;
pub mod tsne;
