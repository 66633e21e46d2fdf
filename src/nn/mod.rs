//! Neural-network building blocks on [`crate::Tensor`]: parameters, layers, optimisers.

pub mod adam;
pub mod attention;
pub mod conv1d;
pub mod init;
pub mod kv_cache;
pub mod layer_norm;
pub mod linear;
pub mod mlp;
pub mod optimizer;
pub mod param;
pub mod sgd;
pub mod transformer;

pub use adam::{Adam, AdamConfig};
pub use attention::{CausalSelfAttention, KvCache};
pub use conv1d::Conv1d;
pub use layer_norm::LayerNorm;
pub use linear::Linear;
pub use mlp::{Activation, Mlp};
pub use optimizer::Optimizer;
pub use param::Param;
pub use sgd::Sgd;
pub use transformer::TransformerBlock;
