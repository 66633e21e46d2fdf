//! xembody: turn human demonstrations into motion for a robot with a different body.
//!
//! A CycleVAE aligns human and robot motion in latent space without paired data, and a
//! causal human behavior transformer generates new demonstrations. The numerical core is
//! a small tensor library ([`Tensor`]) with WGSL compute kernels run through wgpu and a
//! CPU backend that is the reference for every kernel. A rapier simulation of a Franka
//! Panda with a two-synergy hand executes and scores what the models produce.

pub mod backend;
pub mod checkpoint;
pub mod cli;
pub mod data;
pub mod error;
pub mod eval;
pub mod fsutil;
pub mod limits;
pub mod model;
pub mod nn;
pub mod pipeline;
pub mod platform;
pub mod plot;
pub mod rng;
pub mod sim;
pub mod task;
pub mod tensor;
pub mod train;

pub use error::{Error, Result};
pub use nn::{Adam, AdamConfig};
pub use tensor::{no_grad, Device, Grads, Tensor};
