//! Trains a CycleVAE on unpaired human and robot MCAP datasets and writes the checkpoint
//! and loss curves.
//!
//! cargo run --release --example train_cyclevae -- --human data/human.mcap \
//!     --robot data/robot.mcap --out runs/cyclevae [--steps 2000] [--device cpu]

use std::path::Path;
use xembody::cli::Args;
use xembody::data::mcap::read_dataset;
use xembody::model::cyclevae_task::CycleVaeTask;
use xembody::model::{CycleVae, CycleVaeConfig, DecoderKind, TemporalDecoderConfig};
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
    (
        "hidden",
        "encoder hidden widths, comma separated (default 1024,512)",
    ),
    ("latent", "latent size (default 32)"),
    (
        "decoder",
        "flat (the paper's MLP) | temporal (convolutions over time) (default flat)",
    ),
    ("kl-weight", "weight of the KL terms (default 0.0005)"),
    ("lambda-cycle", "weight of the cycle loss (default 1)"),
    (
        "lambda-align",
        "weight of the alignment losses (default 0.01)",
    ),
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
    let defaults = CycleVaeConfig::default();
    let hidden = match args.opt::<String>("hidden")? {
        Some(list) => parse_widths(&list)?,
        None => defaults.hidden.clone(),
    };
    let config = CycleVaeConfig {
        hidden,
        latent: args.get("latent", defaults.latent)?,
        kl_weight: args.get("kl-weight", defaults.kl_weight)?,
        decoder: match args.get("decoder", "flat".to_string())?.as_str() {
            "flat" => DecoderKind::Flat,
            "temporal" => DecoderKind::Temporal(TemporalDecoderConfig::default()),
            other => {
                return Err(xembody::Error::invalid(
                    "--decoder",
                    format!("'{other}' is not flat or temporal"),
                ))
            }
        },
        lambda_cycle: args.get("lambda-cycle", 1.0)?,
        lambda_align: args.get("lambda-align", defaults.lambda_align)?,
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

/// "1024,512" -> [1024, 512].
fn parse_widths(list: &str) -> Result<Vec<usize>> {
    list.split(',')
        .map(|w| {
            w.trim()
                .parse::<usize>()
                .ok()
                .filter(|&w| w > 0)
                .ok_or_else(|| {
                    xembody::Error::invalid(
                        "--hidden",
                        format!("'{w}' in '{list}' is not a positive width"),
                    )
                })
        })
        .collect()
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
