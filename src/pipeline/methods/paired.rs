//! The supervised upper bound: a mapping trained on paired data, applied to each
//! demonstration.

use super::timed_each;
use crate::error::Result;
use crate::eval::baselines::paired::PairedMapping;
use crate::eval::harness::TrialInput;
use crate::pipeline::method::{Method, MethodId, PairedTasks};

/// Maps each demonstration on its own (a failure is a failed trial).
pub struct PairedMethod<'a> {
    model: &'a PairedMapping,
    device: String,
}

impl<'a> PairedMethod<'a> {
    /// The method of a trained `model`, generating on `device`.
    pub fn new(model: &'a PairedMapping, device: String) -> Self {
        Self { model, device }
    }
}

impl Method for PairedMethod<'_> {
    fn id(&self) -> MethodId {
        MethodId::PairedMapping
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        Ok(timed_each(tasks, |d, _| {
            Ok(self
                .model
                .human_to_robot(std::slice::from_ref(d))?
                .remove(0))
        }))
    }
}
