//! The human behavior transformer: a causal decoder over normalised human frames that
//! predicts a diagonal Gaussian of the next frame, and generates new demonstrations
//! autoregressively from a prefix (the paper's "Human behavior transformer").
//!
//! Architecture: `frame (31) -> Linear -> + learned positional embedding -> N pre-norm
//! blocks (masked multi-head attention, GELU MLP) -> layer norm -> Linear -> (delta,
//! raw log-variance)`. The predicted mean is the current frame plus `delta`: the next
//! frame is predicted as a change from the current one, which is what a 20 ms step
//! mostly is, so an untrained model already predicts "stand still" rather than noise.
//!
//! Positions use a learned embedding `[context, d_model]` (GPT-2 style) rather than
//! sinusoids: every demonstration starts at frame 0 and lasts at most `context` frames,
//! so no extrapolation to unseen positions is needed, and a learned table can encode the
//! task's phase (hold, toss, flight, catch) by absolute time.

use crate::backend::decode::{
    BlockWeights, DecoderShape, DecoderWeights, FrameDraw, LinearWeights, LogVarBound, NormWeights,
    RolloutSpec,
};
use crate::backend::Storage;
use crate::checkpoint::Checkpoint;
use crate::data::channels::{Embodiment, HUMAN_DIM, STEPS};
use crate::data::normalize::NormStats;
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};
use crate::limits;
use crate::nn::init::normal;
use crate::nn::{KvCache, LayerNorm, Linear, Param, TransformerBlock};
use crate::rng::Rng;
use crate::tensor::{no_grad, row_independent, Device, Tensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Centre of the log-variance range (at a raw head output of 0), ln of a variance in
/// normalised units: std e^-2.5 = 0.08 of a channel's spread.
const LOGVAR_CENTER: f32 = -5.0;
/// Half-width of the log-variance range: `logvar = CENTER + HALF tanh(raw / HALF)` lies in
/// (-14, 4). The floor keeps the likelihood bounded on channels the tracker reports
/// almost noise-free (angles are quantised to 1e-4 rad), where an unbounded variance
/// would collapse and blow up the gradients; the slope at 0 is 1.
const LOGVAR_HALF_RANGE: f32 = 9.0;

/// Sizes of a behavior transformer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BehaviorConfig {
    /// Width of the residual stream.
    pub d_model: usize,
    /// Number of transformer blocks.
    pub layers: usize,
    /// Attention heads per block.
    pub heads: usize,
    /// Hidden width of each block's MLP.
    pub mlp_width: usize,
    /// Longest sequence of input frames (positions with an embedding).
    pub context: usize,
}

impl Default for BehaviorConfig {
    /// The defaults: d_model 128, 4 layers, 4 heads, MLP 512, context 128.
    fn default() -> Self {
        Self {
            d_model: 128,
            layers: 4,
            heads: 4,
            mlp_width: 512,
            context: STEPS,
        }
    }
}

impl BehaviorConfig {
    /// Checks that every size is positive and within [`crate::limits`] (a checkpoint's
    /// config is read from a file: it must be refused before anything is allocated) and
    /// that the heads divide the width.
    pub fn validate(&self) -> Result<()> {
        let what = "BehaviorConfig";
        if self.d_model == 0 || self.layers == 0 || self.mlp_width == 0 || self.heads == 0 {
            return Err(Error::invalid(
                what,
                format!("sizes must be positive, got {self:?}"),
            ));
        }
        if self.context < 2 {
            return Err(Error::invalid(
                what,
                format!("context must be at least 2 frames, got {}", self.context),
            ));
        }
        let bound = |name: &str, v: usize, max: usize, max_name: &str| {
            limits::at_most(&format!("{what} {name}"), v, max, max_name)
        };
        bound(
            "d_model",
            self.d_model,
            limits::MAX_LAYER_WIDTH,
            "MAX_LAYER_WIDTH",
        )?;
        bound(
            "mlp_width",
            self.mlp_width,
            limits::MAX_LAYER_WIDTH,
            "MAX_LAYER_WIDTH",
        )?;
        bound("layers", self.layers, limits::MAX_LAYERS, "MAX_LAYERS")?;
        bound("context", self.context, limits::MAX_FRAMES, "MAX_FRAMES")?;
        if !self.d_model.is_multiple_of(self.heads) {
            return Err(Error::invalid(
                what,
                format!(
                    "{} heads do not divide d_model {}",
                    self.heads, self.d_model
                ),
            ));
        }
        // Per block: Q, K, V and output projections (4 d^2) and the MLP (2 d m); plus
        // the position table (context d). Biases and norms are lower-order terms.
        let (d, m) = (self.d_model, self.mlp_width);
        let block = (4 * d * d).checked_add(2 * d * m);
        let count = block
            .and_then(|b| b.checked_mul(self.layers))
            .and_then(|n| n.checked_add(self.context.checked_mul(d)?));
        limits::parameter_budget(what, count)
    }
}

/// How the next frame is drawn from the predicted Gaussian during generation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sampling {
    /// The predicted mean (deterministic).
    Mean,
    /// `mean + temperature * std * eps`, eps standard normal (1 samples the model's own
    /// distribution; 0 equals [`Sampling::Mean`]).
    Temperature(f32),
}

/// The predicted next-frame distribution for every input position, `[batch, time, 31]`
/// each, in normalised units.
#[derive(Clone, Debug)]
pub struct NextFrame {
    /// Mean of the next frame.
    pub mean: Tensor,
    /// Log-variance of the next frame, in (-14, 4).
    pub logvar: Tensor,
}

impl NextFrame {
    /// Mean Gaussian negative log-likelihood of `target` per element (nats).
    pub fn nll(&self, target: &Tensor) -> Result<Tensor> {
        // 0.5 (ln 2 pi + logvar + (y - mu)^2 e^-logvar)
        let err2 = target.sub(&self.mean)?.square()?;
        let half_ln_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        err2.mul(&self.logvar.neg()?.exp()?)?
            .add(&self.logvar)?
            .mul_scalar(0.5)?
            .add_scalar(half_ln_2pi)?
            .mean_all()
    }

    /// Mean squared error of the mean against `target`.
    pub fn mse(&self, target: &Tensor) -> Result<Tensor> {
        self.mean.mse_loss(target)
    }

    /// Rows `start..start + len` of the time axis.
    fn narrow_time(&self, start: usize, len: usize) -> Result<NextFrame> {
        Ok(NextFrame {
            mean: self.mean.narrow(1, start, len)?,
            logvar: self.logvar.narrow(1, start, len)?,
        })
    }

    /// A draw from the distribution with standard normals `eps` of the same shape.
    fn sample(&self, sampling: Sampling, eps: &Tensor) -> Result<Tensor> {
        match sampling {
            Sampling::Mean => Ok(self.mean.clone()),
            Sampling::Temperature(t) => self
                .logvar
                .mul_scalar(0.5)?
                .exp()?
                .mul(eps)?
                .mul_scalar(t)?
                .add(&self.mean),
        }
    }
}

/// The decoder-only transformer over human frames, with the normalisation it was trained
/// with (inputs and outputs of [`generate`](Self::generate) are in channel units).
#[derive(Clone, Debug)]
pub struct BehaviorTransformer {
    config: BehaviorConfig,
    stats: NormStats,
    input: Linear,
    position: Param,
    blocks: Vec<TransformerBlock>,
    final_norm: LayerNorm,
    head: Linear,
    device: Device,
}

impl BehaviorTransformer {
    /// A freshly initialised model for human frames normalised with `stats`.
    pub fn new(
        config: BehaviorConfig,
        stats: NormStats,
        seed: u64,
        device: &Device,
    ) -> Result<BehaviorTransformer> {
        config.validate()?;
        if stats.embodiment != Embodiment::Human || stats.dim() != HUMAN_DIM {
            return Err(Error::invalid(
                "BehaviorTransformer::new",
                format!(
                    "needs {HUMAN_DIM}-channel human statistics, got {} with {} channels",
                    stats.embodiment.name(),
                    stats.dim()
                ),
            ));
        }
        let mut rng = Rng::new(seed);
        let d = config.d_model;
        let input = Linear::new("behavior.input", HUMAN_DIM, d, &mut rng, device)?;
        let position = Param::new(
            "behavior.position",
            normal(&[config.context, d], 0.02, &mut rng, device)?,
        );
        let blocks = (0..config.layers)
            .map(|i| {
                TransformerBlock::new(
                    &format!("behavior.block{i}"),
                    d,
                    config.heads,
                    config.mlp_width,
                    &mut rng,
                    device,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let final_norm = LayerNorm::new("behavior.final_norm", d, device)?;
        let head = Linear::new("behavior.head", d, 2 * HUMAN_DIM, &mut rng, device)?;
        // Start close to "the next frame is the current one, std ~0.08": a tenth of the
        // default initialisation keeps the first predicted steps small.
        head.weight.set(head.weight.get().mul_scalar(0.1)?)?;
        head.bias.set(head.bias.get().mul_scalar(0.1)?)?;
        Ok(BehaviorTransformer {
            config,
            stats,
            input,
            position,
            blocks,
            final_norm,
            head,
            device: device.clone(),
        })
    }

    /// The model's sizes.
    pub fn config(&self) -> &BehaviorConfig {
        &self.config
    }

    /// The normalisation of the training data.
    pub fn stats(&self) -> &NormStats {
        &self.stats
    }

    /// The device the weights live on.
    pub fn device(&self) -> &Device {
        &self.device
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

    /// Number of trainable values.
    pub fn parameter_count(&self) -> usize {
        self.params()
            .iter()
            .map(|p| p.shape().iter().product::<usize>())
            .sum()
    }

    fn check_frames(&self, x: &Tensor, start: usize, op: &'static str) -> Result<(usize, usize)> {
        if x.rank() != 3 || x.shape()[2] != HUMAN_DIM {
            return Err(Error::shape(
                op,
                format!("frames {:?} are not [batch, time, {HUMAN_DIM}]", x.shape()),
            ));
        }
        let t = x.shape()[1];
        if t == 0 || start + t > self.config.context {
            return Err(Error::invalid(
                op,
                format!(
                    "positions {start}..{} do not fit the context of {} frames",
                    start + t,
                    self.config.context
                ),
            ));
        }
        Ok((x.shape()[0], t))
    }

    /// Input projection plus the positional embedding of positions `start..start + t`.
    fn embed(&self, x: &Tensor, start: usize, t: usize) -> Result<Tensor> {
        self.input
            .forward(x)?
            .add(&self.position.get().narrow(0, start, t)?)
    }

    /// Final norm and head: the next-frame Gaussian given inputs `x` and features `h`.
    fn predict(&self, x: &Tensor, h: &Tensor) -> Result<NextFrame> {
        let out = self.head.forward(&self.final_norm.forward(h)?)?;
        let delta = out.narrow(2, 0, HUMAN_DIM)?;
        let raw = out.narrow(2, HUMAN_DIM, HUMAN_DIM)?;
        let logvar = raw
            .mul_scalar(1.0 / LOGVAR_HALF_RANGE)?
            .tanh()?
            .mul_scalar(LOGVAR_HALF_RANGE)?
            .add_scalar(LOGVAR_CENTER)?;
        Ok(NextFrame {
            mean: x.add(&delta)?,
            logvar,
        })
    }

    /// The next-frame distribution after every frame of normalised `x` `[batch, time, 31]`
    /// (position `i` sees frames `0..=i` only).
    pub fn forward(&self, x: &Tensor) -> Result<NextFrame> {
        let (_, t) = self.check_frames(x, 0, "BehaviorTransformer::forward")?;
        let mut h = self.embed(x, 0, t)?;
        for b in &self.blocks {
            h = b.forward(&h)?;
        }
        self.predict(x, &h)
    }

    /// Fresh (empty) key/value caches, one per block, for [`forward_cached`](Self::forward_cached),
    /// each allocated for the whole context on its first use (no regrowth mid-decode).
    pub fn new_caches(&self) -> Vec<KvCache> {
        vec![KvCache::with_capacity(self.config.context); self.blocks.len()]
    }

    /// The next-frame distribution after new frames `x` `[batch, t_new, 31]` that follow
    /// the frames already in `caches`; equals the last `t_new` rows of
    /// [`forward`](Self::forward) on the whole sequence.
    pub fn forward_cached(&self, x: &Tensor, caches: &mut [KvCache]) -> Result<NextFrame> {
        if caches.len() != self.blocks.len() {
            return Err(Error::invalid(
                "BehaviorTransformer::forward_cached",
                format!(
                    "{} caches for {} blocks (use new_caches)",
                    caches.len(),
                    self.blocks.len()
                ),
            ));
        }
        let start = caches[0].len();
        let (_, t) = self.check_frames(x, start, "BehaviorTransformer::forward_cached")?;
        let mut h = self.embed(x, start, t)?;
        for (b, cache) in self.blocks.iter().zip(caches.iter_mut()) {
            h = b.forward_cached(&h, cache)?;
        }
        self.predict(x, &h)
    }

    /// Generates `steps` frames after each prefix, autoregressively with a key/value cache.
    ///
    /// All prefixes are human trajectories of the same length `p >= 1` in channel units
    /// (for example the first frame of a demonstration, which fixes the arm pose and the
    /// ball); `p + steps - 1` may not exceed the context. Returns `p + steps`-frame
    /// trajectories (the prefix, then the generated frames). Sampling noise comes from
    /// Philox streams keyed by `seed`: generated frame `j` of demonstration `i` uses
    /// elements `31 i..31 (i + 1)` of stream `(seed, offset j)`, so a demonstration does
    /// not depend on how many are generated with it.
    pub fn generate(
        &self,
        prefixes: &[Trajectory],
        steps: usize,
        sampling: Sampling,
        seed: u64,
    ) -> Result<Vec<Trajectory>> {
        self.generate_with(prefixes, steps, sampling, seed, 0, true)
    }

    /// [`generate`](Self::generate) for items `first_item..` of a larger run: prefix `i`
    /// draws the noise of item `first_item + i`, so a run split into calls (for example
    /// to show progress) gives the same demonstrations as one call.
    pub fn generate_items(
        &self,
        prefixes: &[Trajectory],
        steps: usize,
        sampling: Sampling,
        seed: u64,
        first_item: usize,
    ) -> Result<Vec<Trajectory>> {
        self.generate_with(prefixes, steps, sampling, seed, first_item, true)
    }

    /// The same result as [`generate`](Self::generate) computed without a cache, running the
    /// whole sequence through the model at every step (quadratically more work: the
    /// reference the cached path is tested against).
    pub fn generate_recomputing(
        &self,
        prefixes: &[Trajectory],
        steps: usize,
        sampling: Sampling,
        seed: u64,
    ) -> Result<Vec<Trajectory>> {
        self.generate_with(prefixes, steps, sampling, seed, 0, false)
    }

    fn generate_with(
        &self,
        prefixes: &[Trajectory],
        steps: usize,
        sampling: Sampling,
        seed: u64,
        first_item: usize,
        cached: bool,
    ) -> Result<Vec<Trajectory>> {
        const OP: &str = "BehaviorTransformer::generate";
        let first = prefixes
            .first()
            .ok_or_else(|| Error::invalid(OP, "no prefixes given"))?;
        let p = first.steps();
        let dt = first.dt;
        for (i, pre) in prefixes.iter().enumerate() {
            if pre.embodiment != Embodiment::Human {
                return Err(Error::invalid(
                    OP,
                    format!("prefix {i} is a {} trajectory", pre.embodiment.name()),
                ));
            }
            if pre.dt != dt {
                return Err(Error::invalid(
                    OP,
                    format!("prefix {i} has a step of {} s, prefix 0 of {dt} s", pre.dt),
                ));
            }
            if pre.steps() != p {
                return Err(Error::invalid(
                    OP,
                    format!(
                        "prefix {i} has {} frames, prefix 0 has {p}: batch equal lengths",
                        pre.steps()
                    ),
                ));
            }
        }
        if steps == 0 || p + steps - 1 > self.config.context {
            return Err(Error::invalid(
                OP,
                format!(
                    "{p} prefix frames + {steps} generated need {} input positions; the context is {} (and steps must be > 0)",
                    p + steps.max(1) - 1,
                    self.config.context
                ),
            ));
        }
        if let Sampling::Temperature(t) = sampling {
            if !(t.is_finite() && t >= 0.0) {
                return Err(Error::invalid(OP, format!("temperature {t} must be >= 0")));
            }
        }
        let per_batch = self.device.decode_batch();
        let run = |(c, chunk): (usize, &[Trajectory])| {
            let item = first_item + c * per_batch;
            self.generate_chunk(chunk, steps, sampling, (seed, item), cached)
        };
        // Chunks are independent: on the CPU they run side by side, one per thread, so
        // every op of a decode step stays on one thread (a chunk's products are too small
        // to split across threads without the hand-off costing more than it saves). One
        // chunk runs on the calling thread, where a single sequence's rollout may split
        // its steps across threads itself (`backend::cpu::decode`).
        let chunks: Vec<Vec<Trajectory>> =
            if self.device.decode_streams() > 1 && prefixes.len() > per_batch {
                prefixes
                    .par_chunks(per_batch)
                    .enumerate()
                    .map(run)
                    .collect::<Result<_>>()?
            } else {
                prefixes
                    .chunks(per_batch)
                    .enumerate()
                    .map(run)
                    .collect::<Result<_>>()?
            };
        Ok(chunks.into_iter().flatten().collect())
    }

    /// [`generate_with`](Self::generate_with) for one chunk of prefixes whose first one is
    /// item `first_item` of the run (its noise row).
    fn generate_chunk(
        &self,
        chunk: &[Trajectory],
        steps: usize,
        sampling: Sampling,
        (seed, first_item): (u64, usize),
        cached: bool,
    ) -> Result<Vec<Trajectory>> {
        let (p, dt) = (chunk[0].steps(), chunk[0].dt);
        let mut values = Vec::with_capacity(chunk.len() * p * HUMAN_DIM);
        for pre in chunk {
            values.extend_from_slice(&pre.values);
        }
        self.stats.normalize_in_place(&mut values)?;
        if cached && chunk.len() == 1 {
            // One sequence: the whole rollout as one backend op (same bits, see
            // backend::decode), without a tensor per op of every step.
            let mut values = self.rollout_one(&values, steps, sampling, (seed, first_item))?;
            self.stats.denormalize_in_place(&mut values)?;
            return Ok(vec![Trajectory::new(Embodiment::Human, dt, values)?]);
        }
        // no_grad and row_independent per chunk: the flags are per thread, and chunks may
        // run on worker threads. row_independent: a demonstration's bits must not depend
        // on how many share its chunk, also for layers deeper than gemm's single block.
        let frames = row_independent(|| {
            no_grad(|| {
                let prefix = Tensor::from_vec(values, &[chunk.len(), p, HUMAN_DIM], &self.device)?;
                let n = chunk.len();
                // Step j draws from the Philox stream (seed, offset j); demonstration `item`
                // takes row `item` of it, so its noise depends neither on how many are
                // generated at once nor on how a run is split into calls.
                let eps = |j: usize| -> Result<Tensor> {
                    match sampling {
                        Sampling::Mean => Tensor::zeros(&[n, 1, HUMAN_DIM], &self.device),
                        Sampling::Temperature(_) => Tensor::randn_from(
                            &[n, 1, HUMAN_DIM],
                            seed,
                            j as u64,
                            (first_item * HUMAN_DIM) as u64,
                            &self.device,
                        ),
                    }
                };
                if cached {
                    self.rollout_cached(&prefix, steps, sampling, eps)
                } else {
                    self.rollout_recomputing(&prefix, steps, sampling, eps)
                }
            })
        })?;
        let mut values = frames.to_vec()?;
        self.stats.denormalize_in_place(&mut values)?;
        values
            .chunks_exact((p + steps) * HUMAN_DIM)
            .map(|demo| Trajectory::new(Embodiment::Human, dt, demo.to_vec()))
            .collect()
    }

    /// One sequence's normalised prefix then `steps` sampled frames, through
    /// [`Storage::decode_rollout`]: the frames [`rollout_cached`](Self::rollout_cached)
    /// gives the same sequence, bit for bit.
    fn rollout_one(
        &self,
        prefix: &[f32],
        steps: usize,
        sampling: Sampling,
        noise: (u64, usize),
    ) -> Result<Vec<f32>> {
        self.with_decoder(steps, sampling, noise, |weights, spec| {
            Storage::decode_rollout(weights, spec, prefix)
        })
    }

    /// Calls `run` with the model's weights and the spec of a rollout of `steps` frames
    /// drawn with `sampling`, noise keyed by `(seed, item)` as in
    /// [`generate_items`](Self::generate_items).
    fn with_decoder<R>(
        &self,
        steps: usize,
        sampling: Sampling,
        (seed, item): (u64, usize),
        run: impl FnOnce(&DecoderWeights, &RolloutSpec) -> Result<R>,
    ) -> Result<R> {
        // The parameters' current tensors, held while the op borrows their storage.
        let linear = |l: &Linear| [l.weight.get(), l.bias.get()];
        let norm = |n: &LayerNorm| [n.weight.get(), n.bias.get()];
        let held: Vec<[[Tensor; 2]; 6]> = self
            .blocks
            .iter()
            .map(|b| {
                [
                    norm(&b.ln1),
                    linear(&b.attn.qkv),
                    linear(&b.attn.proj),
                    norm(&b.ln2),
                    linear(&b.mlp.layers[0]),
                    linear(&b.mlp.layers[1]),
                ]
            })
            .collect();
        let (input, head) = (linear(&self.input), linear(&self.head));
        let (position, final_norm) = (self.position.get(), norm(&self.final_norm));
        fn lw([w, b]: &[Tensor; 2]) -> LinearWeights<'_> {
            LinearWeights {
                weight: w.storage(),
                bias: b.storage(),
            }
        }
        fn nw([w, b]: &[Tensor; 2], eps: f32) -> NormWeights<'_> {
            NormWeights {
                weight: w.storage(),
                bias: b.storage(),
                eps,
            }
        }
        let weights = DecoderWeights {
            input: lw(&input),
            position: position.storage(),
            blocks: held
                .iter()
                .zip(&self.blocks)
                .map(|(t, b)| BlockWeights {
                    ln1: nw(&t[0], b.ln1.eps),
                    qkv: lw(&t[1]),
                    proj: lw(&t[2]),
                    ln2: nw(&t[3], b.ln2.eps),
                    fc1: lw(&t[4]),
                    fc2: lw(&t[5]),
                })
                .collect(),
            final_norm: nw(&final_norm, self.final_norm.eps),
            head: lw(&head),
        };
        let draw = match sampling {
            Sampling::Mean => FrameDraw::Mean,
            Sampling::Temperature(temperature) => FrameDraw::Temperature {
                temperature,
                seed,
                start: (item * HUMAN_DIM) as u64,
            },
        };
        let spec = RolloutSpec {
            shape: DecoderShape {
                frame: HUMAN_DIM,
                width: self.config.d_model,
                heads: self.config.heads,
                mlp_width: self.config.mlp_width,
                context: self.config.context,
            },
            logvar: LogVarBound {
                half_range: LOGVAR_HALF_RANGE,
                center: LOGVAR_CENTER,
            },
            draw,
            steps,
        };
        run(&weights, &spec)
    }

    /// Prefix then `steps` sampled frames, `[n, p + steps, 31]`, feeding one new frame per
    /// step through the caches.
    fn rollout_cached(
        &self,
        prefix: &Tensor,
        steps: usize,
        sampling: Sampling,
        eps: impl Fn(usize) -> Result<Tensor>,
    ) -> Result<Tensor> {
        let p = prefix.shape()[1];
        let mut caches = self.new_caches();
        let mut next = self
            .forward_cached(prefix, &mut caches)?
            .narrow_time(p - 1, 1)?;
        let mut frames = vec![prefix.clone()];
        for j in 0..steps {
            let frame = next.sample(sampling, &eps(j)?)?;
            if j + 1 < steps {
                next = self.forward_cached(&frame, &mut caches)?;
            }
            frames.push(frame);
        }
        let refs: Vec<&Tensor> = frames.iter().collect();
        Tensor::cat(&refs, 1)
    }

    /// Like [`rollout_cached`](Self::rollout_cached), recomputing the whole sequence each step.
    fn rollout_recomputing(
        &self,
        prefix: &Tensor,
        steps: usize,
        sampling: Sampling,
        eps: impl Fn(usize) -> Result<Tensor>,
    ) -> Result<Tensor> {
        let mut seq = prefix.clone();
        for j in 0..steps {
            let t = seq.shape()[1];
            let next = self.forward(&seq)?.narrow_time(t - 1, 1)?;
            let frame = next.sample(sampling, &eps(j)?)?;
            seq = Tensor::cat(&[&seq, &frame], 1)?;
        }
        Ok(seq)
    }

    /// Writes the weights, the config (`behavior.config`) and the normalisation into `ck`.
    pub fn save_into(&self, ck: &mut Checkpoint) -> Result<()> {
        ck.put_params(&self.params())?;
        ck.put_config("behavior.config", &self.config)?;
        ck.put_norm_stats("behavior.norm", &self.stats, true)?;
        Ok(())
    }

    /// Rebuilds a model from a checkpoint written by [`save_into`](Self::save_into).
    pub fn from_checkpoint(ck: &Checkpoint, device: &Device) -> Result<BehaviorTransformer> {
        let config: BehaviorConfig = ck.config("behavior.config", "behavior transformer")?;
        let stats = ck.norm_stats("behavior.norm", Embodiment::Human)?;
        let model = BehaviorTransformer::new(config, stats, 0, device)?;
        ck.load_params(&model.params(), device)?;
        Ok(model)
    }

    /// Loads a model from a checkpoint file, or from the checkpoint in a training folder
    /// (its `checkpoint.safetensors`).
    pub fn load(path: &Path, device: &Device) -> Result<BehaviorTransformer> {
        Checkpoint::load_model(path, |ck| BehaviorTransformer::from_checkpoint(ck, device))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::decode::generic_rollout;

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// The CPU's fused rollout has the bits of the same rollout composed of the device's
    /// separate kernels (the GPU's path), for prefixes the attention takes row by row (1,
    /// 4) and in tiles (6), heads of the grouped kernel (16 wide) and of the single-row
    /// one, an MLP deeper than one gemm block, and both draws; and bad inputs are named.
    #[test]
    fn the_fused_cpu_rollout_has_the_bits_of_the_composed_one() {
        let stats = NormStats {
            embodiment: Embodiment::Human,
            mean: vec![0.1; HUMAN_DIM],
            std: vec![2.0; HUMAN_DIM],
        };
        for (d_model, heads, mlp_width) in [(64, 4, 96), (24, 3, 40), (16, 2, 600)] {
            let config = BehaviorConfig {
                d_model,
                layers: 2,
                heads,
                mlp_width,
                context: 12,
            };
            let model = BehaviorTransformer::new(config, stats.clone(), 3, &Device::cpu()).unwrap();
            for p in [1, 4, 6] {
                let prefix: Vec<f32> = (0..p * HUMAN_DIM)
                    .map(|i| (i as f32 * 0.37).sin())
                    .collect();
                // The last generated frame but one fills the context.
                let steps = 13 - p;
                for sampling in [Sampling::Mean, Sampling::Temperature(0.7)] {
                    let run = |composed: bool| {
                        model
                            .with_decoder(steps, sampling, (5, 2), |w, s| {
                                if composed {
                                    // Generation's mode: without it the CPU's gemm sums
                                    // the 600-deep MLP in its own blocks.
                                    row_independent(|| generic_rollout(w, s, &prefix))
                                } else {
                                    Storage::decode_rollout(w, s, &prefix)
                                }
                            })
                            .unwrap()
                    };
                    let (fused, composed) = (run(false), run(true));
                    assert_eq!(fused.len(), (p + steps) * HUMAN_DIM);
                    assert_eq!(&fused[..p * HUMAN_DIM], &prefix[..]);
                    assert_eq!(
                        bits(&fused),
                        bits(&composed),
                        "width {d_model}, {heads} heads, MLP {mlp_width}, prefix {p}, {sampling:?}"
                    );
                }
            }
        }
        let model = BehaviorTransformer::new(
            BehaviorConfig {
                d_model: 16,
                layers: 1,
                heads: 2,
                mlp_width: 8,
                context: 4,
            },
            stats,
            3,
            &Device::cpu(),
        )
        .unwrap();
        let wrong = Storage::from_vec(vec![0.0; 5], &Device::cpu()).unwrap();
        let frame = vec![0.0f32; HUMAN_DIM];
        let err = |steps: usize, prefix: &[f32], bad_bias: bool| {
            model
                .with_decoder(steps, Sampling::Mean, (0, 0), |w, s| {
                    let mut w = w.clone();
                    if bad_bias {
                        w.blocks[0].fc2.bias = &wrong;
                    }
                    Storage::decode_rollout(&w, s, prefix)
                })
                .unwrap_err()
                .to_string()
        };
        let e = err(2, &frame, true);
        assert!(e.contains("block 0 fc2 bias holds 5 values"), "{e}");
        let e = err(5, &frame, false);
        assert!(e.contains("the context is 4"), "{e}");
        let e = err(2, &frame[..30], false);
        assert!(e.contains("not whole frames of 31"), "{e}");
    }
}
