//! The kinematic retargeting baseline (damped-least-squares IK on the demonstrations).

use super::{timed_each, ONE_CPU_THREAD};
use crate::error::Result;
use crate::eval::baselines::retarget::Retargeter;
use crate::eval::harness::TrialInput;
use crate::pipeline::method::{Method, MethodId, PairedTasks};

/// Retargets each demonstration on its own (a failure is a failed trial).
pub struct RetargetMethod {
    retargeter: Retargeter,
}

impl RetargetMethod {
    /// The method with a calibrated `retargeter`.
    pub fn new(retargeter: Retargeter) -> Self {
        Self { retargeter }
    }
}

impl Method for RetargetMethod {
    fn id(&self) -> MethodId {
        MethodId::Retargeting
    }

    fn device(&self) -> String {
        ONE_CPU_THREAD.into()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        Ok(timed_each(tasks, |d, _| self.retargeter.retarget(d)))
    }
}
