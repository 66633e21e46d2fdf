//! The evaluation stage split across processes or cluster nodes: shard `i` of `n` runs
//! a contiguous part of every method's trials on every ball in the simulator, and
//! [`read_evaluation_shards`] puts the parts together into exactly the evaluation the
//! unsharded stage holds in memory, from which the merge writes the unsharded run's
//! `trials.csv`, `results.csv`, figures and `report.md` ([`super::run::merge`]).
//!
//! Exactness rests on a trial's episode depending only on its trajectory, the ball and
//! its index ([`run_trials`]). Every shard generates every trial's trajectory (generation
//! is deterministic and cheap next to the simulation) and simulates its part. Its folder
//! holds:
//! - `trials.csv`: its rows of the run's `trials.csv` (no header), method by method,
//!   execution by execution;
//! - `records.bin`: per method and ball, the device it generated on and its part of the
//!   trials ([`TrialPart`]: each trajectory's generation time, limit check and paired
//!   errors, and every trial record with its paths and platform record), every float by
//!   its bits ([`crate::eval::trial_codec`]);
//! - `shard.json`, written last: which shard of which run (the run's flags, the methods,
//!   balls and trial counts, a CRC-32 of each method's generated trajectories) and the
//!   shard's wall time.
//!
//! The merge checks that the shards make one complete run of the flags it was given, that
//! each shard's `trials.csv` is what its records say, and summarises each method's
//! concatenated parts as the unsharded stage summarises the whole
//! ([`summarise_trials`]). Only wall-clock figures differ from an unsharded run's: each
//! trajectory's generation time (T_gen) is the one measured by the shard that simulated
//! it, the planner's time per update is measured inside each episode, and the stage
//! time is the sum of the shards'.

use super::config::PipelineConfig;
use super::evaluation::{evaluation_dir, not_reproduced, Evaluated, TRIALS_FILE};
use super::method::{Method, MethodId, PairedTasks, NOT_REPRODUCED};
use super::shard::{read_manifests, write_manifest, ShardPart, ShardSpec, MANIFEST};
use crate::data::dataset::Dataset;
use crate::error::{Error, Result};
use crate::eval::harness::{run_trials, summarise_trials, TrialInput, TrialPart};
use crate::eval::trial_codec::{Decoder, Encoder};
use crate::eval::trial_rows::trial_row;
use crate::eval::Execution;
use crate::fsutil::write_atomic;
use crate::sim::{Ball, EpisodeOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File name of a shard's trial records in its folder.
pub const RECORDS_FILE: &str = "records.bin";

/// First bytes of a records file (the format's version is in it).
const RECORDS_MAGIC: &[u8] = b"xembody evaluation records v1\n";

/// The flags that make a run and that its shards and merge must share (`--tiny` or
/// `--paper`, `--steps`, `--trials`, `--seed`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunFlags {
    /// The scale's name ([`super::config::Scale::name`]).
    pub scale: String,
    /// CycleVAE optimiser steps per variant.
    pub steps: usize,
    /// Paired evaluation tasks per ball.
    pub trials: usize,
    /// The run's seed.
    pub seed: u64,
}

impl RunFlags {
    /// The flags of `cfg`.
    pub fn of(cfg: &PipelineConfig) -> RunFlags {
        RunFlags {
            scale: cfg.scale.name().to_string(),
            steps: cfg.budget.steps,
            trials: cfg.sizes.paired_per_ball,
            seed: cfg.seed,
        }
    }

    /// The flags as given on the command line: `--tiny --steps 6 --trials 2 --seed 0`.
    pub fn command_line(&self) -> String {
        let scale = match self.scale.as_str() {
            "tiny" => "--tiny ",
            "paper" => "--paper ",
            _ => "",
        };
        format!(
            "{scale}--steps {} --trials {} --seed {}",
            self.steps, self.trials, self.seed
        )
    }
}

/// One method on one ball: the trials an evaluation shard splits.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EvaluationUnit {
    /// The method's label (the tables' text, [`MethodId::label`]).
    pub method: String,
    /// The ball's name.
    pub ball: String,
    /// Trials of the whole run.
    pub trials: usize,
    /// CRC-32 of every trial's generated trajectory (or failure) and expert trajectory:
    /// shards of one run generate the same.
    pub inputs_crc32: u32,
}

/// What an evaluation shard made, written beside its rows as `shard.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluationManifest {
    /// Which shard.
    pub shard: ShardSpec,
    /// The flags of the run.
    pub run: RunFlags,
    /// The executions, in order ([`Execution::csv_name`]).
    pub executions: Vec<String>,
    /// Every method on every ball, in the unsharded order.
    pub units: Vec<EvaluationUnit>,
    /// Rows this shard wrote.
    pub rows: usize,
    /// Wall time of this shard's evaluation (generation and its part of the trials), s.
    pub seconds: f64,
}

impl ShardPart for EvaluationManifest {
    fn spec(&self) -> ShardSpec {
        self.shard
    }

    fn same_run(&self, other: &Self) -> bool {
        self.difference(other).is_none()
    }

    fn difference(&self, other: &Self) -> Option<String> {
        if self.shard.count != other.shard.count {
            return Some(format!(
                "one of {} shards, not of {}",
                self.shard.count, other.shard.count
            ));
        }
        if self.run != other.run {
            return Some(format!(
                "made with `{}`, not `{}`",
                self.run.command_line(),
                other.run.command_line()
            ));
        }
        if self.executions != other.executions {
            return Some(format!(
                "executions {:?}, not {:?}",
                self.executions, other.executions
            ));
        }
        let same_units = self.units.len() == other.units.len()
            && self
                .units
                .iter()
                .zip(&other.units)
                .all(|(a, b)| (&a.method, &a.ball, a.trials) == (&b.method, &b.ball, b.trials));
        if !same_units {
            return Some("other methods, balls or trial counts".into());
        }
        let (a, b) = self
            .units
            .iter()
            .zip(&other.units)
            .find(|(a, b)| a.inputs_crc32 != b.inputs_crc32)?;
        Some(format!(
            "its generated trajectories of {} on the {} ball differ (CRC-32 {:08x}, not {:08x}): made from other data or models (another --prepare), or generated differently on another device",
            a.method, a.ball, a.inputs_crc32, b.inputs_crc32
        ))
    }
}

/// Folder of the evaluation shards (and of the merged `trials.csv`) of a run folder.
pub fn shards_dir(run: &Path) -> PathBuf {
    evaluation_dir(run)
}

/// What an evaluation runs: the methods on the paired tasks, under each execution.
pub struct EvaluationJob<'a, 'm> {
    /// The methods, in the tables' order.
    pub methods: &'a [Box<dyn Method + 'm>],
    /// The paired evaluation set's human demonstrations.
    pub paired_human: &'a Dataset,
    /// The paired evaluation set's expert robot trajectories.
    pub paired_robot: &'a Dataset,
    /// The episode settings shared by every method.
    pub options: &'a EpisodeOptions,
    /// The executions, in order.
    pub executions: &'a [Execution],
    /// The run's flags.
    pub run: RunFlags,
}

/// CRC-32 of the trials' generated trajectories (or failures) and expert trajectories.
fn inputs_crc32(inputs: &[TrialInput]) -> u32 {
    let mut e = Encoder::new();
    for input in inputs {
        match &input.trajectory {
            Ok(t) => {
                e.put(&0u8);
                e.put(t);
            }
            Err(failed) => {
                e.put(&1u8);
                e.put(&failed.reason);
            }
        }
        e.put(&input.expert);
    }
    crc32fast::hash(&e.into_bytes())
}

/// Appends the `trials.csv` rows of `part` (execution by execution, trial by trial) to
/// `text`; returns how many.
fn push_rows(
    text: &mut String,
    method: &str,
    ball: Ball,
    executions: &[Execution],
    part: &TrialPart,
) -> usize {
    let mut rows = 0;
    for (records, &execution) in part.records.iter().zip(executions) {
        for t in records {
            text.push_str(&trial_row(method, ball, execution, t));
            text.push('\n');
            rows += 1;
        }
    }
    rows
}

/// Runs shard `shard` of `job` and writes its rows, records and manifest into its folder
/// of [`shards_dir`]`(run)`; returns the manifest.
pub fn evaluate_shard(
    job: &EvaluationJob<'_, '_>,
    shard: ShardSpec,
    run: &Path,
) -> Result<EvaluationManifest> {
    let started = Instant::now();
    let EvaluationJob {
        methods,
        paired_human,
        paired_robot,
        options,
        executions,
        ..
    } = *job;
    let dir = shards_dir(run);
    let mut units = Vec::new();
    let mut text = String::new();
    let mut records = Encoder::new();
    records.raw(RECORDS_MAGIC);
    let mut rows = 0;
    for ball in Ball::ALL {
        let tasks = PairedTasks::of_ball(paired_human, paired_robot, ball)?;
        if tasks.is_empty() {
            continue;
        }
        for method in methods {
            let label = method.id().label();
            let trials = method.generate(&tasks)?;
            let part = shard.part(trials.len() as u64);
            let range = part.start as usize..part.end as usize;
            let part = run_trials(label, &trials, range, ball, options, executions)?;
            rows += push_rows(&mut text, label, ball, executions, &part);
            records.put(&method.device());
            records.put(&part);
            units.push(EvaluationUnit {
                method: label.to_string(),
                ball: ball.name().to_string(),
                trials: trials.len(),
                inputs_crc32: inputs_crc32(&trials),
            });
        }
    }
    let folder = shard.folder(&dir);
    write_atomic(&folder.join(TRIALS_FILE), text.as_bytes())?;
    write_atomic(&folder.join(RECORDS_FILE), &records.into_bytes())?;
    let manifest = EvaluationManifest {
        shard,
        run: job.run.clone(),
        executions: executions
            .iter()
            .map(|e| e.csv_name().to_string())
            .collect(),
        units,
        rows,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_manifest(&dir, &manifest)?;
    Ok(manifest)
}

/// The evaluation that the shards of a run make together.
pub struct MergedEvaluation {
    /// Every method's evaluation on every ball, with the rows of the methods that are not
    /// reproduced, in the unsharded stage's order.
    pub evaluations: Vec<Evaluated>,
    /// Each shard's evaluation wall time, s, in shard order.
    pub shard_seconds: Vec<f64>,
}

/// One shard's parts, unit by unit: the device each method generated on, and the part.
type ShardParts = Vec<(String, TrialPart)>;

/// Reads shard `m`'s records and checks them against its manifest and its `trials.csv`.
fn read_shard(dir: &Path, m: &EvaluationManifest, executions: &[Execution]) -> Result<ShardParts> {
    let folder = m.shard.folder(dir);
    let path = folder.join(RECORDS_FILE);
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let mut d = Decoder::new(&bytes, &path);
    if d.take(RECORDS_MAGIC.len()).ok() != Some(RECORDS_MAGIC) {
        return Err(Error::format(
            &path,
            "not an evaluation records file of this version (made by another xembody?)",
        ));
    }
    let mut parts = Vec::with_capacity(m.units.len());
    let mut text = String::new();
    for unit in &m.units {
        let ball = ball_named(&unit.ball).ok_or_else(|| {
            Error::format(folder.join(MANIFEST), format!("no ball `{}`", unit.ball))
        })?;
        let device: String = d.get()?;
        let part: TrialPart = d.get()?;
        let range = m.shard.part(unit.trials as u64);
        let fits = part.facts.len() as u64 == range.end - range.start
            && part.records.len() == executions.len()
            && part.records.iter().all(|records| {
                records.len() == part.facts.len()
                    && records
                        .iter()
                        .zip(range.clone())
                        .all(|(r, i)| r.index as u64 == i)
            });
        if !fits {
            return Err(d.error(format!(
                "the part of {} on the {} ball does not hold trials {range:?} under {} executions",
                unit.method,
                unit.ball,
                executions.len()
            )));
        }
        push_rows(&mut text, &unit.method, ball, executions, &part);
        parts.push((device, part));
    }
    d.finish()?;
    let rows_path = folder.join(TRIALS_FILE);
    let rows = std::fs::read_to_string(&rows_path).map_err(|e| Error::io(&rows_path, e))?;
    if rows != text {
        let line = rows
            .lines()
            .zip(text.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| rows.lines().count().min(text.lines().count()));
        return Err(Error::format(
            &rows_path,
            format!(
                "does not match {RECORDS_FILE} beside it (first at line {}: {} rows, the records make {})",
                line + 1,
                rows.lines().count(),
                text.lines().count()
            ),
        ));
    }
    if text.lines().count() != m.rows {
        return Err(Error::format(
            folder.join(MANIFEST),
            format!(
                "says {} rows; its records make {}",
                m.rows,
                text.lines().count()
            ),
        ));
    }
    Ok(parts)
}

fn ball_named(name: &str) -> Option<Ball> {
    Ball::ALL.into_iter().find(|b| b.name() == name)
}

/// Reads every evaluation shard of `cfg`'s run folder, checks that they make one complete
/// run of `cfg`'s flags and that each is whole, and puts their parts together into the
/// evaluation of the unsharded stage. Errors name the file at fault.
pub fn read_evaluation_shards(cfg: &PipelineConfig) -> Result<MergedEvaluation> {
    let dir = shards_dir(&cfg.out);
    let manifests: Vec<EvaluationManifest> = read_manifests(&dir)?;
    let first = &manifests[0];
    let first_path = first.shard.folder(&dir).join(MANIFEST);
    let flags = RunFlags::of(cfg);
    if first.run != flags {
        return Err(Error::format(
            &first_path,
            format!(
                "the shards were made with `{}`, this merge was given `{}`: give --merge the shards' flags",
                first.run.command_line(),
                flags.command_line()
            ),
        ));
    }
    let executions = first
        .executions
        .iter()
        .map(|name| {
            Execution::parse(name)
                .ok_or_else(|| Error::format(&first_path, format!("no execution `{name}`")))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut shards = Vec::with_capacity(manifests.len());
    for m in &manifests {
        shards.push(read_shard(&dir, m, &executions)?.into_iter());
    }
    let mut evaluations = Vec::new();
    for (k, unit) in first.units.iter().enumerate() {
        let id = MethodId::from_label(&unit.method).ok_or_else(|| {
            Error::format(
                &first_path,
                format!("no method is labelled `{}` in this version", unit.method),
            )
        })?;
        let ball = ball_named(&unit.ball)
            .ok_or_else(|| Error::format(&first_path, format!("no ball `{}`", unit.ball)))?;
        let mut devices: Vec<String> = Vec::new();
        let mut whole = TrialPart {
            facts: Vec::with_capacity(unit.trials),
            records: vec![Vec::with_capacity(unit.trials); executions.len()],
        };
        for parts in &mut shards {
            // Every shard holds one part per unit (checked by read_shard).
            let Some((device, part)) = parts.next() else {
                return Err(Error::invalid(
                    dir.display().to_string(),
                    format!(
                        "a shard has no part of {} on the {} ball",
                        unit.method, unit.ball
                    ),
                ));
            };
            if !devices.contains(&device) {
                devices.push(device);
            }
            whole.facts.extend(part.facts);
            for (all, records) in whole.records.iter_mut().zip(part.records) {
                all.extend(records);
            }
        }
        let device = devices.join("; ");
        let evaluation = summarise_trials(id.label(), ball, &device, &executions, whole)?;
        evaluations.push(Evaluated { id, evaluation });
        // The unsharded stage lists the methods that are not reproduced after each ball's.
        let last_of_ball = first
            .units
            .get(k + 1)
            .is_none_or(|next| next.ball != unit.ball);
        if last_of_ball {
            for id in NOT_REPRODUCED {
                evaluations.push(Evaluated {
                    id,
                    evaluation: not_reproduced(id, ball, &executions),
                });
            }
        }
    }
    Ok(MergedEvaluation {
        evaluations,
        shard_seconds: manifests.iter().map(|m| m.seconds).collect(),
    })
}
