//! Layer normalisation over the last axis with a learned scale and shift.

use super::param::Param;
use crate::error::Result;
use crate::tensor::{Device, Tensor};

/// `(x - mean) / sqrt(var + eps) * weight + bias` over the last axis (PyTorch's `nn.LayerNorm`).
#[derive(Clone, Debug)]
pub struct LayerNorm {
    /// Scale `[width]`, initialised to ones.
    pub weight: Param,
    /// Shift `[width]`, initialised to zeros.
    pub bias: Param,
    /// Added to the variance before the square root.
    pub eps: f32,
}

impl LayerNorm {
    /// PyTorch's default epsilon.
    pub const DEFAULT_EPS: f32 = 1e-5;

    /// A layer named `name` over `width` features, starting as the identity normalisation.
    pub fn new(name: &str, width: usize, device: &Device) -> Result<LayerNorm> {
        Ok(LayerNorm {
            weight: Param::new(format!("{name}.weight"), Tensor::ones(&[width], device)?),
            bias: Param::new(format!("{name}.bias"), Tensor::zeros(&[width], device)?),
            eps: Self::DEFAULT_EPS,
        })
    }

    /// Normalises `[.., width]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.layer_norm(&self.weight.get(), &self.bias.get(), self.eps)
    }

    /// The layer's parameters.
    pub fn params(&self) -> Vec<Param> {
        vec![self.weight.clone(), self.bias.clone()]
    }
}
