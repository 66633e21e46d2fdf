//! A multi-layer perceptron: Linear layers with an activation between them.

use super::linear::Linear;
use super::param::Param;
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// Non-linearity between MLP layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// GELU, tanh form.
    Gelu,
    /// max(x, 0).
    Relu,
    /// tanh.
    Tanh,
}

impl Activation {
    /// Applies the activation.
    pub fn apply(self, x: &Tensor) -> Result<Tensor> {
        match self {
            Activation::Gelu => x.gelu(),
            Activation::Relu => x.relu(),
            Activation::Tanh => x.tanh(),
        }
    }
}

/// Linear layers of the given widths with `activation` after every layer but the last.
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Linear>,
    /// The activation between layers.
    pub activation: Activation,
}

impl Mlp {
    /// An MLP `widths[0] -> widths[1] -> ... -> widths[last]`, parameters named `name.layerI.*`.
    pub fn new(
        name: &str,
        widths: &[usize],
        activation: Activation,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Mlp> {
        if widths.len() < 2 || widths.contains(&0) {
            return Err(Error::invalid(
                format!("Mlp {name}"),
                format!("needs at least two non-zero widths, got {widths:?}"),
            ));
        }
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| Linear::new(&format!("{name}.layer{i}"), w[0], w[1], rng, device))
            .collect::<Result<Vec<_>>>()?;
        Ok(Mlp { layers, activation })
    }

    /// Applies the MLP over the last axis.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            if i + 1 < self.layers.len() {
                h = self.activation.apply(&h)?;
            }
        }
        Ok(h)
    }

    /// All parameters, input layer first.
    pub fn params(&self) -> Vec<Param> {
        self.layers.iter().flat_map(|l| l.params()).collect()
    }
}
