//! Trains the human behavior transformer (next-frame Gaussian) on a human MCAP dataset and
//! writes the checkpoint and loss curves.
//!
//! cargo run --release --example train_behavior -- --human data/human.mcap \
//!     --out runs/behavior [--steps 2000] [--device cpu]
//! cargo run --release --example train_behavior -- --synthetic 2000 --steps 300

use xembody::cli::Args;
use xembody::data::human::{generate, HumanOptions};
use xembody::data::mcap::read_dataset;
use xembody::model::{
    BehaviorConfig, BehaviorLoss, BehaviorTask, BehaviorTransformer, DEFAULT_INPUT_NOISE,
};
use xembody::train::{train, TrainConfig};
use xembody::{Adam, AdamConfig, Result};

const FLAGS: &[(&str, &str)] = &[
    ("human", "human dataset MCAP (default data/human.mcap)"),
    (
        "synthetic",
        "instead of --human, train on N synthetic demos (data::human::generate)",
    ),
    (
        "out",
        "run folder for checkpoint and curves (default runs/behavior)",
    ),
    ("steps", "optimiser steps (default 2000)"),
    ("batch", "demonstrations per step (default 64)"),
    ("lr", "peak learning rate (default 1e-3)"),
    ("loss", "nll | mse (default nll)"),
    (
        "input-noise",
        "std of Gaussian noise added to training inputs, normalised units (default 0.05)",
    ),
    ("d-model", "residual width (default 128)"),
    ("layers", "transformer blocks (default 4)"),
    ("heads", "attention heads (default 4)"),
    ("mlp", "MLP width (default 512)"),
    ("context", "context in frames (default 128)"),
    ("val-fraction", "held-out fraction (default 0.1)"),
    (
        "seed",
        "seed of split, initialisation and batches (default 0)",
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
    let seed: u64 = args.get("seed", 0)?;
    let data = match args.opt::<usize>("synthetic")? {
        Some(n) => generate(n, seed, &HumanOptions::default())?,
        None => read_dataset(&args.path("human", "data/human.mcap")?)?,
    };
    let (train_set, val_set) = data.split(args.get("val-fraction", 0.1)?, seed)?;
    let defaults = BehaviorConfig::default();
    let config = BehaviorConfig {
        d_model: args.get("d-model", defaults.d_model)?,
        layers: args.get("layers", defaults.layers)?,
        heads: args.get("heads", defaults.heads)?,
        mlp_width: args.get("mlp", defaults.mlp_width)?,
        context: args.get("context", defaults.context)?,
    };
    let steps: usize = args.get("steps", 2000)?;
    let batch: usize = args.get("batch", 64)?;
    let loss: BehaviorLoss = args.get("loss", BehaviorLoss::Nll)?;
    let model = BehaviorTransformer::new(config, train_set.stats().clone(), seed, &device)?;
    println!(
        "training behavior transformer ({} parameters, {config:?}) on {} human demos ({} held out), batch {batch}, {loss:?} loss, {}",
        model.parameter_count(),
        train_set.len(),
        val_set.len(),
        device.describe()
    );
    let mut task = BehaviorTask::new(model, &train_set, &val_set, batch, loss, seed)?
        .with_input_noise(args.get("input-noise", DEFAULT_INPUT_NOISE)?)?;
    let peak = args.get("lr", 1e-3f32)?;
    let mut adam = Adam::new(AdamConfig::adam(peak))?;
    let out = args.path("out", "runs/behavior")?;
    let cfg = TrainConfig {
        resume: !args.flag("fresh"),
        ..TrainConfig::warmup_cosine(steps, peak, 1.0, out.clone())
    };
    let report = train(&mut task, &mut adam, &cfg)?;
    let ms = 1e3 * report.seconds / (report.steps - report.start_step).max(1) as f64;
    print!(
        "trained steps {}..{} in {:.1} s ({ms:.0} ms/step); validation (normalised units):",
        report.start_step, report.steps, report.seconds
    );
    for (n, v) in report.names.iter().zip(&report.final_validation) {
        print!(" {n} {v:.4}");
    }
    println!(
        "\ncheckpoint: {}; curves: {}/train.png, val.png",
        report.checkpoint.display(),
        out.display()
    );
    Ok(())
}
