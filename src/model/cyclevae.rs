//! The CycleVAE (paper, "Cycle-VAE for the bidirectional alignment of Human and Robot",
//! Algorithm 1): VAE-H and VAE-R coupled by latent maps M_HR and M_RH, trained on
//! unpaired batches with reconstruction + KL, cycle consistency and latent alignment.

use super::decoder::DecoderKind;
use super::losses::{covariance_eigenvector_matching, kl_to_standard_normal, mean_matching};
use super::motion::{derivative_error, limit_excess, MotionScales};
use super::vae::{Posterior, Vae};
use crate::checkpoint::Checkpoint;
use crate::data::normalize::NormStats;
use crate::data::{Embodiment, Trajectory, HUMAN_DIM, ROBOT_DIM, STEPS};
use crate::error::{Error, Result};
use crate::limits;
use crate::nn::{Activation, Mlp, Param};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Architecture and loss weights of a CycleVAE.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleVaeConfig {
    /// Frames per trajectory.
    pub steps: usize,
    /// Hidden widths of each encoder (decoders use them reversed).
    pub hidden: Vec<usize>,
    /// Latent size of both VAEs.
    pub latent: usize,
    /// Hidden width of the latent maps M_HR and M_RH.
    pub map_hidden: usize,
    /// Weight of the KL term (KL summed over latent dims, per trajectory) against the
    /// per-element reconstruction MSE.
    ///
    /// The paper's L_VAE is the squared error summed over the trajectory plus the KL, which
    /// is per-element MSE + KL / (T * channels): 1/1536 for the robot, 1/3968 for the human.
    /// The default, 5e-4, sits between the two; 1e-2 (this crate's first default) made
    /// the KL dominate and blurred the decoded toss (robot reconstruction MSE 0.041 vs 0.033
    /// after 2000 steps at the default scale).
    pub kl_weight: f32,
    /// Steps over which the KL weight ramps linearly from 0 (0 = no warm-up).
    pub kl_warmup: usize,
    /// lambda_1: weight of the cycle-consistency loss.
    pub lambda_cycle: f32,
    /// lambda_2: weight of the alignment losses (L_mean + L_cov).
    ///
    /// Default 1e-2, not the paper's 1: the paper weighs alignment against squared errors
    /// summed over the trajectory, this crate against per-element means (1536 robot and
    /// 3968 human elements smaller). Measured: at weight 1 the alignment dominates and the
    /// VAEs stop reconstructing sharply (paper scale, 2000 steps: robot reconstruction MSE
    /// 0.093 with it, 0.003 without; executed human -> robot success at the default scale
    /// 0/40 at weight 1, 11/40 at 1e-2).
    pub lambda_align: f32,
    /// Weight of L_cov inside the alignment term (1 = the paper; 0 ablates it).
    pub cov_weight: f32,
    /// Number of covariance eigenvectors matched by L_cov.
    pub top_k: usize,
    /// Route the cycle through the latent maps (true), or use the paper's literal
    /// D_H(E_R(D_R(E_H(s)))) with the maps as identity (false).
    pub cycle_through_maps: bool,
    /// Decoder of both VAEs (flat MLP by default; configs saved before this field existed
    /// read as flat).
    #[serde(default)]
    pub decoder: DecoderKind,
    /// Weight of the robot reconstruction's and cycle's derivative error (velocity,
    /// acceleration and jerk of the joints, in units of their limits: see
    /// [`super::motion`]); 0 = angles only (the paper, and configs saved before this
    /// field existed).
    #[serde(default)]
    pub motion_weight: f32,
    /// Weight of the excess of every decoded robot trajectory's joint velocity,
    /// acceleration and jerk over [`FEASIBLE_FRACTION`] of their limits; 0 = off.
    #[serde(default)]
    pub feasibility_weight: f32,
}

/// Fraction of each limit above which [`CycleVaeConfig::feasibility_weight`] penalises
/// decoded motion: the expert's own margin (it uses at most 0.95 of velocity and
/// acceleration).
pub const FEASIBLE_FRACTION: f32 = 0.95;

impl CycleVaeConfig {
    /// Checks that the sizes are positive, `top_k` fits the latent and every loss weight
    /// is finite and non-negative (a negative weight would reward the loss it weighs).
    pub fn validate(&self) -> Result<()> {
        if self.top_k == 0 || self.top_k > self.latent {
            return Err(Error::invalid(
                "CycleVaeConfig",
                format!("top_k {} must be in 1..={}", self.top_k, self.latent),
            ));
        }
        let sizes = [
            ("steps", self.steps),
            ("latent", self.latent),
            ("map_hidden", self.map_hidden),
        ];
        for (name, v) in sizes {
            if v == 0 {
                return Err(Error::invalid("CycleVaeConfig", format!("{name} is 0")));
            }
        }
        if let Some(w) = self.hidden.iter().find(|&&w| w == 0) {
            return Err(Error::invalid(
                "CycleVaeConfig",
                format!("hidden width {w} is not positive"),
            ));
        }
        self.validate_sizes()?;
        let weights = [
            ("kl_weight", self.kl_weight),
            ("lambda_cycle", self.lambda_cycle),
            ("lambda_align", self.lambda_align),
            ("cov_weight", self.cov_weight),
            ("motion_weight", self.motion_weight),
            ("feasibility_weight", self.feasibility_weight),
        ];
        for (name, w) in weights {
            if !(w.is_finite() && w >= 0.0) {
                return Err(Error::invalid(
                    "CycleVaeConfig",
                    format!("{name} = {w}; a loss weight must be finite and non-negative"),
                ));
            }
        }
        Ok(())
    }
}

impl Default for CycleVaeConfig {
    fn default() -> Self {
        Self {
            steps: STEPS,
            hidden: vec![1024, 512],
            latent: 32,
            map_hidden: 128,
            kl_weight: 5e-4,
            kl_warmup: 0,
            lambda_cycle: 1.0,
            lambda_align: 1e-2,
            cov_weight: 1.0,
            top_k: 8,
            cycle_through_maps: true,
            decoder: DecoderKind::Flat,
            motion_weight: 0.0,
            feasibility_weight: 0.0,
        }
    }
}

/// How latents are drawn when computing the loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LossMode {
    /// z = mu + sigma * eps with eps from the Philox stream `(seed, offset)`.
    Sampled {
        /// Stream key.
        seed: u64,
        /// Stream offset (e.g. the step times the batch's latent count).
        offset: u64,
    },
    /// z = mu: no sampling, so terms can be checked against an independent implementation.
    Deterministic,
}

/// Every term of the CycleVAE loss for one batch (scalars).
#[derive(Clone, Debug)]
pub struct CycleVaeTerms {
    /// Human reconstruction MSE (per element).
    pub recon_h: Tensor,
    /// Human KL to N(0, I) (per trajectory).
    pub kl_h: Tensor,
    /// Robot reconstruction MSE.
    pub recon_r: Tensor,
    /// Robot KL.
    pub kl_r: Tensor,
    /// Human -> robot -> human cycle MSE.
    pub cycle_h: Tensor,
    /// Robot -> human -> robot cycle MSE.
    pub cycle_r: Tensor,
    /// L_mean between M_HR(mu_H) and mu_R.
    pub mean: Tensor,
    /// L_cov between M_HR(mu_H) and mu_R.
    pub cov: Tensor,
    /// Derivative error of the robot reconstruction and cycle (see [`super::motion`]).
    pub motion_r: Tensor,
    /// Excess over the limits of every decoded robot trajectory's motion.
    pub excess_r: Tensor,
    /// L = L_VAE-H + L_VAE-R + lambda1 L_cycle + lambda2 (L_mean + L_cov)
    /// + motion_weight * motion_r + feasibility_weight * excess_r.
    pub total: Tensor,
}

impl CycleVaeTerms {
    /// Names of the terms in [`CycleVaeTerms::parts`] order.
    pub const NAMES: [&'static str; 10] = [
        "recon_h", "kl_h", "recon_r", "kl_r", "cycle_h", "cycle_r", "mean", "cov", "motion_r",
        "excess_r",
    ];

    /// The terms other than the total, in [`CycleVaeTerms::NAMES`] order.
    pub fn parts(&self) -> Vec<Tensor> {
        vec![
            self.recon_h.clone(),
            self.kl_h.clone(),
            self.recon_r.clone(),
            self.kl_r.clone(),
            self.cycle_h.clone(),
            self.cycle_r.clone(),
            self.mean.clone(),
            self.cov.clone(),
            self.motion_r.clone(),
            self.excess_r.clone(),
        ]
    }
}

/// The two VAEs, the latent maps and the normalisation of each embodiment's data.
#[derive(Clone, Debug)]
pub struct CycleVae {
    /// Architecture and loss weights.
    pub config: CycleVaeConfig,
    /// VAE-H over flattened human trajectories.
    pub human: Vae,
    /// VAE-R over flattened robot trajectories.
    pub robot: Vae,
    /// M_HR: human latent -> robot latent.
    pub map_hr: Mlp,
    /// M_RH: robot latent -> human latent.
    pub map_rh: Mlp,
    /// Per-channel statistics the human inputs are normalised with.
    pub human_stats: NormStats,
    /// Per-channel statistics the robot inputs are normalised with.
    pub robot_stats: NormStats,
    /// Normalised joint differences -> fractions of the Panda's limits.
    pub motion_scales: MotionScales,
    device: Device,
}

impl CycleVaeConfig {
    /// Bounds every size (see [`crate::limits`]) before anything is allocated from them:
    /// a checkpoint's config is read from a file, so a width of 4e9 must be an error,
    /// not a 63 TB allocation.
    fn validate_sizes(&self) -> Result<()> {
        let what = "CycleVaeConfig";
        limits::at_most(
            &format!("{what} steps"),
            self.steps,
            limits::MAX_FRAMES,
            "MAX_FRAMES",
        )?;
        limits::at_most(
            &format!("{what} hidden layers"),
            self.hidden.len(),
            limits::MAX_LAYERS,
            "MAX_LAYERS",
        )?;
        let widths = self.hidden.iter().chain([&self.latent, &self.map_hidden]);
        for &w in widths {
            limits::at_most(
                &format!("{what} width"),
                w,
                limits::MAX_LAYER_WIDTH,
                "MAX_LAYER_WIDTH",
            )?;
        }
        // The human VAE is the larger one (31 channels against 12); encoder and flat
        // decoder mirror each other, and there are two VAEs.
        let mut enc = vec![self.steps.checked_mul(HUMAN_DIM)];
        enc.extend(self.hidden.iter().map(|&w| Some(w)));
        enc.push(self.latent.checked_mul(2));
        let enc: Option<Vec<usize>> = enc.into_iter().collect();
        let mut count = enc
            .as_deref()
            .and_then(limits::dense_parameters)
            .and_then(|n| n.checked_mul(4));
        if let DecoderKind::Temporal(t) = &self.decoder {
            limits::at_most(
                &format!("{what} temporal kernel"),
                t.kernel,
                limits::MAX_FRAMES,
                "MAX_FRAMES",
            )?;
            limits::at_most(
                &format!("{what} temporal levels"),
                t.widths.len(),
                17,
                "17 (frame doublings)",
            )?;
            limits::at_most(
                &format!("{what} temporal base_frames"),
                t.base_frames,
                limits::MAX_FRAMES,
                "MAX_FRAMES",
            )?;
            for &w in &t.widths {
                limits::at_most(
                    &format!("{what} temporal width"),
                    w,
                    limits::MAX_LAYER_WIDTH,
                    "MAX_LAYER_WIDTH",
                )?;
            }
            let convs = t.widths.windows(2).try_fold(0usize, |sum, w| {
                w[0].checked_mul(w[1])?
                    .checked_mul(t.kernel)?
                    .checked_add(sum)
            });
            count = count
                .zip(convs)
                .and_then(|(a, b)| a.checked_add(b.checked_mul(2)?));
        }
        limits::parameter_budget(what, count)
    }
}

impl CycleVae {
    /// A freshly initialised model (seeded) for data normalised with the given statistics.
    pub fn new(
        config: CycleVaeConfig,
        human_stats: NormStats,
        robot_stats: NormStats,
        seed: u64,
        device: &Device,
    ) -> Result<CycleVae> {
        if human_stats.embodiment != Embodiment::Human
            || robot_stats.embodiment != Embodiment::Robot
        {
            return Err(Error::invalid(
                "CycleVae::new",
                format!(
                    "statistics must be (human, robot), got ({}, {}): was a dataset of one embodiment given as the other's?",
                    human_stats.embodiment.name(),
                    robot_stats.embodiment.name()
                ),
            ));
        }
        config.validate()?;
        let mut rng = Rng::new(seed);
        let (t, l) = (config.steps, config.latent);
        let (hidden, decoder) = (&config.hidden, &config.decoder);
        let human = Vae::new("vae_h", t, HUMAN_DIM, hidden, l, decoder, &mut rng, device)?;
        let robot = Vae::new("vae_r", t, ROBOT_DIM, hidden, l, decoder, &mut rng, device)?;
        let map_hr = Mlp::new(
            "map_hr",
            &[l, config.map_hidden, l],
            Activation::Gelu,
            &mut rng,
            device,
        )?;
        let map_rh = Mlp::new(
            "map_rh",
            &[l, config.map_hidden, l],
            Activation::Gelu,
            &mut rng,
            device,
        )?;
        let motion_scales = MotionScales::new(&robot_stats)?;
        Ok(CycleVae {
            config,
            human,
            robot,
            map_hr,
            map_rh,
            human_stats,
            robot_stats,
            motion_scales,
            device: device.clone(),
        })
    }

    /// The device holding the weights.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// All trainable parameters.
    pub fn params(&self) -> Vec<Param> {
        let mut p = self.human.params();
        p.extend(self.robot.params());
        p.extend(self.map_hr.params());
        p.extend(self.map_rh.params());
        p
    }

    fn sample(&self, post: &Posterior, mode: LossMode, stream: u64) -> Result<Tensor> {
        match mode {
            LossMode::Deterministic => Ok(post.mu.clone()),
            // Distinct Philox streams (the offset selects a stream) for the two embodiments.
            LossMode::Sampled { seed, offset } => {
                Tensor::reparameterize(&post.mu, &post.logvar, seed, offset + stream)
            }
        }
    }

    /// Human latent -> robot latent (M_HR, or identity in the paper's literal cycle).
    fn to_robot_latent(&self, z: &Tensor, use_map: bool) -> Result<Tensor> {
        if use_map {
            self.map_hr.forward(z)
        } else {
            Ok(z.clone())
        }
    }

    fn to_human_latent(&self, z: &Tensor, use_map: bool) -> Result<Tensor> {
        if use_map {
            self.map_rh.forward(z)
        } else {
            Ok(z.clone())
        }
    }

    /// Every loss term for a batch of normalised, flattened human `[bh, T*31]` and robot
    /// `[br, T*12]` trajectories (unpaired), with the KL weight `kl_weight` (warm-up aware
    /// callers pass the ramped value).
    pub fn loss_terms(
        &self,
        human: &Tensor,
        robot: &Tensor,
        mode: LossMode,
        kl_weight: f32,
    ) -> Result<CycleVaeTerms> {
        let cfg = &self.config;
        let post_h = self.human.encode(human)?;
        let post_r = self.robot.encode(robot)?;
        let (bh, br) = (human.dim(0)?, robot.dim(0)?);
        let z_h = self.sample(&post_h, mode, 0)?;
        let z_r = self.sample(&post_r, mode, (bh * cfg.latent) as u64)?;
        let kl_h = kl_to_standard_normal(&post_h.mu, &post_h.logvar)?;
        let kl_r = kl_to_standard_normal(&post_r.mu, &post_r.logvar)?;

        // Each decoder's first two uses, its own VAE's reconstruction and the first half
        // of the other side's cycle, are independent: one decode of the stacked latents
        // reads (and packs) each weight once for both, where two decodes would read it
        // twice and sum two weight gradients.
        let maps = cfg.cycle_through_maps;
        let to_r = self.to_robot_latent(&z_h, maps)?;
        let to_h = self.to_human_latent(&z_r, maps)?;
        let decoded_h = self.human.decode(&Tensor::cat(&[&z_h, &to_h], 0)?)?;
        let decoded_r = self.robot.decode(&Tensor::cat(&[&z_r, &to_r], 0)?)?;
        let recon_h = decoded_h.narrow(0, 0, bh)?.mse_loss(human)?;
        let recon_r = decoded_r.narrow(0, 0, br)?.mse_loss(robot)?;
        let human_from_r = decoded_h.narrow(0, bh, br)?;
        let robot_from_h = decoded_r.narrow(0, br, bh)?;

        // Cycles: the second encoding uses its mean (the sampled noise is in the first).
        let back_h = self
            .human
            .decode(&self.to_human_latent(&self.robot.encode(&robot_from_h)?.mu, maps)?)?;
        let cycle_h = back_h.mse_loss(human)?;
        let back_r = self
            .robot
            .decode(&self.to_robot_latent(&self.human.encode(&human_from_r)?.mu, maps)?)?;
        let cycle_r = back_r.mse_loss(robot)?;

        // Alignment of M_HR(mu_H) with mu_R.
        let mapped_h = self.map_hr.forward(&post_h.mu)?;
        let mean = mean_matching(&mapped_h, &post_r.mu)?;
        let cov = if cfg.cov_weight != 0.0 && cfg.lambda_align != 0.0 {
            covariance_eigenvector_matching(&mapped_h, &post_r.mu, cfg.top_k)?
        } else {
            Tensor::zeros(&[], &self.device)?
        };

        let vae = recon_h
            .add(&kl_h.mul_scalar(kl_weight)?)?
            .add(&recon_r)?
            .add(&kl_r.mul_scalar(kl_weight)?)?;
        let cycle = cycle_h.add(&cycle_r)?.mul_scalar(cfg.lambda_cycle)?;
        let align = mean
            .add(&cov.mul_scalar(cfg.cov_weight)?)?
            .mul_scalar(cfg.lambda_align)?;
        let zero = || Tensor::zeros(&[], &self.device);
        let scales = &self.motion_scales;
        let motion_r = if cfg.motion_weight != 0.0 {
            derivative_error(&decoded_r.narrow(0, 0, br)?, robot, scales)?
                .add(&derivative_error(&back_r, robot, scales)?)?
        } else {
            zero()?
        };
        // Every robot trajectory this loss decodes: reconstructions and those made from
        // human latents (which have no target to match).
        let excess_r = if cfg.feasibility_weight != 0.0 {
            limit_excess(&decoded_r, scales, FEASIBLE_FRACTION)?
        } else {
            zero()?
        };
        let motion = motion_r
            .mul_scalar(cfg.motion_weight)?
            .add(&excess_r.mul_scalar(cfg.feasibility_weight)?)?;
        let total = vae.add(&cycle)?.add(&align)?.add(&motion)?;
        Ok(CycleVaeTerms {
            recon_h,
            kl_h,
            recon_r,
            kl_r,
            cycle_h,
            cycle_r,
            mean,
            cov,
            motion_r,
            excess_r,
            total,
        })
    }

    /// The KL weight at training step `step` (linear warm-up when configured).
    pub fn kl_weight_at(&self, step: usize) -> f32 {
        let w = self.config.kl_weight;
        if self.config.kl_warmup == 0 {
            w
        } else {
            w * ((step + 1) as f32 / self.config.kl_warmup as f32).min(1.0)
        }
    }

    fn flatten(
        &self,
        trajectories: &[Trajectory],
        embodiment: Embodiment,
        stats: &NormStats,
    ) -> Result<Tensor> {
        let steps = self.config.steps;
        let width = steps * embodiment.dim();
        let mut values = Vec::with_capacity(trajectories.len() * width);
        for (i, t) in trajectories.iter().enumerate() {
            if t.embodiment != embodiment || t.steps() != steps {
                return Err(Error::invalid(
                    format!("{} trajectory {i}", embodiment.name()),
                    format!(
                        "expected {steps} {} frames, got {} {} frames",
                        embodiment.name(),
                        t.steps(),
                        t.embodiment.name()
                    ),
                ));
            }
            values.extend_from_slice(&stats.normalize(t)?.values);
        }
        Tensor::from_vec(values, &[trajectories.len(), width], &self.device)
    }

    fn unflatten(
        &self,
        batch: &Tensor,
        embodiment: Embodiment,
        stats: &NormStats,
        dt: f64,
    ) -> Result<Vec<Trajectory>> {
        let values = batch.to_vec()?;
        let width = self.config.steps * embodiment.dim();
        values
            .chunks(width)
            .map(|chunk| stats.denormalize(&Trajectory::new(embodiment, dt, chunk.to_vec())?))
            .collect()
    }

    /// Encodes human demonstrations (mean), maps them with M_HR and decodes robot
    /// trajectories, de-normalised (the paper's inference, Algorithm 1).
    pub fn human_to_robot(&self, demos: &[Trajectory]) -> Result<Vec<Trajectory>> {
        crate::tensor::no_grad(|| {
            let x = self.flatten(demos, Embodiment::Human, &self.human_stats)?;
            let z = self.map_hr.forward(&self.human.encode(&x)?.mu)?;
            let dt = demos
                .first()
                .map(|d| d.dt)
                .unwrap_or(crate::data::channels::DT);
            self.unflatten(
                &self.robot.decode(&z)?,
                Embodiment::Robot,
                &self.robot_stats,
                dt,
            )
        })
    }

    /// Encodes robot trajectories (mean), maps them with M_RH and decodes human ones.
    pub fn robot_to_human(&self, trajectories: &[Trajectory]) -> Result<Vec<Trajectory>> {
        crate::tensor::no_grad(|| {
            let x = self.flatten(trajectories, Embodiment::Robot, &self.robot_stats)?;
            let z = self.map_rh.forward(&self.robot.encode(&x)?.mu)?;
            let dt = trajectories
                .first()
                .map(|d| d.dt)
                .unwrap_or(crate::data::channels::DT);
            self.unflatten(
                &self.human.decode(&z)?,
                Embodiment::Human,
                &self.human_stats,
                dt,
            )
        })
    }

    /// Each trajectory through its own VAE (encode mean, decode, de-normalise): how well
    /// a VAE alone reproduces its embodiment, separate from the cross-embodiment maps.
    /// All trajectories must share one embodiment.
    pub fn reconstruct(&self, trajectories: &[Trajectory]) -> Result<Vec<Trajectory>> {
        let Some(first) = trajectories.first() else {
            return Ok(Vec::new());
        };
        let embodiment = first.embodiment;
        let (vae, stats) = match embodiment {
            Embodiment::Human => (&self.human, &self.human_stats),
            Embodiment::Robot => (&self.robot, &self.robot_stats),
        };
        crate::tensor::no_grad(|| {
            let x = self.flatten(trajectories, embodiment, stats)?;
            let z = vae.encode(&x)?.mu;
            self.unflatten(&vae.decode(&z)?, embodiment, stats, first.dt)
        })
    }

    /// Latent means: `M_HR(mu_H)` of human demos (`mapped = true`) or `mu_H` itself, as
    /// `[n, latent]` host rows.
    pub fn human_latents(&self, demos: &[Trajectory], mapped: bool) -> Result<Vec<Vec<f32>>> {
        crate::tensor::no_grad(|| {
            let mu = self
                .human
                .encode(&self.flatten(demos, Embodiment::Human, &self.human_stats)?)?
                .mu;
            let z = if mapped {
                self.map_hr.forward(&mu)?
            } else {
                mu
            };
            Ok(z.to_vec()?
                .chunks(self.config.latent)
                .map(<[f32]>::to_vec)
                .collect())
        })
    }

    /// Latent means `mu_R` of robot trajectories as `[n, latent]` host rows.
    pub fn robot_latents(&self, trajectories: &[Trajectory]) -> Result<Vec<Vec<f32>>> {
        crate::tensor::no_grad(|| {
            let mu = self
                .robot
                .encode(&self.flatten(trajectories, Embodiment::Robot, &self.robot_stats)?)?
                .mu;
            Ok(mu
                .to_vec()?
                .chunks(self.config.latent)
                .map(<[f32]>::to_vec)
                .collect())
        })
    }

    /// Writes the weights, config and normalisation into `ck`.
    pub fn save_into(&self, ck: &mut Checkpoint) -> Result<()> {
        ck.put_params(&self.params())?;
        ck.put_config("cyclevae.config", &self.config)?;
        ck.put_norm_stats("norm.human", &self.human_stats, true)?;
        ck.put_norm_stats("norm.robot", &self.robot_stats, true)?;
        Ok(())
    }

    /// Rebuilds a model from a checkpoint written by [`CycleVae::save_into`].
    pub fn from_checkpoint(ck: &Checkpoint, device: &Device) -> Result<CycleVae> {
        let config: CycleVaeConfig = ck.config("cyclevae.config", "CycleVAE")?;
        let model = CycleVae::new(
            config,
            ck.norm_stats("norm.human", Embodiment::Human)?,
            ck.norm_stats("norm.robot", Embodiment::Robot)?,
            0,
            device,
        )?;
        ck.load_params(&model.params(), device)?;
        Ok(model)
    }

    /// Loads a model from a checkpoint file, or from the checkpoint in a training folder
    /// (its `checkpoint.safetensors`).
    pub fn load(path: &Path, device: &Device) -> Result<CycleVae> {
        Checkpoint::load_model(path, |ck| CycleVae::from_checkpoint(ck, device))
    }
}

impl super::synthesis::EmbodimentMap for CycleVae {
    fn robot_to_human(&self, trajectories: &[Trajectory]) -> Result<Vec<Trajectory>> {
        CycleVae::robot_to_human(self, trajectories)
    }

    fn human_to_robot(&self, demos: &[Trajectory]) -> Result<Vec<Trajectory>> {
        CycleVae::human_to_robot(self, demos)
    }
}
