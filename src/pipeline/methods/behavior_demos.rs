//! Table II's generated demonstrations: each paired task's first frames continued by the
//! behavior transformer (its mean, deterministic), then mapped by the CycleVAE.

use super::batch_trials;
use crate::data::{Trajectory, STEPS};
use crate::error::Result;
use crate::eval::harness::TrialInput;
use crate::model::{BehaviorTransformer, CycleVae, Sampling};
use crate::pipeline::method::{Method, MethodId, PairedTasks};
use std::time::Instant;

/// Frames of a human demonstration given to the behavior transformer as its prefix
/// (0.16 s: the initial pose and ball, before the toss starts).
pub const BEHAVIOR_PREFIX: usize = 8;

/// Behavior-transformer continuations of the demonstrations' prefixes, mapped
/// human -> robot; all tasks in one batch, each charged an equal share of the time.
pub struct BehaviorDemosMethod<'a> {
    map: &'a CycleVae,
    transformer: &'a BehaviorTransformer,
    seed: u64,
    device: String,
}

impl<'a> BehaviorDemosMethod<'a> {
    /// The method with the CycleVAE `map` and the `transformer`, seeded with `seed`.
    pub fn new(
        map: &'a CycleVae,
        transformer: &'a BehaviorTransformer,
        seed: u64,
        device: String,
    ) -> Self {
        Self {
            map,
            transformer,
            seed,
            device,
        }
    }
}

impl Method for BehaviorDemosMethod<'_> {
    fn id(&self) -> MethodId {
        MethodId::BehaviorDemos
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        let t = Instant::now();
        let prefixes: Vec<Trajectory> = tasks
            .demos
            .iter()
            .map(|d| d.first_frames(BEHAVIOR_PREFIX))
            .collect::<Result<_>>()?;
        let generated = self.transformer.generate(
            &prefixes,
            STEPS - BEHAVIOR_PREFIX,
            Sampling::Mean,
            self.seed,
        )?;
        let robots = self.map.human_to_robot(&generated)?;
        Ok(batch_trials(robots, tasks, t))
    }
}
