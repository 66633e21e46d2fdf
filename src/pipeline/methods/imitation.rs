//! The imitation-learning baseline: the behaviour-cloning policy rolled out from each
//! task's initial robot state.

use super::batch_trials;
use crate::error::Result;
use crate::eval::baselines::bc::RobotPolicy;
use crate::eval::harness::TrialInput;
use crate::pipeline::method::{Method, MethodId, PairedTasks};
use std::time::Instant;

/// Rolls the policy out from every task's first robot frame in one batch.
pub struct ImitationMethod<'a> {
    policy: &'a RobotPolicy,
    device: String,
}

impl<'a> ImitationMethod<'a> {
    /// The method of a trained `policy`, generating on `device`.
    pub fn new(policy: &'a RobotPolicy, device: String) -> Self {
        Self { policy, device }
    }
}

impl Method for ImitationMethod<'_> {
    fn id(&self) -> MethodId {
        MethodId::ImitationLearning
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        let starts = tasks.robot_starts()?;
        let t = Instant::now();
        let rolled = self.policy.rollout(&starts)?;
        Ok(batch_trials(rolled, tasks, t))
    }
}
