//! The main job: data, models, every method in the simulator, tables and pictures, in one
//! run folder. Stages whose outputs exist are reused unless `fresh` is set.

use super::alignment::latent_alignment;
use super::datasets::Datasets;
use super::evaluation::evaluate_methods;
use super::methods::pipeline_methods;
use super::models::{RunFolders, TrainedModels};
use super::report::{write_report, write_results_and_figures};
use super::stage::{Stage, StageTimes};
use crate::error::{Error, Result};
use crate::eval::Execution;
use crate::sim::EpisodeOptions;

pub use super::config::PipelineConfig;
pub use super::methods::BEHAVIOR_PREFIX;

/// Runs the whole experiment, stage by stage (see [`Stage`]).
pub fn run(cfg: &PipelineConfig) -> Result<()> {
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
    let evaluations = times.run(Stage::Evaluate, || {
        let methods = pipeline_methods(&data, &models, cfg.seed, &cfg.device)?;
        let options = EpisodeOptions::default();
        let evaluations = evaluate_methods(
            &methods,
            &data.paired_human,
            &data.paired_robot,
            &options,
            &Execution::ALL,
        )?;
        Ok((evaluations, false))
    })?;
    times.run(Stage::Report, || {
        write_results_and_figures(cfg, &folders, &data, &models, &evaluations)?;
        Ok(((), false))
    })?;
    write_report(cfg, &evaluations, &alignment, &times, &models)
}
