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

/// A named CycleVAE configuration trained by the pipeline.
#[derive(Clone, Debug)]
pub struct Variant {
    /// Folder name and report label, e.g. `full`, `no_cycle`.
    pub name: &'static str,
    /// What the variant is, for the report.
    pub description: &'static str,
    /// The model's configuration.
    pub config: CycleVaeConfig,
}

/// The full model and the paper's ablations (Table I) plus the unaligned reference.
pub fn variants(base: &CycleVaeConfig) -> Vec<Variant> {
    let with = |f: &dyn Fn(&mut CycleVaeConfig)| {
        let mut c = base.clone();
        f(&mut c);
        c
    };
    vec![
        Variant {
            name: "full",
            description: "Ours: L_VAE + L_cycle + L_mean + L_cov",
            config: base.clone(),
        },
        Variant {
            name: "no_cycle",
            description: "ablation: without L_cycle",
            config: with(&|c| c.lambda_cycle = 0.0),
        },
        Variant {
            name: "no_align",
            description: "ablation: without L_mean + L_cov",
            config: with(&|c| c.lambda_align = 0.0),
        },
        Variant {
            name: "no_cov",
            description: "ablation: without L_cov",
            config: with(&|c| c.cov_weight = 0.0),
        },
        Variant {
            name: "unaligned",
            description: "lambda1 = lambda2 = 0 (\"before alignment\" for the MMD)",
            config: with(&|c| {
                c.lambda_cycle = 0.0;
                c.lambda_align = 0.0;
            }),
        },
    ]
}

/// Optimisation settings shared by every variant.
#[derive(Clone, Copy, Debug)]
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
    let out_dir = dir.join(variant.name);
    let ck_path = checkpoint_path(&out_dir);
    if ck_path.exists() {
        let ck = Checkpoint::load(&ck_path)?;
        let wanted = serde_json::to_string(&variant.config)
            .map_err(|e| Error::invalid("CycleVaeConfig", e.to_string()))?;
        if ck.meta("cyclevae.config") != Some(wanted.as_str()) {
            return Err(Error::invalid(
                format!("checkpoint {}", ck_path.display()),
                "was trained with another CycleVAE configuration; rerun with --fresh or another --out",
            ));
        }
        if ck.meta("train.step").and_then(|s| s.parse::<usize>().ok()) == Some(budget.steps) {
            return Ok((CycleVae::from_checkpoint(&ck, device)?, None));
        }
    }
    // 10 % held out, but at least 3 trajectories so validation covariances exist.
    let fraction = |d: &Dataset| (0.1f64).max(3.0 / d.len().max(1) as f64).min(0.5);
    let (human_train, human_val) = human.split(fraction(human), seed)?;
    let (robot_train, robot_val) = robot.split(fraction(robot), seed)?;
    let model = CycleVae::new(
        variant.config.clone(),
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
    let cfg = TrainConfig::warmup_cosine(budget.steps, budget.lr, 5.0, out_dir);
    let report = train(&mut task, &mut adam, &cfg)?;
    Ok((task.model, Some(report)))
}
