//! The supervised upper bound: human trajectory -> robot trajectory learnt with plain MSE
//! from PAIRED data (the same task performed by both bodies), which the CycleVAE never
//! gets.
//!
//! For a fair comparison it has the CycleVAE's human-to-robot inference path with the same
//! widths: a flat-MLP human encoder `T*31 -> hidden.. -> latent`, a latent map `latent ->
//! map_hidden -> latent` and a flat-MLP robot decoder `latent -> reversed hidden.. ->
//! T*12`, GELU between layers, over z-scored flattened trajectories; deterministic (no
//! sampling, no KL), trained end to end on the MSE of the normalised robot trajectory
//! with the CycleVAE's optimiser settings (Adam, warm-up + cosine, clip 5). It must be
//! trained on a paired set of its own: the pipeline's paired set is the evaluation set.

use crate::checkpoint::Checkpoint;
use crate::data::dataset::Dataset;
use crate::data::normalize::NormStats;
use crate::data::{Embodiment, Trajectory, HUMAN_DIM, ROBOT_DIM, STEPS};
use crate::error::{Error, Result};
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::{Activation, Mlp, Param};
use crate::rng::Rng;
use crate::tensor::{no_grad, Device, Tensor};
use crate::train::{checkpoint_path, train, LossTerms, TrainConfig, TrainTask};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Architecture and training budget of the paired mapping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairedConfig {
    /// Hidden widths of the encoder (the decoder uses them reversed).
    pub hidden: Vec<usize>,
    /// Latent width.
    pub latent: usize,
    /// Hidden width of the latent map.
    pub map_hidden: usize,
    /// Optimiser steps.
    pub steps: usize,
    /// Pairs per batch.
    pub batch: usize,
    /// Peak learning rate.
    pub lr: f32,
}

impl PairedConfig {
    /// The widths of a CycleVAE configuration with a training budget.
    pub fn like_cyclevae(
        cyclevae: &crate::model::CycleVaeConfig,
        steps: usize,
        batch: usize,
        lr: f32,
    ) -> PairedConfig {
        PairedConfig {
            hidden: cyclevae.hidden.clone(),
            latent: cyclevae.latent,
            map_hidden: cyclevae.map_hidden,
            steps,
            batch,
            lr,
        }
    }
}

/// A human -> robot trajectory regressor trained on pairs.
#[derive(Clone, Debug)]
pub struct PairedMapping {
    /// Architecture and budget.
    pub config: PairedConfig,
    /// `T*31 -> hidden.. -> latent`.
    pub encoder: Mlp,
    /// `latent -> map_hidden -> latent`.
    pub map: Mlp,
    /// `latent -> reversed hidden.. -> T*12`.
    pub decoder: Mlp,
    /// Statistics the human inputs are normalised with.
    pub human_stats: NormStats,
    /// Statistics the robot outputs are normalised with.
    pub robot_stats: NormStats,
    device: Device,
}

impl PairedMapping {
    /// A freshly initialised model for data normalised with the given statistics.
    pub fn new(
        config: PairedConfig,
        human_stats: NormStats,
        robot_stats: NormStats,
        seed: u64,
        device: &Device,
    ) -> Result<PairedMapping> {
        if human_stats.embodiment != Embodiment::Human
            || robot_stats.embodiment != Embodiment::Robot
        {
            return Err(Error::invalid(
                "PairedMapping::new",
                format!(
                    "statistics must be (human, robot), got ({}, {}): was a dataset of one embodiment given as the other's?",
                    human_stats.embodiment.name(),
                    robot_stats.embodiment.name()
                ),
            ));
        }
        let mut rng = Rng::new(seed);
        let mut enc = vec![STEPS * HUMAN_DIM];
        enc.extend_from_slice(&config.hidden);
        enc.push(config.latent);
        let mut dec = vec![config.latent];
        dec.extend(config.hidden.iter().rev());
        dec.push(STEPS * ROBOT_DIM);
        let gelu = Activation::Gelu;
        Ok(PairedMapping {
            encoder: Mlp::new("paired.encoder", &enc, gelu, &mut rng, device)?,
            map: Mlp::new(
                "paired.map",
                &[config.latent, config.map_hidden, config.latent],
                gelu,
                &mut rng,
                device,
            )?,
            decoder: Mlp::new("paired.decoder", &dec, gelu, &mut rng, device)?,
            config,
            human_stats,
            robot_stats,
            device: device.clone(),
        })
    }

    /// All trainable parameters.
    pub fn params(&self) -> Vec<Param> {
        let mut p = self.encoder.params();
        p.extend(self.map.params());
        p.extend(self.decoder.params());
        p
    }

    /// Normalised robot `[batch, T*12]` from normalised human `[batch, T*31]`.
    pub fn forward(&self, human: &Tensor) -> Result<Tensor> {
        self.decoder
            .forward(&self.map.forward(&self.encoder.forward(human)?)?)
    }

    /// Robot trajectories for human demonstrations (de-normalised).
    pub fn human_to_robot(&self, demos: &[Trajectory]) -> Result<Vec<Trajectory>> {
        let first = demos
            .first()
            .ok_or_else(|| Error::invalid("PairedMapping::human_to_robot", "no demonstrations"))?;
        let mut x = Vec::with_capacity(demos.len() * STEPS * HUMAN_DIM);
        for (i, d) in demos.iter().enumerate() {
            if d.embodiment != Embodiment::Human || d.steps() != STEPS {
                return Err(Error::invalid(
                    format!("PairedMapping::human_to_robot demo {i}"),
                    format!(
                        "expected {STEPS} human frames, got {} {} frames",
                        d.steps(),
                        d.embodiment.name()
                    ),
                ));
            }
            x.extend_from_slice(&self.human_stats.normalize(d)?.values);
        }
        no_grad(|| {
            let x = Tensor::from_vec(x, &[demos.len(), STEPS * HUMAN_DIM], &self.device)?;
            let mut y = self.forward(&x)?.to_vec()?;
            self.robot_stats.denormalize_in_place(&mut y)?;
            Dataset::trajectories_from_batch(Embodiment::Robot, first.dt, &y)
        })
    }

    /// Writes the weights, config and normalisation into `ck`.
    pub fn save_into(&self, ck: &mut Checkpoint) -> Result<()> {
        ck.put_params(&self.params())?;
        ck.put_config("paired.config", &self.config)?;
        ck.put_norm_stats("paired.norm.human", &self.human_stats, false)?;
        ck.put_norm_stats("paired.norm.robot", &self.robot_stats, false)?;
        Ok(())
    }

    /// Rebuilds a model from a checkpoint written by [`PairedMapping::save_into`].
    pub fn from_checkpoint(ck: &Checkpoint, device: &Device) -> Result<PairedMapping> {
        let config: PairedConfig = ck.config("paired.config", "paired-mapping")?;
        let model = PairedMapping::new(
            config,
            ck.norm_stats("paired.norm.human", Embodiment::Human)?,
            ck.norm_stats("paired.norm.robot", Embodiment::Robot)?,
            0,
            device,
        )?;
        ck.load_params(&model.params(), device)?;
        Ok(model)
    }
}

/// Training of a [`PairedMapping`]: MSE between predicted and paired robot trajectories,
/// both normalised; batches drawn from (seed, step).
pub struct PairedTask {
    /// The model being trained.
    pub model: PairedMapping,
    human: Vec<f32>,
    robot: Vec<f32>,
    train: Vec<usize>,
    val: Vec<usize>,
    batch: usize,
    seed: u64,
}

impl PairedTask {
    /// A task on pairs `(human[i], robot[i])`, with the pairs at `val` held out.
    pub fn new(
        model: PairedMapping,
        human: &Dataset,
        robot: &Dataset,
        (train, val): (Vec<usize>, Vec<usize>),
        batch: usize,
        seed: u64,
    ) -> Result<PairedTask> {
        check_pairs(human, robot)?;
        if train.is_empty() || batch == 0 {
            return Err(Error::invalid(
                "PairedTask",
                "needs training pairs and batch > 0",
            ));
        }
        let all: Vec<usize> = (0..human.len()).collect();
        Ok(PairedTask {
            human: human.normalized_batch(&all, &model.human_stats)?,
            robot: robot.normalized_batch(&all, &model.robot_stats)?,
            model,
            train,
            val,
            batch,
            seed,
        })
    }

    fn loss_of(&self, indices: &[usize]) -> Result<Tensor> {
        let (wh, wr) = (STEPS * HUMAN_DIM, STEPS * ROBOT_DIM);
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for &i in indices {
            x.extend_from_slice(&self.human[i * wh..(i + 1) * wh]);
            y.extend_from_slice(&self.robot[i * wr..(i + 1) * wr]);
        }
        let n = indices.len();
        let x = Tensor::from_vec(x, &[n, wh], &self.model.device)?;
        let y = Tensor::from_vec(y, &[n, wr], &self.model.device)?;
        self.model.forward(&x)?.mse_loss(&y)
    }
}

impl TrainTask for PairedTask {
    fn params(&self) -> Vec<Param> {
        self.model.params()
    }
    fn term_names(&self) -> Vec<String> {
        Vec::new()
    }
    fn train_loss(&mut self, step: usize) -> Result<LossTerms> {
        let mut rng = Rng::for_item(self.seed, step as u64);
        let idx: Vec<usize> = (0..self.batch)
            .map(|_| self.train[rng.below(self.train.len())])
            .collect();
        Ok(LossTerms {
            total: self.loss_of(&idx)?,
            terms: Vec::new(),
        })
    }
    fn validate(&mut self) -> Result<Vec<f32>> {
        // Held-out pairs when there are any, else the training pairs.
        let set = if self.val.is_empty() {
            &self.train
        } else {
            &self.val
        };
        let idx: Vec<usize> = set.iter().copied().take(256).collect();
        Ok(vec![no_grad(|| self.loss_of(&idx))?.item()?])
    }
    fn save_extra(&self, ck: &mut Checkpoint) -> Result<()> {
        self.model.save_into(ck)
    }
    fn device(&self) -> &Device {
        &self.model.device
    }
}

fn check_pairs(human: &Dataset, robot: &Dataset) -> Result<()> {
    if human.embodiment() != Embodiment::Human || robot.embodiment() != Embodiment::Robot {
        return Err(Error::invalid(
            "paired data",
            "needs a human and a robot dataset",
        ));
    }
    if human.len() != robot.len() {
        return Err(Error::invalid(
            "paired data",
            format!(
                "{} human but {} robot trajectories: not pairs",
                human.len(),
                robot.len()
            ),
        ));
    }
    Ok(())
}

/// Trains the paired mapping on pairs `(human[i], robot[i])` (10 % held out for
/// validation, at least one pair when there are two or more) with the shared trainer, or
/// loads it when `out_dir` holds a checkpoint of the same widths finished at
/// `config.steps` (a checkpoint of the same widths at another step is continued, as the
/// CycleVAE stage does); returns the model and whether it was loaded.
pub fn train_paired(
    human: &Dataset,
    robot: &Dataset,
    config: &PairedConfig,
    seed: u64,
    out_dir: &Path,
    device: &Device,
) -> Result<(PairedMapping, bool)> {
    check_pairs(human, robot)?;
    let ck_path = checkpoint_path(out_dir);
    if ck_path.exists() {
        let ck = Checkpoint::load(&ck_path)?;
        let loaded = PairedMapping::from_checkpoint(&ck, device)?;
        let widths = |c: &PairedConfig| (c.hidden.clone(), c.latent, c.map_hidden);
        if widths(&loaded.config) != widths(config) {
            return Err(Error::invalid(
                format!("checkpoint {}", ck_path.display()),
                "was trained with other paired-mapping widths; rerun with --fresh or another --out",
            ));
        }
        if ck.meta("train.step").and_then(|s| s.parse::<usize>().ok()) == Some(config.steps) {
            return Ok((loaded, true));
        }
    }
    let fraction = if human.len() >= 2 {
        (0.1f64).max(1.0 / human.len() as f64).min(0.5)
    } else {
        0.0
    };
    let (train_idx, val_idx) = human.split_indices(fraction, seed)?;
    let train_human = human.subset(&train_idx)?;
    let train_robot = robot.subset(&train_idx)?;
    let model = PairedMapping::new(
        config.clone(),
        train_human.stats().clone(),
        train_robot.stats().clone(),
        seed,
        device,
    )?;
    let batch = config.batch.min(train_idx.len()).max(1);
    let mut task = PairedTask::new(model, human, robot, (train_idx, val_idx), batch, seed)?;
    let mut adam = Adam::new(AdamConfig::adam(config.lr))?;
    let cfg = TrainConfig::warmup_cosine(config.steps, config.lr, 5.0, out_dir.to_path_buf());
    train(&mut task, &mut adam, &cfg)?;
    Ok((task.model, false))
}
