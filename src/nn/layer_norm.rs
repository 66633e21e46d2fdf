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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_as_plain_normalisation_and_names_its_params() {
        let dev = Device::cpu();
        let ln = LayerNorm::new("n", 4, &dev).unwrap();
        let x = Tensor::from_vec(vec![1.0, 2.0, 3.0, 6.0], &[1, 4], &dev).unwrap();
        let y = ln.forward(&x).unwrap().to_vec().unwrap();
        // mean 3, biased variance (4 + 1 + 0 + 9) / 4 = 3.5
        let s = (3.5f32 + 1e-5).sqrt();
        let want = [-2.0 / s, -1.0 / s, 0.0, 3.0 / s];
        for (a, b) in y.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{y:?}");
        }
        let names: Vec<String> = ln.params().iter().map(|p| p.name().to_string()).collect();
        assert_eq!(names, ["n.weight", "n.bias"]);
    }
}
