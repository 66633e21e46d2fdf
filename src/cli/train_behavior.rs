//! `xembody train-behavior`: the human behavior transformer (next-frame Gaussian) trained
//! on a human MCAP dataset or on synthetic demonstrations.

use super::{DeviceArg, Run};
use crate::data::human::{generate, HumanOptions};
use crate::data::mcap::read_dataset_of;
use crate::error::{Error, Result};
use crate::model::{
    BehaviorConfig, BehaviorLoss, BehaviorTask, BehaviorTransformer, DEFAULT_INPUT_NOISE,
};
use crate::nn::{Adam, AdamConfig};
use crate::train::{train, TrainConfig};
use clap::Parser;
use std::path::PathBuf;

/// Arguments of `train-behavior`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Trains the human behavior transformer (next-frame Gaussian) on a human MCAP dataset and writes the checkpoint and loss curves"
)]
pub struct TrainBehaviorArgs {
    /// Human dataset MCAP.
    #[arg(long, default_value = "data/human.mcap")]
    pub human: PathBuf,
    /// Instead of --human, train on N synthetic demos (data::human::generate).
    #[arg(long)]
    pub synthetic: Option<usize>,
    /// Run folder for checkpoint and curves.
    #[arg(long, default_value = "runs/behavior")]
    pub out: PathBuf,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Demonstrations per step.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// nll | mse.
    #[arg(long, default_value = "nll")]
    pub loss: BehaviorLoss,
    /// Std of Gaussian noise added to training inputs, normalised units.
    #[arg(long, default_value_t = DEFAULT_INPUT_NOISE)]
    pub input_noise: f32,
    /// Residual width [default: BehaviorConfig's, 128].
    #[arg(long)]
    pub d_model: Option<usize>,
    /// Transformer blocks [default: BehaviorConfig's, 4].
    #[arg(long)]
    pub layers: Option<usize>,
    /// Attention heads [default: BehaviorConfig's, 4].
    #[arg(long)]
    pub heads: Option<usize>,
    /// MLP width [default: BehaviorConfig's, 512].
    #[arg(long)]
    pub mlp: Option<usize>,
    /// Context in frames [default: BehaviorConfig's, 128].
    #[arg(long)]
    pub context: Option<usize>,
    /// Held-out fraction.
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    /// Seed of split, initialisation and batches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Ignore an existing checkpoint in --out instead of resuming.
    #[arg(long, conflicts_with = "fine_tune")]
    pub fresh: bool,
    /// Start from the weights of a checkpoint in --out that was trained with another
    /// config or data (same shapes), with a fresh optimiser, for --steps steps; recorded
    /// in the checkpoint as train.fine_tuned_from. Without it such a resume is refused.
    #[arg(long)]
    pub fine_tune: bool,
    /// Where the model trains.
    #[command(flatten)]
    pub device: DeviceArg,
}

impl TrainBehaviorArgs {
    /// The model sizes: [`BehaviorConfig::default`] with the flags given.
    pub fn config(&self) -> BehaviorConfig {
        let d = BehaviorConfig::default();
        BehaviorConfig {
            d_model: self.d_model.unwrap_or(d.d_model),
            layers: self.layers.unwrap_or(d.layers),
            heads: self.heads.unwrap_or(d.heads),
            mlp_width: self.mlp.unwrap_or(d.mlp_width),
            context: self.context.unwrap_or(d.context),
        }
    }
}

impl Run for TrainBehaviorArgs {
    fn run(self) -> Result<()> {
        if self.steps == 0 {
            return Err(Error::invalid(
                "--steps",
                "0 steps would write an untrained checkpoint; give at least 1",
            ));
        }
        use crate::limits::{at_most, positive_at_most, MAX_BATCH, MAX_GENERATED};
        positive_at_most("--batch", self.batch, MAX_BATCH, "MAX_BATCH")?;
        at_most(
            "--synthetic",
            self.synthetic.unwrap_or(0),
            MAX_GENERATED,
            "MAX_GENERATED",
        )?;
        self.config().validate()?;
        // The run folder's files must not be the datasets it trains on.
        for written in ["checkpoint.safetensors", "train.csv", "val.csv"] {
            crate::fsutil::refuse_overwrite(&self.out.join(written), &[&self.human])?;
        }
        let device = self.device.device()?;
        let data = match self.synthetic {
            Some(n) => generate(n, self.seed, &HumanOptions::default())?,
            None => read_dataset_of(&self.human, crate::data::Embodiment::Human, "--human")?,
        };
        let (train_set, val_set) = data.split(self.val_fraction, self.seed)?;
        let config = self.config();
        let model =
            BehaviorTransformer::new(config, train_set.stats().clone(), self.seed, &device)?;
        println!(
            "training behavior transformer ({} parameters, {config:?}) on {} human demos ({} held out), batch {}, {:?} loss, {}",
            model.parameter_count(),
            train_set.len(),
            val_set.len(),
            self.batch,
            self.loss,
            device.describe()
        );
        let mut task = BehaviorTask::new(
            model, &train_set, &val_set, self.batch, self.loss, self.seed,
        )?
        .with_input_noise(self.input_noise)?;
        let mut adam = Adam::new(AdamConfig::adam(self.lr))?;
        let cfg = TrainConfig {
            resume: crate::train::Resume::from_flags(self.fresh, self.fine_tune),
            ..TrainConfig::warmup_cosine(self.steps, self.lr, 1.0, self.out.clone())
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
            self.out.display()
        );
        Ok(())
    }
}
