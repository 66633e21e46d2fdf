//! Decision Transformer (Chen et al., "Decision Transformer: Reinforcement Learning via
//! Sequence Modeling", NeurIPS 2021): a causal sequence model of robot trajectories
//! conditioned on the return-to-go, trained on robot data whose returns come from the
//! simulator's outcome, and asked at inference for a high return.
//!
//! Choices (each one a place where this differs from, or fixes a detail of, the paper's
//! description):
//! - **Training data.** The expert robot dataset holds only successes, so conditioning on
//!   its returns could not teach anything. The model is trained on [`LabelledSet`]:
//!   `copies` perturbed copies of every expert trajectory (release/catch timing shifts,
//!   amplitude scaling, joint offsets; see `perturb.rs`), each executed with
//!   `Episode::run` and labelled with its return.
//! - **Return.** R = success + 0.5 apex term + 0.5 catch-accuracy term, in [0, 2] (see
//!   `returns.rs`). The reward arrives at the end of the episode, so the return-to-go is
//!   R at every frame; the model sees it as R / [`MAX_RETURN`] in [0, 1].
//! - **Tokens.** States and actions are the same thing here (a 12-channel frame; the
//!   action is the change to the next frame), and the return-to-go is constant within a
//!   trajectory, so instead of the paper's interleaved (return, state, action) tokens each
//!   timestep has one token: frame embedding + learned timestep embedding + return-to-go
//!   embedding. This keeps the sequence at 128 tokens (a third of the interleaved length)
//!   and reuses the behaviour-cloning policy's transformer ([`RobotPolicy`] with a
//!   one-value condition), training task ([`BcTask`], next-frame MSE in normalised units)
//!   and optimisation ([`train_policy_task`]), so the two baselines differ only in the
//!   return conditioning and the data.
//! - **Inference.** Conditioned on the task's initial state (frame 0, as the
//!   imitation-learning baseline) and the target return, the model rolls out the other 127
//!   frames autoregressively. The target is the highest return in the labelled set (a
//!   return the data shows is reachable; asking for more than the data holds is
//!   extrapolation). No reward is observed during the open-loop rollout, so the
//!   return-to-go stays at the target throughout, as it would in the paper's evaluation
//!   until the terminal reward. Joints are clamped into the Panda's limits.

use super::bc::{train_policy_task, BcTask, PolicyConfig, RobotPolicy};
use super::labelled::LabelledSet;
use super::returns::MAX_RETURN;
use crate::checkpoint::Checkpoint;
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::tensor::Device;
use crate::train::checkpoint_path;
use std::path::Path;

/// Sizes, training budget and training-set size of the Decision Transformer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecisionConfig {
    /// Transformer sizes and optimisation (the imitation-learning policy's by default).
    pub policy: PolicyConfig,
    /// Perturbed, simulated copies of each expert trajectory in the training set.
    pub copies: usize,
}

impl Default for DecisionConfig {
    /// The pipeline's default scale: the behaviour-cloning policy's sizes and budget, one
    /// labelled copy per expert trajectory.
    fn default() -> Self {
        Self {
            policy: PolicyConfig::default(),
            copies: 1,
        }
    }
}

/// A trained return-conditioned policy and the return it is asked for.
#[derive(Clone, Debug)]
pub struct DecisionTransformer {
    /// The sequence model (conditioned on the normalised return-to-go).
    pub policy: RobotPolicy,
    /// Return asked for at inference (same units as [`super::returns`]).
    pub target_return: f64,
}

/// Metadata key of the target return in a Decision Transformer checkpoint.
const TARGET_KEY: &str = "decision.target_return";

impl DecisionTransformer {
    /// Robot trajectories from the first frames of `initial`, asking for the target return.
    pub fn generate(&self, initial: &[Trajectory]) -> Result<Vec<Trajectory>> {
        self.generate_for_return(initial, self.target_return)
    }

    /// Robot trajectories from the first frames of `initial`, asking for return `target`.
    pub fn generate_for_return(
        &self,
        initial: &[Trajectory],
        target: f64,
    ) -> Result<Vec<Trajectory>> {
        if !target.is_finite() {
            return Err(Error::NonFinite(format!("target return {target}")));
        }
        let condition = vec![(target / MAX_RETURN) as f32; initial.len()];
        self.policy.rollout_conditioned(initial, &condition)
    }

    /// Rebuilds a model from a checkpoint written by [`train_decision`].
    pub fn from_checkpoint(ck: &Checkpoint, device: &Device) -> Result<Self> {
        let target_return = ck
            .meta(TARGET_KEY)
            .and_then(|t| t.parse::<f64>().ok())
            .ok_or_else(|| {
                Error::invalid(
                    "checkpoint",
                    format!("no {TARGET_KEY}: not a Decision Transformer checkpoint"),
                )
            })?;
        let policy = RobotPolicy::from_checkpoint(ck, device)?;
        if policy.condition_dim() != 1 {
            return Err(Error::invalid(
                "checkpoint",
                "a Decision Transformer policy is conditioned on one value",
            ));
        }
        Ok(Self {
            policy,
            target_return,
        })
    }
}

/// Trains the Decision Transformer on `labelled` with the shared trainer (checkpoint and
/// curves in `out_dir`), or loads it when `out_dir` holds a finished checkpoint of the same
/// budget; returns the model and whether it was loaded.
pub fn train_decision(
    labelled: &LabelledSet,
    config: &DecisionConfig,
    seed: u64,
    out_dir: &Path,
    device: &Device,
) -> Result<(DecisionTransformer, bool)> {
    let ck_path = checkpoint_path(out_dir);
    if ck_path.exists() {
        let ck = Checkpoint::load(&ck_path)?;
        let finished = ck.meta("train.step").and_then(|s| s.parse::<usize>().ok())
            == Some(config.policy.steps);
        if finished {
            return Ok((DecisionTransformer::from_checkpoint(&ck, device)?, true));
        }
    }
    if labelled.returns.len() != labelled.data.len() || labelled.returns.is_empty() {
        return Err(Error::invalid(
            "train_decision",
            "the labelled set needs one return per trajectory",
        ));
    }
    let target_return = labelled
        .returns
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let policy = RobotPolicy::conditioned(
        "dt",
        &config.policy,
        labelled.data.stats().clone(),
        1,
        seed,
        device,
    )?;
    let conditions = labelled
        .returns
        .iter()
        .map(|r| (r / MAX_RETURN) as f32)
        .collect();
    // Every checkpoint records the target, so any of them can be reloaded.
    let mut task = BcTask::conditioned(
        policy,
        &labelled.data,
        conditions,
        config.policy.batch,
        seed,
    )?
    .with_meta(TARGET_KEY, format!("{target_return:?}"));
    train_policy_task(&mut task, &config.policy, out_dir, true)?;
    Ok((
        DecisionTransformer {
            policy: task.policy,
            target_return,
        },
        false,
    ))
}
