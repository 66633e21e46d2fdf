//! The main job: generate data, train the CycleVAE (and its ablations), run every method
//! on the paired tasks in the simulator, and write report.md, results.csv and pictures.
//!
//! cargo run --release --example pipeline [-- --out runs/latest] [--paper] [--fresh]
//!
//! Uses `Device::from_env()` (XEMBODY_DEVICE), so a GPU is used when present.

use xembody::cli::Args;
use xembody::eval::baselines::bc::PolicyConfig;
use xembody::eval::baselines::decision::DecisionConfig;
use xembody::model::{BehaviorConfig, CycleVaeConfig};
use xembody::pipeline::cyclevae_stage::TrainingBudget;
use xembody::pipeline::estimate::paper_scale_estimate;
use xembody::pipeline::run::{run, PipelineConfig};
use xembody::pipeline::{DatasetSizes, PairedBaseline};
use xembody::{Device, Result};

const FLAGS: &[(&str, &str)] = &[
    ("out", "run folder (default runs/latest)"),
    (
        "paper",
        "the paper's scale: 10,000 human and 1,000 robot trajectories, 50 trials per ball",
    ),
    (
        "tiny",
        "a seconds-long smoke run (a few trajectories and steps) for CI",
    ),
    ("steps", "CycleVAE optimiser steps per variant"),
    ("trials", "paired evaluation tasks per ball"),
    ("seed", "seed of the whole run (default 0)"),
    ("fresh", "redo every stage even when its outputs exist"),
];

fn main() {
    if let Err(e) = main_result() {
        eprintln!("pipeline failed: {e}");
        std::process::exit(1);
    }
}

fn main_result() -> Result<()> {
    let args = Args::from_env(FLAGS)?;
    if args.help_requested() {
        return Ok(());
    }
    let scale = if args.flag("tiny") {
        "tiny"
    } else if args.flag("paper") {
        "paper"
    } else {
        "default"
    };
    let cfg = scale_config(scale, &args, true)?;
    run(&cfg)?;
    if scale != "paper" {
        // What the paper's scale would cost here, from this run's stage times.
        let paper = scale_config("paper", &args, false)?;
        let estimate = paper_scale_estimate(&cfg, &paper)?;
        println!("{}", estimate.summary());
        estimate.append_to_report(&cfg.out)?;
    }
    Ok(())
}

/// The whole configuration of a scale; `overrides` applies --steps and --trials.
fn scale_config(scale: &str, args: &Args, overrides: bool) -> Result<PipelineConfig> {
    let (mut sizes, mut budget, cyclevae) = if scale == "tiny" {
        let small = CycleVaeConfig {
            hidden: vec![64, 32],
            latent: 8,
            map_hidden: 16,
            top_k: 4,
            ..CycleVaeConfig::default()
        };
        (
            DatasetSizes {
                human: 40,
                robot: 16,
                paired_per_ball: 2,
            },
            TrainingBudget {
                steps: 6,
                batch: 8,
                lr: 1e-3,
            },
            small,
        )
    } else if scale == "paper" {
        (
            DatasetSizes::PAPER,
            TrainingBudget {
                steps: 3000,
                batch: 128,
                lr: 1e-3,
            },
            CycleVaeConfig::default(),
        )
    } else {
        // The default scale narrows the CycleVAE (the paper-scale run uses the default
        // [1024, 512] architecture) so that five variants train in minutes on 2 cores.
        let narrow = CycleVaeConfig {
            hidden: vec![256, 128],
            ..CycleVaeConfig::default()
        };
        (
            DatasetSizes::DEFAULT,
            TrainingBudget {
                steps: 1000,
                batch: 64,
                lr: 1e-3,
            },
            narrow,
        )
    };
    let (behavior, behavior_budget) = if scale == "tiny" {
        (
            BehaviorConfig {
                d_model: 16,
                layers: 1,
                heads: 2,
                mlp_width: 32,
                context: 128,
            },
            TrainingBudget {
                steps: 4,
                batch: 4,
                lr: 1e-3,
            },
        )
    } else if scale == "paper" {
        (
            BehaviorConfig::default(),
            TrainingBudget {
                steps: 2000,
                batch: 64,
                lr: 1e-3,
            },
        )
    } else {
        (
            BehaviorConfig::default(),
            TrainingBudget {
                steps: 400,
                batch: 32,
                lr: 1e-3,
            },
        )
    };
    let bc = if scale == "tiny" {
        PolicyConfig {
            d_model: 16,
            layers: 1,
            heads: 2,
            mlp_width: 32,
            batch: 4,
            steps: 4,
            lr: 1e-3,
        }
    } else {
        PolicyConfig::default()
    };
    if overrides {
        budget.steps = args.get("steps", budget.steps)?;
        sizes.paired_per_ball = args.get("trials", sizes.paired_per_ball)?;
    }
    // The Decision Transformer gets the behaviour-cloning policy's sizes and budget, and
    // one simulated, return-labelled perturbed copy of each expert trajectory.
    let decision = DecisionConfig {
        policy: bc,
        copies: 1,
    };
    // The paired upper bound: as many paired training tasks as the robot set holds, and
    // the CycleVAE's budget.
    let paired = PairedBaseline {
        per_ball: (sizes.robot / 2).max(1),
        budget,
    };
    Ok(PipelineConfig {
        out: args.path("out", "runs/latest")?,
        sizes,
        cyclevae,
        budget,
        seed: args.get("seed", 0)?,
        fresh: args.flag("fresh"),
        behavior,
        behavior_budget,
        bc,
        decision,
        paired,
        scale: scale.to_string(),
        device: Device::from_env()?,
    })
}
