//! One embodiment's VAE: an MLP encoder to a diagonal Gaussian latent and a decoder (flat
//! MLP or temporal, see `decoder.rs`).

use super::decoder::{Decoder, DecoderKind};
use crate::error::{Error, Result};
use crate::nn::{Activation, Mlp, Param};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// Encoder `input -> hidden.. -> 2 * latent` (mean and log-variance) and a decoder
/// `latent -> input` (by default the MLP `latent -> reversed hidden.. -> input`), over
/// flattened normalised trajectories of `frames x channels`.
#[derive(Clone, Debug)]
pub struct Vae {
    /// Maps `[batch, input]` to `[batch, 2 * latent]`: the mean, then the log-variance.
    pub encoder: Mlp,
    /// Maps `[batch, latent]` to `[batch, input]`.
    pub decoder: Decoder,
    input: usize,
    latent: usize,
}

/// The Gaussian posterior `q(z | s)` of a batch.
#[derive(Clone, Debug)]
pub struct Posterior {
    /// `[batch, latent]` means.
    pub mu: Tensor,
    /// `[batch, latent]` log-variances.
    pub logvar: Tensor,
}

impl Vae {
    /// A VAE named `name` (parameter prefix) over `frames x channels` trajectories: a GELU
    /// MLP encoder of the given hidden widths and a decoder of `decoder` kind.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: &str,
        frames: usize,
        channels: usize,
        hidden: &[usize],
        latent: usize,
        decoder: &DecoderKind,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Vae> {
        let input = frames * channels;
        let mut enc = vec![input];
        enc.extend_from_slice(hidden);
        enc.push(2 * latent);
        Ok(Vae {
            encoder: Mlp::new(
                &format!("{name}.encoder"),
                &enc,
                Activation::Gelu,
                rng,
                device,
            )?,
            decoder: Decoder::new(
                decoder,
                &format!("{name}.decoder"),
                latent,
                hidden,
                frames,
                channels,
                rng,
                device,
            )?,
            input,
            latent,
        })
    }

    /// Width of a flattened input.
    pub fn input(&self) -> usize {
        self.input
    }

    /// Latent size.
    pub fn latent(&self) -> usize {
        self.latent
    }

    /// The posterior of a `[batch, input]` batch.
    pub fn encode(&self, x: &Tensor) -> Result<Posterior> {
        if x.rank() != 2 || x.shape()[1] != self.input {
            return Err(Error::shape(
                "Vae::encode",
                format!("expected [batch, {}], got {:?}", self.input, x.shape()),
            ));
        }
        let h = self.encoder.forward(x)?;
        Ok(Posterior {
            mu: h.narrow(1, 0, self.latent)?,
            logvar: h.narrow(1, self.latent, self.latent)?,
        })
    }

    /// Reconstructions `[batch, input]` of latents `[batch, latent]`.
    pub fn decode(&self, z: &Tensor) -> Result<Tensor> {
        self.decoder.forward(z)
    }

    /// All parameters, encoder first.
    pub fn params(&self) -> Vec<Param> {
        let mut p = self.encoder.params();
        p.extend(self.decoder.params());
        p
    }
}
