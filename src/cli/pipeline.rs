//! `xembody pipeline` (and `cargo run --release --example pipeline`): the main job at one
//! of the preset scales, then the estimated time of the paper's scale on this machine.

use super::{DeviceArg, Run};
use crate::error::Result;
use crate::pipeline::config::{DEFAULT_OUT, DEFAULT_SEED};
use crate::pipeline::estimate::paper_scale_estimate;
use crate::pipeline::run::{merge, prepare, run_evaluation_shard};
use crate::pipeline::shard::ShardSpec;
use crate::pipeline::{run, PipelineConfig, Scale};
use clap::Parser;
use std::path::PathBuf;

/// Arguments of the main job.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "The main job: generate data, train the CycleVAE (and its ablations) and every baseline, run every method on the paired tasks in the simulator, and write report.md, results.csv and pictures"
)]
pub struct PipelineArgs {
    /// Run folder.
    #[arg(long, default_value = DEFAULT_OUT)]
    pub out: PathBuf,
    /// The paper's scale: 10,000 human and 1,000 robot trajectories, 50 trials per ball.
    #[arg(long, conflicts_with = "tiny")]
    pub paper: bool,
    /// A seconds-long smoke run (a few trajectories and steps) for CI.
    #[arg(long)]
    pub tiny: bool,
    /// CycleVAE optimiser steps per variant [default: the scale's].
    #[arg(long)]
    pub steps: Option<usize>,
    /// Paired evaluation tasks per ball [default: the scale's].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Seed of the whole run.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Redo every stage even when its outputs exist.
    #[arg(long)]
    pub fresh: bool,
    /// Only run (or reuse) the stages before the evaluation, then stop (a cluster's first
    /// job, before the evaluation shards).
    #[arg(long, conflicts_with_all = ["shard", "merge"])]
    pub prepare: bool,
    /// Run (or reuse) the stages before the evaluation, then evaluate only shard
    /// INDEX/COUNT (0-based) of every method's trials, into --out/evaluation/shard-INDEX-of-COUNT.
    #[arg(long, conflicts_with = "merge")]
    pub shard: Option<ShardSpec>,
    /// Combine the evaluation shards in --out/evaluation into the trials.csv an unsharded
    /// run writes there, then finish the run as it would: results.csv, the figures and
    /// report.md (give the shards' flags; the stages before the evaluation are reused).
    #[arg(long, conflicts_with = "fresh")]
    pub merge: bool,
    /// Where models train and generate.
    #[command(flatten)]
    pub device: DeviceArg,
}

impl PipelineArgs {
    /// The scale the flags ask for.
    pub fn scale(&self) -> Scale {
        if self.tiny {
            Scale::Tiny
        } else if self.paper {
            Scale::Paper
        } else {
            Scale::Default
        }
    }

    /// The preset of `scale` with this run's folder, seed, freshness and device.
    fn preset(&self, scale: Scale) -> Result<PipelineConfig> {
        Ok(PipelineConfig {
            out: self.out.clone(),
            seed: self.seed,
            fresh: self.fresh,
            device: self.device.device()?,
            ..PipelineConfig::preset(scale)
        })
    }

    /// The configuration of the run: the scale's preset with --steps and --trials applied.
    pub fn config(&self) -> Result<PipelineConfig> {
        let mut cfg = self.preset(self.scale())?;
        use crate::limits::{positive_at_most, MAX_GENERATED};
        if let Some(steps) = self.steps {
            if steps == 0 {
                return Err(crate::error::Error::invalid(
                    "--steps",
                    "0 steps would evaluate untrained models; give at least 1",
                ));
            }
            cfg = cfg.with_cyclevae_steps(steps);
        }
        if let Some(trials) = self.trials {
            positive_at_most("--trials", trials, MAX_GENERATED, "MAX_GENERATED")?;
            cfg = cfg.with_trials(trials);
        }
        Ok(cfg)
    }
}

impl Run for PipelineArgs {
    fn run(self) -> Result<()> {
        let cfg = self.config()?;
        if let Some(shard) = self.shard {
            return run_evaluation_shard(&cfg, shard);
        }
        if self.prepare {
            prepare(&cfg)?;
            println!("stages before the evaluation done in {}", cfg.out.display());
            return Ok(());
        }
        if self.merge {
            merge(&cfg)?;
        } else {
            run(&cfg)?;
        }
        if cfg.scale != Scale::Paper {
            // What the paper's scale would cost here, from this run's stage times.
            let estimate = paper_scale_estimate(&cfg, &self.preset(Scale::Paper)?)?;
            println!("{}", estimate.summary());
            estimate.append_to_report(&cfg.out)?;
        }
        Ok(())
    }
}
