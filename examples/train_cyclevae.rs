//! Trains a CycleVAE on unpaired human and robot MCAP datasets and writes the checkpoint
//! and loss curves.
//!
//! cargo run --release --example train_cyclevae -- --human data/human.mcap \
//!     --robot data/robot.mcap --out runs/cyclevae [--steps 2000] [--device cpu]

use std::path::Path;
use xembody::cli::Args;
use xembody::data::mcap::read_dataset;
use xembody::model::cyclevae_task::CycleVaeTask;
use xembody::model::{CycleVae, CycleVaeConfig};
use xembody::train::{train, TrainConfig};
use xembody::{Adam, AdamConfig, Result};

const FLAGS: &[(&str, &str)] = &[
    ("human", "human dataset MCAP (default data/human.mcap)"),
    ("robot", "robot dataset MCAP (default data/robot.mcap)"),
    (
        "out",
        "run folder for checkpoint and curves (default runs/cyclevae)",
    ),
    ("steps", "optimiser steps (default 2000)"),
    (
        "batch",
        "trajectories per embodiment per step (default 128)",
    ),
    ("lr", "peak learning rate (default 1e-3)"),
    ("lambda-cycle", "weight of the cycle loss (default 1)"),
    ("lambda-align", "weight of the alignment losses (default 1)"),
    (
        "seed",
        "seed of initialisation, batches and sampling (default 0)",
    ),
    (
        "device",
        "cpu | gpu | gpu-soft | auto (default: XEMBODY_DEVICE, else auto)",
    ),
    (
        "fresh",
        "ignore an existing checkpoint in --out instead of resuming",
    ),
];

fn main() -> Result<()> {
    let args = Args::from_env(FLAGS)?;
    if args.help_requested() {
        return Ok(());
    }
    let device = args.device()?;
    let human = read_dataset(&args.path("human", "data/human.mcap")?)?;
    let robot = read_dataset(&args.path("robot", "data/robot.mcap")?)?;
    let seed: u64 = args.get("seed", 0)?;
    let steps: usize = args.get("steps", 2000)?;
    let batch: usize = args.get("batch", 128)?;
    let config = CycleVaeConfig {
        lambda_cycle: args.get("lambda-cycle", 1.0)?,
        lambda_align: args.get("lambda-align", 1.0)?,
        ..CycleVaeConfig::default()
    };
    let (human_train, human_val) = human.split(0.1, seed)?;
    let (robot_train, robot_val) = robot.split(0.1, seed)?;
    println!(
        "training CycleVAE on {} human / {} robot trajectories ({} / {} held out), {}",
        human_train.len(),
        robot_train.len(),
        human_val.len(),
        robot_val.len(),
        device.describe()
    );
    let model = CycleVae::new(
        config,
        human_train.stats().clone(),
        robot_train.stats().clone(),
        seed,
        &device,
    )?;
    let mut task = CycleVaeTask::new(
        model,
        (human_train, human_val),
        (robot_train, robot_val),
        (batch, batch),
        seed,
    )?;
    let peak = args.get("lr", 1e-3f32)?;
    let mut adam = Adam::new(AdamConfig::adam(peak))?;
    let out = args.path("out", "runs/cyclevae")?;
    let cfg = TrainConfig {
        resume: !args.flag("fresh"),
        ..TrainConfig::warmup_cosine(steps, peak, 5.0, out.clone())
    };
    let report = train(&mut task, &mut adam, &cfg)?;
    println!("{}", summary(&report, &out));
    Ok(())
}

fn summary(report: &xembody::train::TrainReport, out: &Path) -> String {
    let mut s = format!(
        "trained steps {}..{} in {:.1} s; validation:",
        report.start_step, report.steps, report.seconds
    );
    for (n, v) in report.names.iter().zip(&report.final_validation) {
        s += &format!(" {n} {v:.4}");
    }
    s + &format!(
        "\ncheckpoint: {}; curves: {}/train.png, val.png",
        report.checkpoint.display(),
        out.display()
    )
}
