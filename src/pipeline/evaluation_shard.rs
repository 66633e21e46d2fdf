//! The evaluation stage split across processes or cluster nodes: shard `i` of `n` runs
//! a contiguous part of every method's trials on every ball in the simulator, and
//! [`merge_evaluation_shards`] combines the parts into exactly the `trials.csv` of the
//! unsharded stage (the same bytes).
//!
//! Exactness rests on a trial's episode depending only on its trajectory, the ball and
//! its index ([`run_trials`]). Every shard generates every trial's trajectory (generation
//! is deterministic and cheap next to the simulation) and simulates its part. A shard's
//! rows are laid out method by method, execution by execution, so the merge interleaves
//! the shards' parts in the unsharded order without parsing them.

use super::evaluation::{evaluation_dir, TRIALS_FILE};
use super::method::{Method, PairedTasks};
use super::shard::{read_manifests, write_manifest, ShardPart, ShardSpec};
use crate::data::dataset::Dataset;
use crate::error::{Error, Result};
use crate::eval::harness::run_trials;
use crate::eval::trial_rows::{trial_row, TRIALS_HEADER};
use crate::eval::Execution;
use crate::fsutil::write_atomic;
use crate::sim::{Ball, EpisodeOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One method on one ball: the trials an evaluation shard splits.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EvaluationUnit {
    /// The method's label (the tables' text).
    pub method: String,
    /// The ball's name.
    pub ball: String,
    /// Trials of the whole run.
    pub trials: usize,
}

/// What an evaluation shard made, written beside its rows as `shard.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluationManifest {
    /// Which shard.
    pub shard: ShardSpec,
    /// The run's seed.
    pub seed: u64,
    /// The executions, in order ([`Execution::csv_name`]).
    pub executions: Vec<String>,
    /// Every method on every ball, in the unsharded order.
    pub units: Vec<EvaluationUnit>,
    /// Rows this shard wrote.
    pub rows: usize,
}

impl ShardPart for EvaluationManifest {
    fn spec(&self) -> ShardSpec {
        self.shard
    }

    fn same_run(&self, other: &Self) -> bool {
        self.shard.count == other.shard.count
            && self.seed == other.seed
            && self.executions == other.executions
            && self.units == other.units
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
    /// The run's seed.
    pub seed: u64,
}

/// Runs shard `shard` of `job` and writes its rows and manifest into its folder of
/// [`shards_dir`]`(run)`; returns the manifest.
pub fn evaluate_shard(
    job: &EvaluationJob<'_, '_>,
    shard: ShardSpec,
    run: &Path,
) -> Result<EvaluationManifest> {
    let EvaluationJob {
        methods,
        paired_human,
        paired_robot,
        options,
        executions,
        seed,
    } = *job;
    let dir = shards_dir(run);
    let mut units = Vec::new();
    let mut text = String::new();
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
            let records = run_trials(&trials, range, ball, options, executions)?;
            for (records, &execution) in records.iter().zip(executions) {
                for t in records {
                    text.push_str(&trial_row(label, ball, execution, t));
                    text.push('\n');
                    rows += 1;
                }
            }
            units.push(EvaluationUnit {
                method: label.to_string(),
                ball: ball.name().to_string(),
                trials: trials.len(),
            });
        }
    }
    write_atomic(&shard.folder(&dir).join(TRIALS_FILE), text.as_bytes())?;
    let manifest = EvaluationManifest {
        shard,
        seed,
        executions: executions
            .iter()
            .map(|e| e.csv_name().to_string())
            .collect(),
        units,
        rows,
    };
    write_manifest(&dir, &manifest)?;
    Ok(manifest)
}

/// Combines the evaluation shards of the run folder `run` into its `trials.csv` (the
/// bytes of the unsharded stage) and returns that file's path.
pub fn merge_evaluation_shards(run: &Path) -> Result<PathBuf> {
    let dir = shards_dir(run);
    let manifests: Vec<EvaluationManifest> = read_manifests(&dir)?;
    let mut parts: Vec<std::vec::IntoIter<String>> = Vec::with_capacity(manifests.len());
    for m in &manifests {
        let path = m.shard.folder(&dir).join(TRIALS_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let lines: Vec<String> = text.lines().map(str::to_string).collect();
        let expected: usize = m
            .units
            .iter()
            .map(|u| m.shard.part(u.trials as u64).count() * m.executions.len())
            .sum();
        if lines.len() != m.rows || lines.len() != expected {
            return Err(Error::format(
                &path,
                format!(
                    "{} rows; its manifest says {} and its part of the trials makes {expected}",
                    lines.len(),
                    m.rows
                ),
            ));
        }
        parts.push(lines.into_iter());
    }
    let first = &manifests[0];
    let mut out = format!("{TRIALS_HEADER}\n");
    for unit in &first.units {
        for _ in &first.executions {
            for (m, lines) in manifests.iter().zip(parts.iter_mut()) {
                for line in lines
                    .by_ref()
                    .take(m.shard.part(unit.trials as u64).count())
                {
                    out.push_str(&line);
                    out.push('\n');
                }
            }
        }
    }
    let path = dir.join(TRIALS_FILE);
    write_atomic(&path, out.as_bytes())?;
    Ok(path)
}
