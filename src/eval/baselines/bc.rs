//! Imitation learning: a causal transformer policy trained by behaviour cloning on the
//! robot dataset, conditioned on the initial state (the first frame) and rolled out
//! autoregressively (next frame = current frame + predicted change, as the behavior
//! transformer does for human frames). Reuses the transformer blocks of `nn`.
//!
//! The policy sees only robot frames: the first frame fixes the arm pose and the ball,
//! not the task (release speed, lateral offset), so it reproduces the dataset's typical
//! toss rather than the demo's. That is what behaviour cloning from the initial state can
//! do here, and the comparison shows it.

use crate::checkpoint::Checkpoint;
use crate::data::channels::{Embodiment, ROBOT_DIM, STEPS};
use crate::data::{Dataset, NormStats, Trajectory};
use crate::error::{Error, Result};
use crate::nn::init::normal;
use crate::nn::{KvCache, LayerNorm, Linear, Param, TransformerBlock};
use crate::rng::Rng;
use crate::tensor::{no_grad, Device, Tensor};
use crate::train::{LossTerms, TrainTask};

/// Sizes and training length of the policy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolicyConfig {
    /// Width of the residual stream.
    pub d_model: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Attention heads.
    pub heads: usize,
    /// MLP hidden width.
    pub mlp_width: usize,
    /// Trajectories per training step.
    pub batch: usize,
    /// Optimiser steps.
    pub steps: usize,
    /// Adam learning rate.
    pub lr: f32,
}

impl Default for PolicyConfig {
    /// The pipeline's default scale (about a minute of training on 2 cores).
    fn default() -> Self {
        Self {
            d_model: 64,
            layers: 2,
            heads: 4,
            mlp_width: 128,
            batch: 16,
            steps: 600,
            lr: 1e-3,
        }
    }
}

/// A causal transformer over normalised robot frames predicting the next frame.
#[derive(Clone, Debug)]
pub struct RobotPolicy {
    /// Normalisation of the robot frames (the training set's).
    pub stats: NormStats,
    input: Linear,
    position: Param,
    blocks: Vec<TransformerBlock>,
    final_norm: LayerNorm,
    head: Linear,
    device: Device,
}

impl RobotPolicy {
    /// A freshly initialised policy.
    pub fn new(
        config: &PolicyConfig,
        stats: NormStats,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        if stats.dim() != ROBOT_DIM {
            return Err(Error::invalid(
                "RobotPolicy",
                "needs robot normalisation statistics",
            ));
        }
        let mut rng = Rng::new(seed);
        let d = config.d_model;
        let blocks = (0..config.layers)
            .map(|i| {
                TransformerBlock::new(
                    &format!("bc.block{i}"),
                    d,
                    config.heads,
                    config.mlp_width,
                    &mut rng,
                    device,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            stats,
            input: Linear::new("bc.input", ROBOT_DIM, d, &mut rng, device)?,
            position: Param::new("bc.position", normal(&[STEPS, d], 0.02, &mut rng, device)?),
            blocks,
            final_norm: LayerNorm::new("bc.final_norm", d, device)?,
            head: Linear::new("bc.head", d, ROBOT_DIM, &mut rng, device)?,
            device: device.clone(),
        })
    }

    /// All trainable parameters.
    pub fn params(&self) -> Vec<Param> {
        let mut p = self.input.params();
        p.push(self.position.clone());
        for b in &self.blocks {
            p.extend(b.params());
        }
        p.extend(self.final_norm.params());
        p.extend(self.head.params());
        p
    }

    /// Next-frame prediction after every frame of normalised `x` `[batch, t, 12]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let t = x.shape()[1];
        let mut h = self
            .input
            .forward(x)?
            .add(&self.position.get().narrow(0, 0, t)?)?;
        for b in &self.blocks {
            h = b.forward(&h)?;
        }
        x.add(&self.head.forward(&self.final_norm.forward(&h)?)?)
    }

    /// Rolls out 128-frame trajectories from the first frames of `initial` (robot
    /// trajectories; only frame 0 is read), with a key/value cache.
    pub fn rollout(&self, initial: &[Trajectory]) -> Result<Vec<Trajectory>> {
        let n = initial.len();
        if n == 0 {
            return Err(Error::invalid("RobotPolicy::rollout", "no initial states"));
        }
        no_grad(|| {
            let mut frames: Vec<f32> = Vec::with_capacity(n * ROBOT_DIM);
            for t in initial {
                if t.embodiment != Embodiment::Robot {
                    return Err(Error::invalid(
                        "RobotPolicy::rollout",
                        "initial states must be robot frames",
                    ));
                }
                frames.extend_from_slice(t.frame(0));
            }
            self.stats.normalize_in_place(&mut frames)?;
            let mut out: Vec<Vec<f32>> = frames.chunks(ROBOT_DIM).map(|f| f.to_vec()).collect();
            let mut caches = vec![KvCache::new(); self.blocks.len()];
            let mut current = Tensor::from_vec(frames, &[n, 1, ROBOT_DIM], &self.device)?;
            for step in 0..STEPS - 1 {
                let mut h = self
                    .input
                    .forward(&current)?
                    .add(&self.position.get().narrow(0, step, 1)?)?;
                for (b, cache) in self.blocks.iter().zip(caches.iter_mut()) {
                    h = b.forward_cached(&h, cache)?;
                }
                current = current.add(&self.head.forward(&self.final_norm.forward(&h)?)?)?;
                for (i, f) in current.to_vec()?.chunks(ROBOT_DIM).enumerate() {
                    out[i].extend_from_slice(f);
                }
            }
            out.into_iter()
                .zip(initial)
                .map(|(v, init)| {
                    let mut traj =
                        self.stats
                            .denormalize(&Trajectory::new(Embodiment::Robot, init.dt, v)?)?;
                    clamp_joints(&mut traj);
                    Ok(traj)
                })
                .collect()
        })
    }
}

/// Clamps the joint channels into the Panda's joint limits (a policy's output is
/// executed as a command, and the controller would refuse anything outside them).
pub fn clamp_joints(traj: &mut Trajectory) {
    use crate::sim::limits::{Q_MAX, Q_MIN};
    for f in traj.values.chunks_mut(ROBOT_DIM) {
        for j in 0..7 {
            // Inset by 1e-4 rad so the f32 value is inside the f64 limit after rounding.
            f[j] = f[j].clamp((Q_MIN[j] + 1e-4) as f32, (Q_MAX[j] - 1e-4) as f32);
        }
        f[7] = f[7].clamp(0.0, 1.0);
    }
}

/// Behaviour cloning of a [`RobotPolicy`] on robot trajectories: next-frame MSE in
/// normalised units, batches drawn from (seed, step).
pub struct BcTask {
    /// The policy being trained.
    pub policy: RobotPolicy,
    data: Vec<f32>,
    len: usize,
    batch: usize,
    seed: u64,
}

impl BcTask {
    /// A task on `robot` (the policy's statistics should be `robot`'s).
    pub fn new(policy: RobotPolicy, robot: &Dataset, batch: usize, seed: u64) -> Result<Self> {
        if robot.embodiment() != Embodiment::Robot || robot.is_empty() || batch == 0 {
            return Err(Error::invalid(
                "BcTask",
                "needs a non-empty robot dataset and batch > 0",
            ));
        }
        let idx: Vec<usize> = (0..robot.len()).collect();
        let data = robot.normalized_batch(&idx, &policy.stats)?;
        Ok(Self {
            policy,
            data,
            len: robot.len(),
            batch,
            seed,
        })
    }

    fn loss_of(&self, indices: &[usize]) -> Result<Tensor> {
        let width = STEPS * ROBOT_DIM;
        let span = (STEPS - 1) * ROBOT_DIM;
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for &i in indices {
            let item = &self.data[i * width..(i + 1) * width];
            x.extend_from_slice(&item[..span]);
            y.extend_from_slice(&item[ROBOT_DIM..]);
        }
        let shape = [indices.len(), STEPS - 1, ROBOT_DIM];
        let x = Tensor::from_vec(x, &shape, &self.policy.device)?;
        let y = Tensor::from_vec(y, &shape, &self.policy.device)?;
        self.policy.forward(&x)?.mse_loss(&y)
    }
}

impl TrainTask for BcTask {
    fn params(&self) -> Vec<Param> {
        self.policy.params()
    }
    fn term_names(&self) -> Vec<String> {
        Vec::new()
    }
    fn train_loss(&mut self, step: usize) -> Result<LossTerms> {
        let mut rng = Rng::for_item(self.seed, step as u64);
        let idx: Vec<usize> = (0..self.batch).map(|_| rng.below(self.len)).collect();
        Ok(LossTerms {
            total: self.loss_of(&idx)?,
            terms: Vec::new(),
        })
    }
    fn validate(&mut self) -> Result<Vec<f32>> {
        let idx: Vec<usize> = (0..self.len.min(32)).collect();
        Ok(vec![no_grad(|| self.loss_of(&idx))?.item()?])
    }
    fn save_extra(&self, _ck: &mut Checkpoint) -> Result<()> {
        Ok(())
    }
    fn device(&self) -> &Device {
        &self.policy.device
    }
}

/// Trains a behaviour-cloning policy on `robot` with the shared trainer (checkpoints and
/// curves in `out_dir`); returns the policy and the training wall time, s.
pub fn train_bc(
    robot: &Dataset,
    config: &PolicyConfig,
    seed: u64,
    out_dir: &std::path::Path,
    device: &Device,
) -> Result<(RobotPolicy, f64)> {
    let policy = RobotPolicy::new(config, robot.stats().clone(), seed, device)?;
    let mut task = BcTask::new(policy, robot, config.batch, seed)?;
    let mut opt = crate::nn::Adam::new(crate::nn::AdamConfig::adam(config.lr))?;
    let report = crate::train::train(
        &mut task,
        &mut opt,
        &crate::train::TrainConfig {
            steps: config.steps,
            schedule: crate::train::LrSchedule::Constant(config.lr),
            clip_norm: Some(1.0),
            log_every: 10,
            val_every: config.steps.max(1),
            out_dir: out_dir.to_path_buf(),
            resume: false,
            progress: true,
        },
    )?;
    Ok((task.policy, report.seconds))
}
