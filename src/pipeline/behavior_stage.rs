//! Training the human behavior transformer of an experiment and making demonstrations
//! with it (Table II and the no-expert path).

use super::cyclevae_stage::TrainingBudget;
use crate::checkpoint::Checkpoint;
use crate::data::dataset::Dataset;
use crate::error::Result;
use crate::model::{BehaviorConfig, BehaviorLoss, BehaviorTask, BehaviorTransformer};
use crate::nn::adam::{Adam, AdamConfig};
use crate::tensor::Device;
use crate::train::{checkpoint_path, train, TrainConfig};
use std::path::Path;

/// Trains (or resumes, or loads when finished) the transformer in `dir`.
pub fn train_behavior(
    config: BehaviorConfig,
    human: &Dataset,
    budget: TrainingBudget,
    seed: u64,
    dir: &Path,
    device: &Device,
) -> Result<(BehaviorTransformer, bool)> {
    let ck_path = checkpoint_path(dir);
    if ck_path.exists() {
        let ck = Checkpoint::load(&ck_path)?;
        if ck.meta("train.step").and_then(|s| s.parse::<usize>().ok()) == Some(budget.steps) {
            return Ok((BehaviorTransformer::from_checkpoint(&ck, device)?, true));
        }
    }
    let fraction = (0.1f64).max(2.0 / human.len().max(1) as f64).min(0.5);
    let (train_set, val_set) = human.split(fraction, seed)?;
    let model = BehaviorTransformer::new(config, train_set.stats().clone(), seed, device)?;
    let batch = budget.batch.min(train_set.len()).max(1);
    let mut task = BehaviorTask::new(model, &train_set, &val_set, batch, BehaviorLoss::Nll, seed)?;
    let mut adam = Adam::new(AdamConfig::adam(budget.lr))?;
    let cfg = TrainConfig::warmup_cosine(budget.steps, budget.lr, 1.0, dir.to_path_buf());
    train(&mut task, &mut adam, &cfg)?;
    Ok((task.model().clone(), false))
}
