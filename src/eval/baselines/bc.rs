//! Imitation learning: a causal transformer policy trained by behaviour cloning on the
//! robot dataset, conditioned on the initial state (the first frame) and rolled out
//! autoregressively (next frame = current frame + predicted change, as the behavior
//! transformer does for human frames). Reuses the transformer blocks of `nn`.
//!
//! The same policy with a conditioning input (an embedding added to every frame's token)
//! is the Decision Transformer's sequence model (see `decision.rs`), so both share the
//! architecture, the training task and the rollout.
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
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// A causal transformer over normalised robot frames predicting the next frame,
/// optionally conditioned on a per-trajectory vector embedded into every frame's token.
#[derive(Clone, Debug)]
pub struct RobotPolicy {
    /// Normalisation of the robot frames (the training set's).
    pub stats: NormStats,
    /// Sizes the policy was built with.
    pub config: PolicyConfig,
    prefix: String,
    input: Linear,
    position: Param,
    blocks: Vec<TransformerBlock>,
    final_norm: LayerNorm,
    head: Linear,
    condition: Option<Linear>,
    device: Device,
}

impl RobotPolicy {
    /// A freshly initialised (unconditioned) behaviour-cloning policy.
    pub fn new(
        config: &PolicyConfig,
        stats: NormStats,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        Self::conditioned("bc", config, stats, 0, seed, device)
    }

    /// A freshly initialised policy whose parameters are named `prefix.*`, conditioned on
    /// `condition_dim` values per trajectory (0: none).
    pub fn conditioned(
        prefix: &str,
        config: &PolicyConfig,
        stats: NormStats,
        condition_dim: usize,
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
                    &format!("{prefix}.block{i}"),
                    d,
                    config.heads,
                    config.mlp_width,
                    &mut rng,
                    device,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        // Drawn in this order so an unconditioned policy initialises as it always did.
        let input = Linear::new(&format!("{prefix}.input"), ROBOT_DIM, d, &mut rng, device)?;
        let position = Param::new(
            format!("{prefix}.position"),
            normal(&[STEPS, d], 0.02, &mut rng, device)?,
        );
        let final_norm = LayerNorm::new(&format!("{prefix}.final_norm"), d, device)?;
        let head = Linear::new(&format!("{prefix}.head"), d, ROBOT_DIM, &mut rng, device)?;
        let condition = if condition_dim > 0 {
            Some(Linear::new(
                &format!("{prefix}.condition"),
                condition_dim,
                d,
                &mut rng,
                device,
            )?)
        } else {
            None
        };
        Ok(Self {
            stats,
            config: *config,
            prefix: prefix.to_string(),
            input,
            position,
            blocks,
            final_norm,
            head,
            condition,
            device: device.clone(),
        })
    }

    /// Values per trajectory the policy is conditioned on (0: unconditioned).
    pub fn condition_dim(&self) -> usize {
        self.condition.as_ref().map_or(0, Linear::inputs)
    }

    /// The device holding the weights.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Writes the weights, sizes, conditioning and normalisation into `ck`.
    pub fn save_into(&self, ck: &mut Checkpoint) -> Result<()> {
        ck.put_params(&self.params())?;
        ck.put_config("policy.config", &self.config)?;
        ck.set_meta("policy.prefix", self.prefix.clone());
        ck.set_meta("policy.condition_dim", self.condition_dim().to_string());
        ck.put_norm_stats("policy.norm", &self.stats, false)?;
        Ok(())
    }

    /// Rebuilds a policy from a checkpoint written by [`RobotPolicy::save_into`].
    pub fn from_checkpoint(ck: &Checkpoint, device: &Device) -> Result<Self> {
        let meta = |key: &str| {
            ck.meta(key).ok_or_else(|| {
                Error::invalid("checkpoint", format!("no {key}: not a policy checkpoint"))
            })
        };
        let config: PolicyConfig = ck.config("policy.config", "policy")?;
        let condition_dim: usize = meta("policy.condition_dim")?
            .parse()
            .map_err(|_| Error::invalid("checkpoint", "policy.condition_dim is not a count"))?;
        let stats = ck.norm_stats("policy.norm", Embodiment::Robot)?;
        let policy = Self::conditioned(
            meta("policy.prefix")?,
            &config,
            stats,
            condition_dim,
            0,
            device,
        )?;
        ck.load_params(&policy.params(), device)?;
        Ok(policy)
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
        if let Some(c) = &self.condition {
            p.extend(c.params());
        }
        p
    }

    /// Next-frame prediction after every frame of normalised `x` `[batch, t, 12]`
    /// (an unconditioned policy).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_conditioned(x, None)
    }

    /// The token of every frame of `x` `[batch, t, 12]` at positions `start..start + t`:
    /// frame embedding + position embedding (+ the condition's embedding, `condition`
    /// `[batch, 1, condition_dim]`, broadcast over the frames).
    fn tokens(&self, x: &Tensor, start: usize, condition: Option<&Tensor>) -> Result<Tensor> {
        let t = x.shape()[1];
        let h = self
            .input
            .forward(x)?
            .add(&self.position.get().narrow(0, start, t)?)?;
        match (&self.condition, condition) {
            (None, None) => Ok(h),
            // [batch, 1, d] broadcast over the frames.
            (Some(embed), Some(c)) => h.add(&embed.forward(c)?),
            (Some(_), None) => Err(Error::invalid(
                "RobotPolicy",
                format!(
                    "the policy is conditioned on {} values per trajectory; none given",
                    self.condition_dim()
                ),
            )),
            (None, Some(_)) => Err(Error::invalid(
                "RobotPolicy",
                "a condition was given to an unconditioned policy",
            )),
        }
    }

    /// Next-frame prediction after every frame of normalised `x` `[batch, t, 12]`, with
    /// the per-trajectory `condition` `[batch, 1, condition_dim]` for a conditioned policy.
    pub fn forward_conditioned(&self, x: &Tensor, condition: Option<&Tensor>) -> Result<Tensor> {
        let mut h = self.tokens(x, 0, condition)?;
        for b in &self.blocks {
            h = b.forward(&h)?;
        }
        x.add(&self.head.forward(&self.final_norm.forward(&h)?)?)
    }

    /// Rolls out 128-frame trajectories from the first frames of `initial` (robot
    /// trajectories; only frame 0 is read), with a key/value cache.
    pub fn rollout(&self, initial: &[Trajectory]) -> Result<Vec<Trajectory>> {
        self.rollout_conditioned(initial, &[])
    }

    /// [`RobotPolicy::rollout`] for a conditioned policy: `condition` holds
    /// `condition_dim` values per initial state (empty for an unconditioned policy), held
    /// fixed over the whole rollout.
    pub fn rollout_conditioned(
        &self,
        initial: &[Trajectory],
        condition: &[f32],
    ) -> Result<Vec<Trajectory>> {
        let n = initial.len();
        if n == 0 {
            return Err(Error::invalid("RobotPolicy::rollout", "no initial states"));
        }
        let cd = self.condition_dim();
        if condition.len() != n * cd {
            return Err(Error::invalid(
                "RobotPolicy::rollout",
                format!(
                    "{} condition values for {n} initial states of {cd} values each",
                    condition.len()
                ),
            ));
        }
        if !condition.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite("RobotPolicy::rollout condition".into()));
        }
        no_grad(|| {
            let condition = if cd > 0 {
                Some(Tensor::from_vec(
                    condition.to_vec(),
                    &[n, 1, cd],
                    &self.device,
                )?)
            } else {
                None
            };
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
            let mut caches = vec![KvCache::with_capacity(STEPS - 1); self.blocks.len()];
            let mut current = Tensor::from_vec(frames, &[n, 1, ROBOT_DIM], &self.device)?;
            for step in 0..STEPS - 1 {
                let mut h = self.tokens(&current, step, condition.as_ref())?;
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
/// normalised units, batches drawn from (seed, step). A conditioned policy gets each
/// trajectory's condition vector with it.
pub struct BcTask {
    /// The policy being trained.
    pub policy: RobotPolicy,
    data: Vec<f32>,
    conditions: Vec<f32>,
    meta: Vec<(String, String)>,
    len: usize,
    batch: usize,
    seed: u64,
}

impl BcTask {
    /// A task on `robot` (the policy's statistics should be `robot`'s).
    pub fn new(policy: RobotPolicy, robot: &Dataset, batch: usize, seed: u64) -> Result<Self> {
        Self::conditioned(policy, robot, Vec::new(), batch, seed)
    }

    /// A task for a conditioned policy: `conditions` holds the policy's `condition_dim`
    /// values for each trajectory of `robot`, in order.
    pub fn conditioned(
        policy: RobotPolicy,
        robot: &Dataset,
        conditions: Vec<f32>,
        batch: usize,
        seed: u64,
    ) -> Result<Self> {
        if robot.embodiment() != Embodiment::Robot || robot.is_empty() || batch == 0 {
            return Err(Error::invalid(
                "BcTask",
                "needs a non-empty robot dataset and batch > 0",
            ));
        }
        let cd = policy.condition_dim();
        if conditions.len() != robot.len() * cd {
            return Err(Error::invalid(
                "BcTask",
                format!(
                    "{} condition values for {} trajectories of {cd} values each",
                    conditions.len(),
                    robot.len()
                ),
            ));
        }
        if !conditions.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite("BcTask conditions".into()));
        }
        let idx: Vec<usize> = (0..robot.len()).collect();
        let data = robot.normalized_batch(&idx, &policy.stats)?;
        Ok(Self {
            policy,
            data,
            conditions,
            meta: Vec::new(),
            len: robot.len(),
            batch,
            seed,
        })
    }

    /// Adds a metadata entry written into every checkpoint of this task.
    pub fn with_meta(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.meta.push((key.into(), value.into()));
        self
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
        let cd = self.policy.condition_dim();
        let condition = if cd > 0 {
            let c: Vec<f32> = indices
                .iter()
                .flat_map(|&i| self.conditions[i * cd..(i + 1) * cd].iter().copied())
                .collect();
            Some(Tensor::from_vec(
                c,
                &[indices.len(), 1, cd],
                &self.policy.device,
            )?)
        } else {
            None
        };
        self.policy
            .forward_conditioned(&x, condition.as_ref())?
            .mse_loss(&y)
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
    fn save_extra(&self, ck: &mut Checkpoint) -> Result<()> {
        // The trainer has stored the parameters; this adds what rebuilding needs.
        for (k, v) in &self.meta {
            ck.set_meta(k.clone(), v.clone());
        }
        self.policy.save_into(ck)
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
    let seconds = train_policy_task(&mut task, config, out_dir, false)?;
    Ok((task.policy, seconds))
}

/// The policy of a finished [`train_bc`] run in `out_dir` (its checkpoint reached
/// `config.steps`), if there is one.
pub fn load_finished_bc(
    config: &PolicyConfig,
    out_dir: &std::path::Path,
    device: &Device,
) -> Result<Option<RobotPolicy>> {
    let ck_path = crate::train::checkpoint_path(out_dir);
    if !ck_path.exists() {
        return Ok(None);
    }
    let ck = Checkpoint::load(&ck_path)?;
    let finished =
        ck.meta("train.step").and_then(|s| s.parse::<usize>().ok()) == Some(config.steps);
    if finished {
        Ok(Some(RobotPolicy::from_checkpoint(&ck, device)?))
    } else {
        Ok(None)
    }
}

/// The optimisation every policy of this module gets (Adam at a constant learning rate,
/// gradient norm clipped to 1, one validation and checkpoint at the end), continuing from
/// the checkpoint in `out_dir` when `resume` is set; returns the wall time, s.
pub fn train_policy_task(
    task: &mut BcTask,
    config: &PolicyConfig,
    out_dir: &std::path::Path,
    resume: bool,
) -> Result<f64> {
    let mut opt = crate::nn::Adam::new(crate::nn::AdamConfig::adam(config.lr))?;
    let report = crate::train::train(
        task,
        &mut opt,
        &crate::train::TrainConfig {
            steps: config.steps,
            schedule: crate::train::LrSchedule::Constant(config.lr),
            clip_norm: Some(1.0),
            log_every: 10,
            val_every: config.steps.max(1),
            out_dir: out_dir.to_path_buf(),
            resume: if resume {
                crate::train::Resume::Exact
            } else {
                crate::train::Resume::Never
            },
            progress: true,
        },
    )?;
    Ok(report.seconds)
}
