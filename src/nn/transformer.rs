//! A pre-norm transformer block: `x + attn(ln1(x))`, then `x + mlp(ln2(x))`.

use super::attention::{CausalSelfAttention, KvCache};
use super::layer_norm::LayerNorm;
use super::mlp::{Activation, Mlp};
use super::param::Param;
use crate::error::Result;
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// One decoder block: masked multi-head self-attention and a GELU MLP, each behind a
/// layer norm and a residual connection (the pre-norm arrangement of GPT-2, which trains
/// without the learning-rate warm-up sensitivity of post-norm blocks).
#[derive(Clone, Debug)]
pub struct TransformerBlock {
    /// Norm before attention.
    pub ln1: LayerNorm,
    /// Causal self-attention.
    pub attn: CausalSelfAttention,
    /// Norm before the MLP.
    pub ln2: LayerNorm,
    /// `width -> mlp_width -> width` with GELU.
    pub mlp: Mlp,
}

impl TransformerBlock {
    /// A block named `name`.
    pub fn new(
        name: &str,
        width: usize,
        heads: usize,
        mlp_width: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<TransformerBlock> {
        Ok(TransformerBlock {
            ln1: LayerNorm::new(&format!("{name}.ln1"), width, device)?,
            attn: CausalSelfAttention::new(&format!("{name}.attn"), width, heads, rng, device)?,
            ln2: LayerNorm::new(&format!("{name}.ln2"), width, device)?,
            mlp: Mlp::new(
                &format!("{name}.mlp"),
                &[width, mlp_width, width],
                Activation::Gelu,
                rng,
                device,
            )?,
        })
    }

    /// Applies the block to `[batch, time, width]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = x.add(&self.attn.forward(&self.ln1.forward(x)?)?)?;
        x.add(&self.mlp.forward(&self.ln2.forward(&x)?)?)
    }

    /// Applies the block to new positions after those in `cache` (see
    /// [`CausalSelfAttention::forward_cached`]).
    pub fn forward_cached(&self, x: &Tensor, cache: &mut KvCache) -> Result<Tensor> {
        let x = x.add(&self.attn.forward_cached(&self.ln1.forward(x)?, cache)?)?;
        x.add(&self.mlp.forward(&self.ln2.forward(&x)?)?)
    }

    /// The block's parameters.
    pub fn params(&self) -> Vec<Param> {
        let mut p = self.ln1.params();
        p.extend(self.attn.params());
        p.extend(self.ln2.params());
        p.extend(self.mlp.params());
        p
    }
}
