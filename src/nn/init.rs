//! Weight initialisation.

use crate::error::Result;
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// Uniform in ±1/sqrt(fan_in), PyTorch's default for `nn.Linear` weights and biases
/// (Kaiming-uniform with a = sqrt(5)), so models train like their PyTorch references.
pub fn linear_uniform(
    shape: &[usize],
    fan_in: usize,
    rng: &mut Rng,
    device: &Device,
) -> Result<Tensor> {
    let bound = 1.0 / (fan_in.max(1) as f64).sqrt();
    let n: usize = shape.iter().product();
    let values = (0..n).map(|_| rng.range(-bound, bound) as f32).collect();
    Tensor::from_vec(values, shape, device)
}

/// Normal with standard deviation `std` (embeddings).
pub fn normal(shape: &[usize], std: f64, rng: &mut Rng, device: &Device) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let values = (0..n).map(|_| rng.gaussian(0.0, std) as f32).collect();
    Tensor::from_vec(values, shape, device)
}
