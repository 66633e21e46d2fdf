//! Evaluation of one method on one ball: every generated trajectory executed in the
//! simulator under each [`Execution`] asked for, summarised as the paper's metrics.
//!
//! Rules shared by every method (so the numbers compare):
//! - each trajectory runs with the same [`EpisodeOptions`] (the caller passes one set for
//!   all methods), set per execution by [`Execution::episode_options`]: open loop as
//!   generated; through libfranka's rate limiter; or with the platform's adaptive catch,
//!   whose camera noise depends only on the ball and the trial's index;
//! - in every execution a command that breaks a joint limit aborts the trial at that tick
//!   (failure "limit"), as libfranka does;
//! - S_r ([`super::metrics::smoothness`]) is computed on the EXECUTED joint trajectory (the
//!   measured arm angles at the input's 128 frame times, see `EpisodeOutcome::executed`),
//!   summing the 7-joint Euclidean step over consecutive frames, rad;
//! - T_gen is the caller's measured wall time per trajectory (input to a trajectory ready
//!   to execute) with the device it ran on (the rate limiter runs inside the controller,
//!   tick by tick, and adds nothing to it);
//! - every success ratio carries its 95 % Wilson score interval;
//! - a trajectory the simulator refuses (first frame outside the joint limits), or a trial
//!   for which the method produced no trajectory, is a failed trial, not an error of the
//!   evaluation (it counts in N, has no S_r, and does not pass the limit check);
//! - on trials that carry the expert trajectory of the same task, the joint RMSE and the
//!   hand-position error (palm frame origin by forward kinematics, mean over frames) of the
//!   generated (unfiltered) trajectory against the expert's (over the trials that have a
//!   trajectory).

use super::execution::Execution;
use super::metrics::{
    arm_joints, joint_rmse, mean_position_error, median, smoothness, success_ratio, wilson_interval,
};
use crate::data::{Embodiment, Trajectory};
use crate::error::{Error, Result};
use crate::platform::PlatformRecord;
use crate::sim::{
    Ball, CheckedCommands, Episode, EpisodeOptions, Failure, LimitReport, LimitViolation, Panda,
};
use rayon::prelude::*;

/// Why a method produced no trajectory for a trial (a planner that finds no path): the
/// trial counts as failed with this reason.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{reason}")]
pub struct GenerationFailed {
    /// What the method reported.
    pub reason: String,
}

/// One generated robot trajectory to evaluate (or the reason the method produced none).
#[derive(Clone, Debug)]
pub struct TrialInput {
    /// The generated 12-channel robot trajectory, or why generation failed (a planner that
    /// finds no path): a failed trial.
    pub trajectory: std::result::Result<Trajectory, GenerationFailed>,
    /// The expert robot trajectory of the same task, when the trial comes from the paired set.
    pub expert: Option<Trajectory>,
    /// Wall time it took to generate this trajectory (or to fail), s.
    pub gen_seconds: f64,
    /// `limits::check(trajectory, ball)` with the ball it was made for, when the method
    /// has it already (the limit projection ends with it): the harness then uses it for
    /// that ball instead of checking again.
    pub limit_check: Option<(Ball, LimitReport)>,
}

impl TrialInput {
    /// A generated trajectory.
    pub fn new(trajectory: Trajectory, expert: Option<Trajectory>, gen_seconds: f64) -> Self {
        Self {
            trajectory: Ok(trajectory),
            expert,
            gen_seconds,
            limit_check: None,
        }
    }

    /// This input with its trajectory's limit check for `ball`, which must be
    /// `limits::check(trajectory, ball)`.
    pub fn with_limit_check(self, ball: Ball, report: LimitReport) -> Self {
        Self {
            limit_check: Some((ball, report)),
            ..self
        }
    }

    /// A trial where the method produced no trajectory.
    pub fn failed(reason: impl Into<String>, expert: Option<Trajectory>, gen_seconds: f64) -> Self {
        Self {
            trajectory: Err(GenerationFailed {
                reason: reason.into(),
            }),
            expert,
            gen_seconds,
            limit_check: None,
        }
    }
}

/// What happened to one trial under one execution.
#[derive(Clone, Debug)]
pub struct TrialRecord {
    /// Position of the trial in the input list.
    pub index: usize,
    /// Whether the toss and catch succeeded.
    pub success: bool,
    /// Why it failed: the episode's reason, or why the simulator refused the trajectory.
    pub failure: Option<String>,
    /// The joint limit the commands broke, where the trial was aborted.
    pub aborted: Option<LimitViolation>,
    /// S_r of the executed joints, rad (None when the simulator refused the trajectory).
    pub smoothness: Option<f64>,
    /// Ball height above the table over time, (t s, z m), for plots.
    pub ball_height: Vec<(f64, f64)>,
    /// Time the hand let the ball go, s (None when it did not, or the trial did not run).
    pub release_time: Option<f64>,
    /// Time the hand grasped the ball again, s.
    pub catch_time: Option<f64>,
    /// What the simulator executed (measured joints, commanded synergies, observed ball).
    pub executed: Option<Trajectory>,
    /// With the adaptive catch: the command as re-planned, at the input's frame times.
    pub commanded: Option<Trajectory>,
    /// With the adaptive catch: what the camera, tracker and planner did.
    pub platform: Option<PlatformRecord>,
}

impl TrialRecord {
    /// A trial the simulator did not run (`failure` says why).
    fn not_run(index: usize, failure: String) -> TrialRecord {
        TrialRecord {
            index,
            success: false,
            failure: Some(failure),
            aborted: None,
            smoothness: None,
            ball_height: Vec::new(),
            release_time: None,
            catch_time: None,
            executed: None,
            commanded: None,
            platform: None,
        }
    }
}

/// The paper's metrics for one method on one ball under one execution.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodResult {
    /// Method name as shown in the tables.
    pub method: String,
    /// The ball tossed.
    pub ball: Ball,
    /// How the trajectories were executed.
    pub execution: Execution,
    /// False for a method that could not be rebuilt: its row carries no numbers.
    pub reproduced: bool,
    /// Trials run (N).
    pub trials: usize,
    /// Successful trials (S).
    pub successes: usize,
    /// R_success = S / N * 100, %.
    pub success_ratio: f64,
    /// 95 % Wilson score interval of R_success, % (low, high).
    pub success_interval: (f64, f64),
    /// Trials aborted at a joint limit.
    pub limit_aborts: usize,
    /// Mean S_r over trials the simulator ran, rad.
    pub smoothness_mean: f64,
    /// Median S_r over trials the simulator ran, rad.
    pub smoothness_median: f64,
    /// Mean generation time per trajectory, s.
    pub t_gen_seconds: f64,
    /// Where the generation ran ("cpu, 2 threads", an adapter name, ...).
    pub device: String,
    /// Fraction of generated trajectories that pass `limits::check` unchanged, 0..1.
    pub limit_pass_fraction: f64,
    /// Trials with an expert trajectory of the same task.
    pub paired_trials: usize,
    /// Mean joint RMSE against the expert over the paired trials, rad.
    pub joint_rmse: Option<f64>,
    /// Mean hand (palm) position error against the expert over the paired trials, m.
    pub hand_error: Option<f64>,
    /// Free text (what the method is, what is approximated).
    pub note: String,
}

impl MethodResult {
    /// A labelled row for a method that is not reproduced (no numbers).
    pub fn not_reproduced(method: &str, ball: Ball, execution: Execution, note: &str) -> Self {
        Self {
            method: method.to_string(),
            ball,
            execution,
            reproduced: false,
            trials: 0,
            successes: 0,
            success_ratio: f64::NAN,
            success_interval: (f64::NAN, f64::NAN),
            limit_aborts: 0,
            smoothness_mean: f64::NAN,
            smoothness_median: f64::NAN,
            t_gen_seconds: f64::NAN,
            device: String::new(),
            limit_pass_fraction: f64::NAN,
            paired_trials: 0,
            joint_rmse: None,
            hand_error: None,
            note: note.to_string(),
        }
    }
}

/// One execution of one method on one ball: its summary and its trials.
#[derive(Clone, Debug)]
pub struct ConditionEvaluation {
    /// The metrics.
    pub result: MethodResult,
    /// Per-trial records, in input order (empty for a method that is not reproduced).
    pub trials: Vec<TrialRecord>,
}

/// Every execution of one method on one ball, in the order they were asked for.
#[derive(Clone, Debug)]
pub struct MethodEvaluation {
    /// One entry per execution.
    pub conditions: Vec<ConditionEvaluation>,
}

impl MethodEvaluation {
    /// The evaluation under `execution`, if it was run.
    pub fn condition(&self, execution: Execution) -> Option<&ConditionEvaluation> {
        self.conditions
            .iter()
            .find(|c| c.result.execution == execution)
    }

    /// The metrics under `execution`, if it was run.
    pub fn result(&self, execution: Execution) -> Option<&MethodResult> {
        self.condition(execution).map(|c| &c.result)
    }

    /// Every execution's metrics, in order.
    pub fn results(&self) -> impl Iterator<Item = &MethodResult> {
        self.conditions.iter().map(|c| &c.result)
    }

    /// Whether the method was run (not a labelled, number-less row).
    pub fn reproduced(&self) -> bool {
        self.conditions.iter().any(|c| c.result.reproduced)
    }

    /// The first successful and the first failed (but simulated) trial under `execution`
    /// (for the pictures).
    pub fn example_trials(
        &self,
        execution: Execution,
    ) -> (Option<&TrialRecord>, Option<&TrialRecord>) {
        let trials = self
            .condition(execution)
            .map_or(&[][..], |c| c.trials.as_slice());
        (
            trials.iter().find(|t| t.success),
            trials.iter().find(|t| !t.success && t.executed.is_some()),
        )
    }
}

/// Runs one trajectory through the simulator under `execution` and records the outcome.
/// `check` is the trajectory's 1 kHz commands with their limit check, when it has a
/// trajectory.
fn run_trial(
    index: usize,
    trajectory: &std::result::Result<Trajectory, GenerationFailed>,
    check: Option<&CheckedCommands>,
    ball: Ball,
    execution: Execution,
    options: &EpisodeOptions,
) -> Result<TrialRecord> {
    let (trajectory, check) = match (trajectory, check) {
        (Ok(t), Some(check)) => (t, check),
        (Ok(_), None) => {
            return Err(Error::Sim(format!(
                "trial {index}: no limit check of its trajectory (invariant: every trajectory is checked first)"
            )))
        }
        (Err(reason), _) => {
            return Ok(TrialRecord::not_run(
                index,
                format!("generation failed: {reason}"),
            ))
        }
    };
    let options = execution.episode_options(options, ball, index)?;
    let record = match Episode::run_checked(trajectory, ball, &options, check) {
        Ok(out) => TrialRecord {
            index,
            success: out.success,
            failure: out.failure.map(|f: Failure| f.name().to_string()),
            aborted: out.aborted.clone(),
            smoothness: Some(smoothness(&arm_joints(&out.executed)?)),
            ball_height: out.ball_height.clone(),
            release_time: out.release_time,
            catch_time: out.catch_time,
            commanded: out.platform.is_some().then(|| out.commanded.clone()),
            platform: out.platform,
            executed: Some(out.executed),
        },
        // The simulator refuses inputs it cannot start (first frame outside the joint
        // limits): a failed trial of the method.
        Err(Error::InvalidArgument { reason, .. }) => {
            TrialRecord::not_run(index, format!("refused by the simulator: {reason}"))
        }
        Err(e) => return Err(e),
    };
    Ok(record)
}

/// What one execution's summary is made of.
struct Condition<'a> {
    execution: Execution,
    records: &'a [TrialRecord],
}

/// Properties of the generated trajectories, shared by every execution.
struct Generated<'a> {
    facts: &'a [TrajectoryFacts],
    limit_pass: usize,
    paired: &'a [(f64, f64)],
}

fn summarise(
    method: &str,
    ball: Ball,
    device: &str,
    generated: &Generated,
    condition: &Condition,
) -> Result<MethodResult> {
    let Condition { execution, records } = *condition;
    let Generated {
        facts,
        limit_pass,
        paired,
    } = *generated;
    let successes: Vec<bool> = records.iter().map(|r| r.success).collect();
    let s: Vec<f64> = records.iter().filter_map(|r| r.smoothness).collect();
    let n = facts.len() as f64;
    let t_gen = facts.iter().map(|f| f.gen_seconds).sum::<f64>() / n;
    let successes_n = successes.iter().filter(|&&x| x).count();
    let (low, high) = wilson_interval(successes_n, records.len())?;
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    Ok(MethodResult {
        method: method.to_string(),
        ball,
        execution,
        reproduced: true,
        trials: records.len(),
        successes: successes_n,
        success_ratio: success_ratio(&successes)?,
        success_interval: (100.0 * low, 100.0 * high),
        limit_aborts: records.iter().filter(|r| r.aborted.is_some()).count(),
        smoothness_mean: mean(&s),
        smoothness_median: median(&s).unwrap_or(f64::NAN),
        t_gen_seconds: t_gen,
        device: device.to_string(),
        limit_pass_fraction: limit_pass as f64 / n,
        paired_trials: paired.len(),
        joint_rmse: (!paired.is_empty())
            .then(|| mean(&paired.iter().map(|p| p.0).collect::<Vec<_>>())),
        hand_error: (!paired.is_empty())
            .then(|| mean(&paired.iter().map(|p| p.1).collect::<Vec<_>>())),
        note: String::new(),
    })
}

/// What the summary keeps of one generated trajectory, known before it runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryFacts {
    /// Wall time it took to generate the trajectory (or to fail), s.
    pub gen_seconds: f64,
    /// Whether the trajectory passes `limits::check` unchanged (false when there is none).
    pub passes_limits: bool,
    /// On a paired trial with a trajectory: its joint RMSE (rad) and hand error (m)
    /// against the expert's.
    pub paired: Option<(f64, f64)>,
}

/// A contiguous part of one method's trials on one ball: what [`summarise_trials`] needs
/// of them. Parts of the trials (as evaluation shards make) concatenated in trial order
/// summarise exactly as the whole.
#[derive(Clone, Debug)]
pub struct TrialPart {
    /// Each trial's trajectory facts, in trial order.
    pub facts: Vec<TrajectoryFacts>,
    /// The trial records under each execution (outer: execution, inner: trial in order).
    pub records: Vec<Vec<TrialRecord>>,
}

/// Palm-frame origin of every frame of a robot trajectory, by forward kinematics, m.
pub fn palm_path(panda: &Panda, trajectory: &Trajectory) -> Result<Vec<[f64; 3]>> {
    Ok(arm_joints(trajectory)?
        .iter()
        .map(|q| {
            let p = panda.palm_pose(q).translation.vector;
            [p.x, p.y, p.z]
        })
        .collect())
}

/// Refuses what cannot be evaluated: no execution, no trials, a trajectory that is not
/// the robot's, a generation time that is not a finite, non-negative number of seconds.
fn check_inputs(
    method: &str,
    ball: Ball,
    inputs: &[TrialInput],
    executions: &[Execution],
) -> Result<()> {
    if executions.is_empty() {
        return Err(Error::invalid(
            "evaluate_method",
            format!("{method}: no execution to evaluate"),
        ));
    }
    if inputs.is_empty() {
        return Err(Error::invalid(
            "evaluate_method",
            format!("{method} on the {} ball: no trials", ball.name()),
        ));
    }
    for (i, input) in inputs.iter().enumerate() {
        if matches!(&input.trajectory, Ok(t) if t.embodiment != Embodiment::Robot) {
            return Err(Error::invalid(
                "evaluate_method",
                format!("{method}: trial {i} is not a robot trajectory"),
            ));
        }
        if !(input.gen_seconds.is_finite() && input.gen_seconds >= 0.0) {
            return Err(Error::invalid(
                "evaluate_method",
                format!(
                    "{method}: trial {i} has generation time {} s",
                    input.gen_seconds
                ),
            ));
        }
    }
    Ok(())
}

/// Trials `range` of `method`'s `inputs` for `ball` under each of `executions`, in
/// parallel: exactly the facts and records [`evaluate_method`] makes for them, since each
/// trial's episode depends only on its trajectory, the ball and its index.
pub fn run_trials(
    method: &str,
    inputs: &[TrialInput],
    range: std::ops::Range<usize>,
    ball: Ball,
    options: &EpisodeOptions,
    executions: &[Execution],
) -> Result<TrialPart> {
    check_inputs(method, ball, inputs, executions)?;
    if range.start > range.end || range.end > inputs.len() {
        return Err(Error::invalid(
            "run_trials",
            format!("{method}: trials {range:?} of {} inputs", inputs.len()),
        ));
    }
    let panda = Panda::shipped()?;
    // One task per trial: its 1 kHz commands and their limit check are made once and
    // every execution's episode starts from them (about 0.6 MB a trajectory, so they
    // live only as long as the trial's task).
    let trials: Vec<(TrajectoryFacts, Vec<TrialRecord>)> = range
        .into_par_iter()
        .map(|i| {
            let input = &inputs[i];
            let commands = match &input.trajectory {
                Err(_) => None,
                Ok(trajectory) => Some(match &input.limit_check {
                    Some((made_for, report)) if *made_for == ball => {
                        CheckedCommands::with_report(trajectory, ball, report.clone())?
                    }
                    _ => CheckedCommands::new(trajectory, ball)?,
                }),
            };
            // Paired errors are properties of the generated trajectory itself.
            let paired = match (&input.trajectory, &input.expert) {
                (Ok(trajectory), Some(expert)) => {
                    let rmse = joint_rmse(trajectory, expert)?;
                    let hand = mean_position_error(
                        &palm_path(panda, trajectory)?,
                        &palm_path(panda, expert)?,
                    )?;
                    Some((rmse, hand))
                }
                _ => None,
            };
            let facts = TrajectoryFacts {
                gen_seconds: input.gen_seconds,
                passes_limits: commands.as_ref().is_some_and(|c| c.report().ok()),
                paired,
            };
            let records = executions
                .iter()
                .map(|&e| run_trial(i, &input.trajectory, commands.as_ref(), ball, e, options))
                .collect::<Result<Vec<_>>>()?;
            Ok((facts, records))
        })
        .collect::<Result<_>>()?;
    let mut records: Vec<Vec<TrialRecord>> =
        vec![Vec::with_capacity(trials.len()); executions.len()];
    let mut facts = Vec::with_capacity(trials.len());
    for (trial_facts, trial_records) in trials {
        facts.push(trial_facts);
        for (per_execution, record) in records.iter_mut().zip(trial_records) {
            per_execution.push(record);
        }
    }
    Ok(TrialPart { facts, records })
}

/// The evaluation of `method` on `ball` from all of its trials (one part, or the parts
/// of every shard concatenated in trial order): each execution's metrics with its trial
/// records.
pub fn summarise_trials(
    method: &str,
    ball: Ball,
    device: &str,
    executions: &[Execution],
    part: TrialPart,
) -> Result<MethodEvaluation> {
    let TrialPart { facts, records } = part;
    if facts.is_empty() || records.len() != executions.len() {
        return Err(Error::invalid(
            "summarise_trials",
            format!(
                "{method} on the {} ball: {} trials and {} record lists for {} executions",
                ball.name(),
                facts.len(),
                records.len(),
                executions.len()
            ),
        ));
    }
    let limit_pass = facts.iter().filter(|f| f.passes_limits).count();
    let paired: Vec<(f64, f64)> = facts.iter().filter_map(|f| f.paired).collect();
    let generated = Generated {
        facts: &facts,
        limit_pass,
        paired: &paired,
    };
    let mut conditions = Vec::with_capacity(executions.len());
    for (records, &execution) in records.into_iter().zip(executions) {
        let in_order =
            records.len() == facts.len() && records.iter().enumerate().all(|(i, r)| r.index == i);
        if !in_order {
            return Err(Error::invalid(
                "summarise_trials",
                format!(
                    "{method} on the {} ball, {}: {} records do not cover trials 0..{} in order",
                    ball.name(),
                    execution.name(),
                    records.len(),
                    facts.len()
                ),
            ));
        }
        let result = summarise(
            method,
            ball,
            device,
            &generated,
            &Condition {
                execution,
                records: &records,
            },
        )?;
        conditions.push(ConditionEvaluation {
            result,
            trials: records,
        });
    }
    Ok(MethodEvaluation { conditions })
}

/// Evaluates `method`'s trajectories for `ball` (see the module notes for the rules):
/// every trial in the simulator under each of `executions`, in parallel.
pub fn evaluate_method(
    method: &str,
    ball: Ball,
    inputs: &[TrialInput],
    device: &str,
    options: &EpisodeOptions,
    executions: &[Execution],
) -> Result<MethodEvaluation> {
    let part = run_trials(method, inputs, 0..inputs.len(), ball, options, executions)?;
    summarise_trials(method, ball, device, executions, part)
}
