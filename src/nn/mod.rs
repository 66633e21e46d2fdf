//! Neural-network building blocks on [`crate::Tensor`]: parameters, layers, optimisers.

pub mod adam;
pub mod init;
pub mod linear;
pub mod mlp;
pub mod optimizer;
pub mod param;
pub mod sgd;

pub use adam::{Adam, AdamConfig};
pub use linear::Linear;
pub use mlp::{Activation, Mlp};
pub use optimizer::Optimizer;
pub use param::Param;
pub use sgd::Sgd;
