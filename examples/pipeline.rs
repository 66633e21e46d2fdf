//! The main job: generate data, train the CycleVAE (and its ablations), run every method
//! on the paired tasks in the simulator, and write report.md, results.csv and pictures.
//!
//! cargo run --release --example pipeline [-- --out runs/latest] [--paper] [--fresh]
//!
//! Uses `Device::from_env()` (XEMBODY_DEVICE), so a GPU is used when present.

use xembody::cli::Args;
use xembody::pipeline::estimate::paper_scale_estimate;
use xembody::pipeline::{run, PipelineConfig, Scale};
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
        Scale::Tiny
    } else if args.flag("paper") {
        Scale::Paper
    } else {
        Scale::Default
    };
    let mut base = PipelineConfig::preset(scale);
    base.out = args.path("out", "runs/latest")?;
    base.seed = args.get("seed", 0)?;
    base.fresh = args.flag("fresh");
    base.device = Device::from_env()?;
    let steps = args.get("steps", base.budget.steps)?;
    let trials = args.get("trials", base.sizes.paired_per_ball)?;
    let cfg = base.clone().with_cyclevae_steps(steps).with_trials(trials);
    run(&cfg)?;
    if scale != Scale::Paper {
        // What the paper's scale would cost here, from this run's stage times.
        let paper = PipelineConfig {
            out: base.out.clone(),
            seed: base.seed,
            fresh: base.fresh,
            device: base.device.clone(),
            ..PipelineConfig::paper()
        };
        let estimate = paper_scale_estimate(&cfg, &paper)?;
        println!("{}", estimate.summary());
        estimate.append_to_report(&cfg.out)?;
    }
    Ok(())
}
