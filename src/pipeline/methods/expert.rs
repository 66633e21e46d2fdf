//! The scripted expert's own trajectories: the reference row of Table I.

use crate::error::Result;
use crate::eval::harness::TrialInput;
use crate::pipeline::method::{Method, MethodId, PairedTasks};

/// Executes each task's expert trajectory as it is (no generation time).
#[derive(Clone, Copy, Debug, Default)]
pub struct ExpertMethod;

impl Method for ExpertMethod {
    fn id(&self) -> MethodId {
        MethodId::ScriptedExpert
    }

    fn device(&self) -> String {
        "cpu".into()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        Ok(tasks
            .experts
            .iter()
            .map(|e| TrialInput::new(e.clone(), Some(e.clone()), 0.0))
            .collect())
    }
}
