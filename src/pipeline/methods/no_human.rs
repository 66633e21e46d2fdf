//! The no-expert path (paper Fig. 2 ii.b, iii): from each task's initial robot state
//! only, given to the CycleVAE as a robot-dataset toss from that state (see
//! [`crate::model::robot_context`]), continued by the behavior transformer and mapped back.

use super::batch_trials;
use crate::data::dataset::Dataset;
use crate::error::Result;
use crate::eval::harness::TrialInput;
use crate::model::{
    robot_contexts, synthesize_batch, BehaviorTransformer, CycleVae, Sampling, SynthesisOptions,
    DEFAULT_CONTEXT_POOL,
};
use crate::pipeline::method::{Method, MethodId, PairedTasks};
use std::time::Instant;

/// Robot start -> CycleVAE -> transformer (its mean) -> CycleVAE -> robot; all tasks in one
/// batch, each charged an equal share of the time.
pub struct NoHumanMethod<'a> {
    map: &'a CycleVae,
    transformer: &'a BehaviorTransformer,
    robot_data: &'a Dataset,
    seed: u64,
    device: String,
}

impl<'a> NoHumanMethod<'a> {
    /// The method with the CycleVAE `map`, the `transformer`, and the robot training set
    /// the start contexts are drawn from (with `seed`).
    pub fn new(
        map: &'a CycleVae,
        transformer: &'a BehaviorTransformer,
        robot_data: &'a Dataset,
        seed: u64,
        device: String,
    ) -> Self {
        Self {
            map,
            transformer,
            robot_data,
            seed,
            device,
        }
    }
}

impl Method for NoHumanMethod<'_> {
    fn id(&self) -> MethodId {
        MethodId::NoHuman
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        let t = Instant::now();
        let first_frames = tasks.robot_starts()?;
        let starts = robot_contexts(
            &first_frames,
            self.robot_data,
            DEFAULT_CONTEXT_POOL,
            self.seed,
        )?;
        let options = SynthesisOptions {
            sampling: Sampling::Mean,
            ..SynthesisOptions::default()
        };
        let made = synthesize_batch(self.map, self.transformer, &starts, &options, self.seed)?;
        let robots = made.into_iter().map(|m| m.robot).collect();
        Ok(batch_trials(robots, tasks, t))
    }
}
