//! The Decision Transformer baseline: the return-conditioned policy rolled out from each
//! task's initial robot state at its target return.

use super::batch_trials;
use crate::error::Result;
use crate::eval::baselines::decision::DecisionTransformer;
use crate::eval::harness::TrialInput;
use crate::pipeline::method::{Method, MethodId, PairedTasks};
use std::time::Instant;

/// Generates from every task's first robot frame in one batch.
pub struct DecisionMethod<'a> {
    model: &'a DecisionTransformer,
    device: String,
}

impl<'a> DecisionMethod<'a> {
    /// The method of a trained `model`, generating on `device`.
    pub fn new(model: &'a DecisionTransformer, device: String) -> Self {
        Self { model, device }
    }
}

impl Method for DecisionMethod<'_> {
    fn id(&self) -> MethodId {
        MethodId::DecisionTransformer
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        let starts = tasks.robot_starts()?;
        let t = Instant::now();
        let generated = self.model.generate(&starts)?;
        Ok(batch_trials(generated, tasks, t))
    }
}
