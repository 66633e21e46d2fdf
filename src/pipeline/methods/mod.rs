//! One [`super::method::Method`] implementation per method and baseline of the
//! experiment, and the list the main job evaluates ([`pipeline_methods`]).

pub mod behavior_demos;
pub mod cyclevae;
pub mod decision;
pub mod expert;
pub mod imitation;
pub mod no_human;
pub mod paired;
pub mod projected;
pub mod retarget;
pub mod rrt;

pub use behavior_demos::{BehaviorDemosMethod, BEHAVIOR_PREFIX};
pub use cyclevae::CycleVaeMethod;
pub use decision::DecisionMethod;
pub use expert::ExpertMethod;
pub use imitation::ImitationMethod;
pub use no_human::NoHumanMethod;
pub use paired::PairedMethod;
pub use projected::ProjectedMethod;
pub use retarget::RetargetMethod;
pub use rrt::RrtMethod;

use super::cyclevae_stage::VariantId;
use super::datasets::Datasets;
use super::method::{Method, PairedTasks};
use super::models::TrainedModels;
use crate::data::Trajectory;
use crate::error::Result;
use crate::eval::baselines::retarget::{RetargetOptions, Retargeter};
use crate::eval::baselines::rrt::RrtPlanner;
use crate::eval::harness::TrialInput;
use crate::sim::Ball;
use crate::tensor::Device;
use std::time::Instant;

/// Device string of the methods that run on one CPU thread.
pub const ONE_CPU_THREAD: &str = "cpu, 1 thread";

/// Every method of Table I that produces trajectories, in table order: the expert, the
/// CycleVAE variants (not the unaligned reference), the behavior-transformer paths, then
/// the baselines. Every method but the expert is followed by its trajectories projected
/// onto the limits. The retargeter is calibrated here, once,
/// on the training sets.
pub fn pipeline_methods<'a>(
    data: &'a Datasets,
    models: &'a TrainedModels,
    seed: u64,
    device: &Device,
) -> Result<Vec<Box<dyn Method + 'a>>> {
    let dev = device.describe();
    let mut methods: Vec<Box<dyn Method + 'a>> = vec![Box::new(ExpertMethod)];
    for (id, model) in &models.cyclevae {
        if *id != VariantId::Unaligned {
            with_projection(&mut methods, || {
                Box::new(CycleVaeMethod::new(*id, model, dev.clone()))
            })?;
        }
    }
    let full = models.cyclevae(VariantId::Full)?;
    with_projection(&mut methods, || {
        Box::new(BehaviorDemosMethod::new(
            full,
            &models.behavior,
            seed,
            dev.clone(),
        ))
    })?;
    with_projection(&mut methods, || {
        Box::new(NoHumanMethod::new(
            full,
            &models.behavior,
            &data.robot,
            seed,
            dev.clone(),
        ))
    })?;
    let retargeter = Retargeter::calibrate(&data.human, &data.robot, RetargetOptions::default())?;
    with_projection(&mut methods, || {
        Box::new(RetargetMethod::new(retargeter.clone()))
    })?;
    with_projection(&mut methods, || {
        Box::new(RrtMethod::new(RrtPlanner::default(), seed))
    })?;
    with_projection(&mut methods, || {
        Box::new(ImitationMethod::new(&models.policy, dev.clone()))
    })?;
    with_projection(&mut methods, || {
        Box::new(DecisionMethod::new(&models.decision, dev.clone()))
    })?;
    with_projection(&mut methods, || {
        Box::new(PairedMethod::new(&models.paired, dev.clone()))
    })?;
    Ok(methods)
}

/// Pushes the method `make` builds and, right after it, its projected copy (built by the
/// same factory, so the projected row generates and times its own trajectories).
fn with_projection<'a>(
    methods: &mut Vec<Box<dyn Method + 'a>>,
    make: impl Fn() -> Box<dyn Method + 'a>,
) -> Result<()> {
    methods.push(make());
    methods.push(Box::new(ProjectedMethod::new(make())?));
    Ok(())
}

/// One trial per task, each generated and timed on its own by `f` (from the task's
/// demonstration and ball); an error of `f` is a failed trial, not an error.
pub fn timed_each(
    tasks: &PairedTasks,
    f: impl Fn(&Trajectory, Ball) -> Result<Trajectory>,
) -> Vec<TrialInput> {
    tasks
        .demos
        .iter()
        .zip(&tasks.balls)
        .zip(&tasks.experts)
        .map(|((d, &ball), e)| {
            let t = Instant::now();
            let trajectory = f(d, ball);
            let secs = t.elapsed().as_secs_f64();
            match trajectory {
                Ok(r) => TrialInput::new(r, Some(e.clone()), secs),
                Err(err) => TrialInput::failed(err.to_string(), Some(e.clone()), secs),
            }
        })
        .collect()
}

/// The trials of trajectories generated for all tasks at once (in task order), each
/// charged an equal share of the time since `started`.
pub fn batch_trials(
    robots: Vec<Trajectory>,
    tasks: &PairedTasks,
    started: Instant,
) -> Vec<TrialInput> {
    let per = started.elapsed().as_secs_f64() / tasks.len() as f64;
    robots
        .into_iter()
        .zip(&tasks.experts)
        .map(|(r, e)| TrialInput::new(r, Some(e.clone()), per))
        .collect()
}
