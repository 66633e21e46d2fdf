//! VAE decoders: the paper's flat MLP, and a temporal decoder that builds the trajectory
//! coarse-to-fine with convolutions over time.
//!
//! Why the temporal option exists: a toss lasts about 15 of the 128 frames and its timing
//! varies from task to task, so a flat MLP has to learn every time shift of a sharp event
//! separately and, when unsure, blurs it; a blurred toss does not throw the ball (measured:
//! a 5-frame moving average of the expert's trajectories, 0.003 rad RMS away from them,
//! fails every trial). Convolutions are shift-equivariant, so sharp events can be placed
//! anywhere with the same weights.

use crate::error::{Error, Result};
use crate::nn::{Activation, Conv1d, Linear, Mlp, Param};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Which decoder each VAE uses.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum DecoderKind {
    /// MLP `latent -> reversed hidden widths -> frames * channels` (the paper's, default).
    #[default]
    Flat,
    /// Coarse-to-fine convolutions over time (see [`TemporalDecoderConfig`]).
    Temporal(TemporalDecoderConfig),
}

/// Sizes of a [`TemporalDecoder`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TemporalDecoderConfig {
    /// Frames of the coarsest sequence, made from the latent by a linear layer.
    pub base_frames: usize,
    /// Channels at each resolution, coarsest first; the frame count doubles between
    /// consecutive entries, so `frames = base_frames * 2^(widths.len() - 1)`.
    pub widths: Vec<usize>,
    /// Taps of every convolution (odd).
    pub kernel: usize,
}

impl Default for TemporalDecoderConfig {
    fn default() -> Self {
        // 16 -> 32 -> 64 -> 128 frames; narrow enough that a decoder costs about as much
        // as the flat [256, 128] one.
        Self {
            base_frames: 16,
            widths: vec![64, 48, 32, 32],
            kernel: 3,
        }
    }
}

/// One resolution of the temporal decoder: a residual convolution, then a sub-pixel
/// upsampling to twice the frames.
#[derive(Clone, Debug)]
struct Stage {
    conv: Conv1d,
    /// `width -> 2 * next width`, reshaped to two frames of `next width` channels.
    up: Linear,
}

/// `latent -> [base_frames, widths[0]] -> ... -> [frames, channels]`, flattened frame-major.
///
/// Each stage is `h = h + gelu(conv(h))` then `h = gelu(up(h))` reshaped from
/// `[T, 2 w']` to `[2T, w']` (frame `2t` takes the first `w'` outputs of frame `t`, frame
/// `2t + 1` the rest); at full resolution one more residual convolution and an output
/// convolution to the data channels (no activation).
#[derive(Clone, Debug)]
pub struct TemporalDecoder {
    seed: Linear,
    stages: Vec<Stage>,
    last: Conv1d,
    out: Conv1d,
    config: TemporalDecoderConfig,
    frames: usize,
    channels: usize,
}

impl TemporalDecoder {
    /// A decoder named `name` from `latent` to `frames x channels`.
    pub fn new(
        name: &str,
        latent: usize,
        frames: usize,
        channels: usize,
        config: &TemporalDecoderConfig,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<TemporalDecoder> {
        let widths = &config.widths;
        let doublings = widths.len().saturating_sub(1);
        if widths.is_empty()
            || widths.contains(&0)
            || config.base_frames == 0
            || doublings >= usize::BITS as usize
            || config.base_frames << doublings != frames
        {
            return Err(Error::invalid(
                format!("temporal decoder {name}"),
                format!(
                    "base_frames {} doubled {} times (widths {:?}) must give the {frames} frames of a trajectory",
                    config.base_frames, doublings, widths
                ),
            ));
        }
        let seed = Linear::new(
            &format!("{name}.seed"),
            latent,
            config.base_frames * widths[0],
            rng,
            device,
        )?;
        let stages = widths
            .windows(2)
            .enumerate()
            .map(|(s, w)| {
                Ok(Stage {
                    conv: Conv1d::new(
                        &format!("{name}.stage{s}.conv"),
                        w[0],
                        w[0],
                        config.kernel,
                        rng,
                        device,
                    )?,
                    up: Linear::new(&format!("{name}.stage{s}.up"), w[0], 2 * w[1], rng, device)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let top = widths[widths.len() - 1];
        let last = Conv1d::new(
            &format!("{name}.last"),
            top,
            top,
            config.kernel,
            rng,
            device,
        )?;
        let out = Conv1d::new(
            &format!("{name}.out"),
            top,
            channels,
            config.kernel,
            rng,
            device,
        )?;
        Ok(TemporalDecoder {
            seed,
            stages,
            last,
            out,
            config: config.clone(),
            frames,
            channels,
        })
    }

    /// Decodes `[batch, latent]` into `[batch, frames * channels]`.
    pub fn forward(&self, z: &Tensor) -> Result<Tensor> {
        let batch = z.dim(0)?;
        let widths = &self.config.widths;
        let mut frames = self.config.base_frames;
        let mut h = self
            .seed
            .forward(z)?
            .gelu()?
            .reshape(&[batch, frames, widths[0]])?;
        for (stage, next) in self.stages.iter().zip(&widths[1..]) {
            h = h.add(&stage.conv.forward(&h)?.gelu()?)?;
            frames *= 2;
            h = stage
                .up
                .forward(&h)?
                .gelu()?
                .reshape(&[batch, frames, *next])?;
        }
        h = h.add(&self.last.forward(&h)?.gelu()?)?;
        self.out
            .forward(&h)?
            .reshape(&[batch, self.frames * self.channels])
    }

    /// All parameters, coarsest first.
    pub fn params(&self) -> Vec<Param> {
        let mut p = self.seed.params();
        for s in &self.stages {
            p.extend(s.conv.params());
            p.extend(s.up.params());
        }
        p.extend(self.last.params());
        p.extend(self.out.params());
        p
    }
}

/// A VAE's decoder, of either kind.
#[derive(Clone, Debug)]
pub enum Decoder {
    /// The flat MLP.
    Flat(Mlp),
    /// The coarse-to-fine temporal decoder (boxed: it is much larger than an `Mlp` handle).
    Temporal(Box<TemporalDecoder>),
}

impl Decoder {
    /// A decoder of `kind` from `latent` to `frames x channels`, parameters prefixed `name`
    /// (the flat MLP uses `hidden` reversed).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        kind: &DecoderKind,
        name: &str,
        latent: usize,
        hidden: &[usize],
        frames: usize,
        channels: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Decoder> {
        match kind {
            DecoderKind::Flat => {
                let mut widths = vec![latent];
                widths.extend(hidden.iter().rev());
                widths.push(frames * channels);
                Ok(Decoder::Flat(Mlp::new(
                    name,
                    &widths,
                    Activation::Gelu,
                    rng,
                    device,
                )?))
            }
            DecoderKind::Temporal(cfg) => Ok(Decoder::Temporal(Box::new(TemporalDecoder::new(
                name, latent, frames, channels, cfg, rng, device,
            )?))),
        }
    }

    /// Decodes `[batch, latent]` into `[batch, frames * channels]`.
    pub fn forward(&self, z: &Tensor) -> Result<Tensor> {
        match self {
            Decoder::Flat(mlp) => mlp.forward(z),
            Decoder::Temporal(t) => t.forward(z),
        }
    }

    /// All parameters.
    pub fn params(&self) -> Vec<Param> {
        match self {
            Decoder::Flat(mlp) => mlp.params(),
            Decoder::Temporal(t) => t.params(),
        }
    }

    /// The MLP of a flat decoder.
    pub fn as_flat(&self) -> Option<&Mlp> {
        match self {
            Decoder::Flat(mlp) => Some(mlp),
            Decoder::Temporal(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporal_decoder_shapes_and_frame_count_check() {
        let device = Device::cpu();
        let mut rng = Rng::new(1);
        let cfg = TemporalDecoderConfig {
            base_frames: 4,
            widths: vec![6, 5, 3],
            kernel: 3,
        };
        let dec = TemporalDecoder::new("d", 7, 16, 2, &cfg, &mut rng, &device).unwrap();
        let z = Tensor::from_vec(vec![0.1; 3 * 7], &[3, 7], &device).unwrap();
        assert_eq!(dec.forward(&z).unwrap().shape(), &[3, 32]);
        let err = TemporalDecoder::new("d", 7, 20, 2, &cfg, &mut rng, &device)
            .unwrap_err()
            .to_string();
        assert!(err.contains("20 frames"), "{err}");
    }

    /// Gradients through the seed, the residual convolutions and the sub-pixel reshapes
    /// against central finite differences of the squared output.
    #[test]
    fn temporal_decoder_gradient_matches_finite_differences() {
        let device = Device::cpu();
        let mut rng = Rng::new(5);
        let cfg = TemporalDecoderConfig {
            base_frames: 2,
            widths: vec![4, 3],
            kernel: 3,
        };
        let dec = TemporalDecoder::new("d", 3, 4, 2, &cfg, &mut rng, &device).unwrap();
        let z0 = vec![0.3f32, -0.7, 0.5, 0.1, 0.9, -0.2];
        let loss = |z: &Tensor| dec.forward(z).unwrap().square().unwrap().sum_all().unwrap();
        let z = Tensor::var(z0.clone(), &[2, 3], &device).unwrap();
        let grads = loss(&z).backward().unwrap();
        let g = grads.get(&z).unwrap().to_vec().unwrap();
        let h = 1e-2f32;
        for i in 0..z0.len() {
            let at = |d: f32| {
                let mut v = z0.clone();
                v[i] += d;
                loss(&Tensor::from_vec(v, &[2, 3], &device).unwrap())
                    .item()
                    .unwrap() as f64
            };
            let fd = (at(h) - at(-h)) / (2.0 * h as f64);
            assert!(
                (g[i] as f64 - fd).abs() < 2e-3 * (1.0 + fd.abs()),
                "dz[{i}]: {} vs {fd}",
                g[i]
            );
        }
    }
}
