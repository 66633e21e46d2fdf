//! `xembody train-cyclevae`: a CycleVAE trained on unpaired human and robot MCAP datasets
//! (checkpoint and loss curves in its run folder; resumes unless --fresh).

use super::{DeviceArg, Run};
use crate::data::mcap::read_dataset_of;
use crate::error::{Error, Result};
use crate::model::{CycleVaeConfig, DecoderKind, TemporalDecoderConfig};
use crate::pipeline::cyclevae_stage::{train_cyclevae, validation_fraction, TrainingBudget};
use crate::train::{TrainConfig, TrainReport};
use clap::{Parser, ValueEnum};
use std::path::{Path, PathBuf};

/// The CycleVAE's decoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DecoderArg {
    /// The paper's MLP.
    Flat,
    /// Convolutions over time.
    Temporal,
}

/// Arguments of `train-cyclevae`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Trains a CycleVAE on unpaired human and robot MCAP datasets and writes the checkpoint and loss curves"
)]
pub struct TrainCycleVaeArgs {
    /// Human dataset MCAP.
    #[arg(long, default_value = "data/human.mcap")]
    pub human: PathBuf,
    /// Robot dataset MCAP.
    #[arg(long, default_value = "data/robot.mcap")]
    pub robot: PathBuf,
    /// Run folder for checkpoint and curves.
    #[arg(long, default_value = "runs/cyclevae")]
    pub out: PathBuf,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Trajectories per embodiment per step (at most the robot training set).
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Encoder hidden widths, comma separated [default: CycleVaeConfig's, 1024,512].
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Latent size [default: CycleVaeConfig's, 32].
    #[arg(long)]
    pub latent: Option<usize>,
    /// The decoder.
    #[arg(long, value_enum, default_value_t = DecoderArg::Flat)]
    pub decoder: DecoderArg,
    /// Weight of the KL terms [default: CycleVaeConfig's].
    #[arg(long)]
    pub kl_weight: Option<f32>,
    /// Weight of the cycle loss [default: CycleVaeConfig's].
    #[arg(long)]
    pub lambda_cycle: Option<f32>,
    /// Weight of the alignment losses [default: CycleVaeConfig's].
    #[arg(long)]
    pub lambda_align: Option<f32>,
    /// Weight of the robot joints' derivative error [default: CycleVaeConfig's].
    #[arg(long)]
    pub motion_weight: Option<f32>,
    /// Weight of decoded robot motion beyond the limits [default: CycleVaeConfig's].
    #[arg(long)]
    pub feasibility_weight: Option<f32>,
    /// Seed of initialisation, batches and sampling.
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

impl TrainCycleVaeArgs {
    /// The model configuration: [`CycleVaeConfig::default`] with the flags given.
    pub fn config(&self) -> Result<CycleVaeConfig> {
        let d = CycleVaeConfig::default();
        if let Some(w) = self.hidden.iter().flatten().find(|&&w| w == 0) {
            return Err(Error::invalid(
                "--hidden",
                format!("{w} is not a positive width"),
            ));
        }
        Ok(CycleVaeConfig {
            hidden: self.hidden.clone().unwrap_or_else(|| d.hidden.clone()),
            latent: self.latent.unwrap_or(d.latent),
            kl_weight: self.kl_weight.unwrap_or(d.kl_weight),
            decoder: match self.decoder {
                DecoderArg::Flat => DecoderKind::Flat,
                DecoderArg::Temporal => DecoderKind::Temporal(TemporalDecoderConfig::default()),
            },
            lambda_cycle: self.lambda_cycle.unwrap_or(d.lambda_cycle),
            lambda_align: self.lambda_align.unwrap_or(d.lambda_align),
            motion_weight: self.motion_weight.unwrap_or(d.motion_weight),
            feasibility_weight: self.feasibility_weight.unwrap_or(d.feasibility_weight),
            ..d
        })
    }
}

impl Run for TrainCycleVaeArgs {
    fn run(self) -> Result<()> {
        if self.steps == 0 {
            return Err(Error::invalid(
                "--steps",
                "0 steps would write an untrained checkpoint; give at least 1",
            ));
        }
        crate::limits::positive_at_most(
            "--batch",
            self.batch,
            crate::limits::MAX_BATCH,
            "MAX_BATCH",
        )?;
        self.config()?.validate()?;
        // The run folder's files must not be the datasets it trains on.
        for written in ["checkpoint.safetensors", "train.csv", "val.csv"] {
            crate::fsutil::refuse_overwrite(&self.out.join(written), &[&self.human, &self.robot])?;
        }
        let device = self.device.device()?;
        let human = read_dataset_of(&self.human, crate::data::Embodiment::Human, "--human")?;
        let robot = read_dataset_of(&self.robot, crate::data::Embodiment::Robot, "--robot")?;
        println!(
            "training CycleVAE on {} human / {} robot trajectories ({:.0} % / {:.0} % held out), {}",
            human.len(),
            robot.len(),
            100.0 * validation_fraction(human.len()),
            100.0 * validation_fraction(robot.len()),
            device.describe()
        );
        let budget = TrainingBudget {
            steps: self.steps,
            batch: self.batch,
            lr: self.lr,
        };
        let train_cfg = TrainConfig {
            resume: crate::train::Resume::from_flags(self.fresh, self.fine_tune),
            ..TrainConfig::warmup_cosine(self.steps, self.lr, 5.0, self.out.clone())
        };
        let (_, report) = train_cyclevae(
            self.config()?,
            (&human, &robot),
            budget,
            self.seed,
            train_cfg,
            &device,
        )?;
        println!("{}", summary(&report, &self.out));
        Ok(())
    }
}

fn summary(report: &TrainReport, out: &Path) -> String {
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
