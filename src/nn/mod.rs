//! Neural-network building blocks on [`crate::Tensor`]: parameters, layers, optimisers.

pub mod init;
pub mod linear;
pub mod mlp;
pub mod optimizer;
pub mod param;
pub mod sgd;

pub use linear::Linear;
pub use mlp::{Activation, Mlp};
pub use optimizer::Optimizer;
pub use param::Param;
pub use sgd::Sgd;
