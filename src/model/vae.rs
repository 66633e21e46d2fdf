//! One embodiment's VAE: an MLP encoder to a diagonal Gaussian latent and an MLP decoder.

use crate::error::{Error, Result};
use crate::nn::{Activation, Mlp, Param};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// Encoder `input -> hidden.. -> 2 * latent` (mean and log-variance) and decoder
/// `latent -> reversed hidden.. -> input`, over flattened normalised trajectories.
#[derive(Clone, Debug)]
pub struct Vae {
    /// Maps `[batch, input]` to `[batch, 2 * latent]`: the mean, then the log-variance.
    pub encoder: Mlp,
    /// Maps `[batch, latent]` to `[batch, input]`.
    pub decoder: Mlp,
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
    /// A VAE named `name` (parameter prefix) with GELU MLPs of the given hidden widths.
    pub fn new(
        name: &str,
        input: usize,
        hidden: &[usize],
        latent: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Vae> {
        let mut enc = vec![input];
        enc.extend_from_slice(hidden);
        enc.push(2 * latent);
        let mut dec = vec![latent];
        dec.extend(hidden.iter().rev());
        dec.push(input);
        Ok(Vae {
            encoder: Mlp::new(
                &format!("{name}.encoder"),
                &enc,
                Activation::Gelu,
                rng,
                device,
            )?,
            decoder: Mlp::new(
                &format!("{name}.decoder"),
                &dec,
                Activation::Gelu,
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
