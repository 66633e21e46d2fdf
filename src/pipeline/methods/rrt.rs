//! The dynamic RRT* baseline: plans each task from its demonstration's ball and catch.

use super::{timed_each, ONE_CPU_THREAD};
use crate::error::Result;
use crate::eval::baselines::rrt::RrtPlanner;
use crate::eval::harness::TrialInput;
use crate::pipeline::method::{Method, MethodId, PairedTasks};

/// Plans each task on its own with the run's seed (no path found is a failed trial).
pub struct RrtMethod {
    planner: RrtPlanner,
    seed: u64,
}

impl RrtMethod {
    /// The method with `planner`, seeded with `seed`.
    pub fn new(planner: RrtPlanner, seed: u64) -> Self {
        Self { planner, seed }
    }
}

impl Method for RrtMethod {
    fn id(&self) -> MethodId {
        MethodId::Rrt
    }

    fn device(&self) -> String {
        ONE_CPU_THREAD.into()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        Ok(timed_each(tasks, |d, ball| {
            Ok(self.planner.plan(d, ball, self.seed)?.trajectory)
        }))
    }
}
