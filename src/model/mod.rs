//! The models of the paper: the CycleVAE and the human behavior transformer.

pub mod cyclevae;
pub mod cyclevae_task;
pub mod losses;
pub mod vae;

pub use cyclevae::{CycleVae, CycleVaeConfig, CycleVaeTerms, LossMode};
