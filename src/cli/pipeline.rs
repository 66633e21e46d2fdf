//! `xembody pipeline` (and `cargo run --release --example pipeline`): the main job at one
//! of the preset scales, then the estimated time of the paper's scale on this machine.

use super::{DeviceArg, Run};
use crate::error::Result;
use crate::pipeline::config::{DEFAULT_OUT, DEFAULT_SEED};
use crate::pipeline::estimate::paper_scale_estimate;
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
        run(&cfg)?;
        if cfg.scale != Scale::Paper {
            // What the paper's scale would cost here, from this run's stage times.
            let estimate = paper_scale_estimate(&cfg, &self.preset(Scale::Paper)?)?;
            println!("{}", estimate.summary());
            estimate.append_to_report(&cfg.out)?;
        }
        Ok(())
    }
}
