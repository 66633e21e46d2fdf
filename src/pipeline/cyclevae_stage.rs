//! Training the CycleVAE variants of an experiment (the full model, the ablations, and
//! the unaligned model the "before alignment" MMD is measured on).

use crate::checkpoint::Checkpoint;
use crate::data::dataset::Dataset;
use crate::error::{Error, Result};
use crate::model::cyclevae_task::CycleVaeTask;
use crate::model::{CycleVae, CycleVaeConfig};
use crate::nn::adam::{Adam, AdamConfig};
use crate::tensor::Device;
use crate::train::{checkpoint_path, train, TrainConfig, TrainReport};
use std::path::Path;

/// Which CycleVAE configuration of an experiment a model is: the full loss, an ablation,
/// or the unaligned reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum VariantId {
    /// The full loss: L_VAE + L_cycle + L_mean + L_cov.
    Full,
    /// Ablation: without L_cycle.
    NoCycle,
    /// Ablation: without L_mean + L_cov.
    NoAlign,
    /// Ablation: without L_cov.
    NoCov,
    /// lambda1 = lambda2 = 0, the "before alignment" model of the MMD.
    Unaligned,
}

impl VariantId {
    /// Every variant, in training (and table) order.
    pub const ALL: [VariantId; 5] = [
        VariantId::Full,
        VariantId::NoCycle,
        VariantId::NoAlign,
        VariantId::NoCov,
        VariantId::Unaligned,
    ];

    /// Folder name inside the run's `cyclevae/` and the name in stage labels.
    pub fn name(self) -> &'static str {
        match self {
            VariantId::Full => "full",
            VariantId::NoCycle => "no_cycle",
            VariantId::NoAlign => "no_align",
            VariantId::NoCov => "no_cov",
            VariantId::Unaligned => "unaligned",
        }
    }

    /// What the variant is, for the report.
    pub fn description(self) -> &'static str {
        match self {
            VariantId::Full => "Ours: L_VAE + L_cycle + L_mean + L_cov",
            VariantId::NoCycle => "ablation: without L_cycle",
            VariantId::NoAlign => "ablation: without L_mean + L_cov",
            VariantId::NoCov => "ablation: without L_cov",
            VariantId::Unaligned => "lambda1 = lambda2 = 0 (\"before alignment\" for the MMD)",
        }
    }

    /// The variant's configuration: `base` with its loss terms switched off.
    pub fn config(self, base: &CycleVaeConfig) -> CycleVaeConfig {
        let mut c = base.clone();
        match self {
            VariantId::Full => {}
            VariantId::NoCycle => c.lambda_cycle = 0.0,
            VariantId::NoAlign => c.lambda_align = 0.0,
            VariantId::NoCov => c.cov_weight = 0.0,
            VariantId::Unaligned => {
                c.lambda_cycle = 0.0;
                c.lambda_align = 0.0;
            }
        }
        c
    }
}

/// A CycleVAE configuration trained by the pipeline.
#[derive(Clone, Debug)]
pub struct Variant {
    /// Which variant.
    pub id: VariantId,
    /// The model's configuration.
    pub config: CycleVaeConfig,
}

/// The full model and the paper's ablations (Table I) plus the unaligned reference.
pub fn variants(base: &CycleVaeConfig) -> Vec<Variant> {
    VariantId::ALL
        .iter()
        .map(|&id| Variant {
            id,
            config: id.config(base),
        })
        .collect()
}

/// Optimisation settings shared by every variant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainingBudget {
    /// Optimiser steps.
    pub steps: usize,
    /// Trajectories per embodiment per batch.
    pub batch: usize,
    /// Peak learning rate.
    pub lr: f32,
}

/// Trains (or resumes, or loads when finished) one variant in `dir/<name>`.
pub fn train_variant(
    variant: &Variant,
    human: &Dataset,
    robot: &Dataset,
    budget: TrainingBudget,
    seed: u64,
    dir: &Path,
    device: &Device,
) -> Result<(CycleVae, Option<TrainReport>)> {
    let out_dir = dir.join(variant.id.name());
    let ck_path = checkpoint_path(&out_dir);
    if ck_path.exists() {
        let ck = Checkpoint::load(&ck_path)?;
        let mut wanted = Checkpoint::new();
        wanted.put_config("cyclevae.config", &variant.config)?;
        if ck.meta("cyclevae.config") != wanted.meta("cyclevae.config") {
            return Err(Error::invalid(
                format!("checkpoint {}", ck_path.display()),
                "was trained with another CycleVAE configuration; rerun with --fresh or another --out",
            ));
        }
        if ck.meta("train.step").and_then(|s| s.parse::<usize>().ok()) == Some(budget.steps) {
            return Ok((CycleVae::from_checkpoint(&ck, device)?, None));
        }
    }
    let (model, report) = train_cyclevae(
        variant.config.clone(),
        (human, robot),
        budget,
        seed,
        TrainConfig::warmup_cosine(budget.steps, budget.lr, 5.0, out_dir),
        device,
    )?;
    Ok((model, Some(report)))
}

/// The fraction of a dataset of `n` trajectories held out for validation: 10 %, but at
/// least 3 trajectories so validation covariances exist (and at most half).
pub fn validation_fraction(n: usize) -> f64 {
    (0.1f64).max(3.0 / n.max(1) as f64).min(0.5)
}

/// Trains a CycleVAE of `config` on unpaired `(human, robot)` data (each split by
/// [`validation_fraction`] with `seed`) as `train_cfg` says (its folder, schedule and
/// whether to resume); the batch is `budget.batch` per embodiment, at most the robot
/// training set.
pub fn train_cyclevae(
    config: CycleVaeConfig,
    (human, robot): (&Dataset, &Dataset),
    budget: TrainingBudget,
    seed: u64,
    train_cfg: TrainConfig,
    device: &Device,
) -> Result<(CycleVae, TrainReport)> {
    let (human_train, human_val) = human.split(validation_fraction(human.len()), seed)?;
    let (robot_train, robot_val) = robot.split(validation_fraction(robot.len()), seed)?;
    let model = CycleVae::new(
        config,
        human_train.stats().clone(),
        robot_train.stats().clone(),
        seed,
        device,
    )?;
    let batch = budget.batch.min(robot_train.len()).max(2);
    let mut task = CycleVaeTask::new(
        model,
        (human_train, human_val),
        (robot_train, robot_val),
        (batch, batch),
        seed,
    )?;
    let mut adam = Adam::new(AdamConfig::adam(budget.lr))?;
    let report = train(&mut task, &mut adam, &train_cfg)?;
    Ok((task.model, report))
}
