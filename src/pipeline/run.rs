//! The main job: data, models, every method in the simulator, tables and pictures, in one
//! run folder. Stages whose outputs exist are reused unless `fresh` is set. On a cluster
//! the job splits into [`prepare`], the evaluation shards ([`run_evaluation_shard`]) and
//! [`merge`], which writes what [`run`] writes.

use super::alignment::{latent_alignment, Alignment};
use super::datasets::Datasets;
use super::evaluation::{evaluate_methods, evaluation_dir, trial_table, Evaluated, TRIALS_FILE};
use super::evaluation_shard::{evaluate_shard, read_evaluation_shards, EvaluationJob, RunFlags};
use super::methods::pipeline_methods;
use super::models::{RunFolders, TrainedModels};
use super::report::{write_report, write_results_and_figures};
use super::shard::ShardSpec;
use super::stage::{Stage, StageTimes};
use crate::error::{Error, Result};
use crate::eval::Execution;
use crate::fsutil::write_atomic;
use crate::sim::EpisodeOptions;

pub use super::config::PipelineConfig;
pub use super::methods::BEHAVIOR_PREFIX;

/// What the stages before the evaluation made.
pub struct Prepared {
    /// Stage times so far.
    pub times: StageTimes,
    /// The run's folders.
    pub folders: RunFolders,
    /// The four datasets.
    pub data: Datasets,
    /// Every trained model.
    pub models: TrainedModels,
    /// MMD and t-SNE before and after alignment.
    pub alignment: Alignment,
}

/// Runs (or reuses) the stages before the evaluation: data, training, latent alignment.
pub fn prepare(cfg: &PipelineConfig) -> Result<Prepared> {
    println!(
        "xembody pipeline: scale {}, device {}, run folder {}",
        cfg.scale.name(),
        cfg.device.describe(),
        cfg.out.display()
    );
    std::fs::create_dir_all(&cfg.out).map_err(|e| Error::io(&cfg.out, e))?;
    let mut times = StageTimes::load(&cfg.out);
    let folders = RunFolders::new(&cfg.out);
    let data = times.run(Stage::Data, || {
        Datasets::read_or_generate(&folders.data, cfg.sizes, cfg.seed, cfg.fresh)
    })?;
    let models = TrainedModels::train(cfg, &data, &folders, &mut times)?;
    let alignment = times.run(Stage::LatentAlignment, || {
        Ok((latent_alignment(&data, &models, &cfg.out, cfg.seed)?, false))
    })?;
    Ok(Prepared {
        times,
        folders,
        data,
        models,
        alignment,
    })
}

/// Runs the whole experiment, stage by stage (see [`Stage`]).
pub fn run(cfg: &PipelineConfig) -> Result<()> {
    let mut prepared = prepare(cfg)?;
    let (data, models) = (&prepared.data, &prepared.models);
    let evaluations = prepared.times.run(Stage::Evaluate, || {
        let methods = pipeline_methods(data, models, cfg.seed, &cfg.device)?;
        let options = EpisodeOptions::default();
        let evaluations = evaluate_methods(
            &methods,
            &data.paired_human,
            &data.paired_robot,
            &options,
            &Execution::ALL,
            &mut |line| println!("{line}"),
        )?;
        let trials = evaluation_dir(&cfg.out).join(TRIALS_FILE);
        write_atomic(&trials, trial_table(&evaluations).as_bytes())?;
        Ok((evaluations, false))
    })?;
    write_outputs(cfg, prepared, &evaluations)
}

/// The report stage, then `report.md`: what the run writes from its evaluation, whether
/// the evaluation ran here or in shards.
fn write_outputs(
    cfg: &PipelineConfig,
    prepared: Prepared,
    evaluations: &[Evaluated],
) -> Result<()> {
    let Prepared {
        mut times,
        folders,
        data,
        models,
        alignment,
    } = prepared;
    times.run(Stage::Report, || {
        write_results_and_figures(cfg, &folders, &data, &models, evaluations)?;
        Ok(((), false))
    })?;
    write_report(cfg, evaluations, &alignment, &times, &models)
}

/// Finishes a run whose evaluation ran in shards: checks the shards in the run folder's
/// `evaluation/` (one complete run of `cfg`'s flags) and combines them into
/// `evaluation/trials.csv`, then runs (or reuses) the stages before the evaluation and
/// writes `results.csv`, the figures and `report.md`, all as the unsharded run writes
/// them (wall-clock figures aside).
pub fn merge(cfg: &PipelineConfig) -> Result<()> {
    let merged = read_evaluation_shards(cfg)?;
    let trials = evaluation_dir(&cfg.out).join(TRIALS_FILE);
    write_atomic(&trials, trial_table(&merged.evaluations).as_bytes())?;
    println!(
        "merged {} evaluation shards into {}",
        merged.shard_seconds.len(),
        trials.display()
    );
    let mut prepared = prepare(cfg)?;
    prepared
        .times
        .record_shards(Stage::Evaluate, &merged.shard_seconds)?;
    write_outputs(cfg, prepared, &merged.evaluations)
}

/// The stages before the evaluation (reused where their outputs exist), then shard
/// `shard` of the evaluation stage into the run folder's `evaluation/` folder.
pub fn run_evaluation_shard(cfg: &PipelineConfig, shard: ShardSpec) -> Result<()> {
    let prepared = prepare(cfg)?;
    let methods = pipeline_methods(&prepared.data, &prepared.models, cfg.seed, &cfg.device)?;
    let job = EvaluationJob {
        methods: &methods,
        paired_human: &prepared.data.paired_human,
        paired_robot: &prepared.data.paired_robot,
        options: &EpisodeOptions::default(),
        executions: &Execution::ALL,
        run: RunFlags::of(cfg),
    };
    let m = evaluate_shard(&job, shard, &cfg.out)?;
    println!(
        "evaluation shard {}/{}: {} trial rows of {} methods x balls in {}",
        shard.index,
        shard.count,
        m.rows,
        m.units.len(),
        shard.folder(&evaluation_dir(&cfg.out)).display()
    );
    Ok(())
}
