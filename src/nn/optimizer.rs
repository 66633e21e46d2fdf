//! What every optimiser offers the trainer: a step, and state that checkpoints keep.

use super::param::Param;
use crate::checkpoint::Checkpoint;
use crate::error::Result;
use crate::tensor::{Device, Grads};

/// Updates parameters from gradients; its state can be saved and restored.
pub trait Optimizer {
    /// Updates every parameter with a gradient in `grads`, at learning rate `lr`.
    fn step(&mut self, params: &[Param], grads: &Grads, lr: f32) -> Result<()>;

    /// Writes the optimiser state into `ck` under names starting with `prefix`.
    fn save_state(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()>;

    /// Restores the state written by [`Optimizer::save_state`].
    fn load_state(
        &mut self,
        ck: &Checkpoint,
        prefix: &str,
        params: &[Param],
        device: &Device,
    ) -> Result<()>;
}
