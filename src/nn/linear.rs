//! A fully connected layer: y = x W + b.

use super::init::linear_uniform;
use super::param::Param;
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// `y = x @ weight + bias` with weight `[in, out]` and bias `[out]`, over the last axis.
#[derive(Clone, Debug)]
pub struct Linear {
    /// `[in, out]` (stored input-major so the forward is a plain matmul).
    pub weight: Param,
    /// `[out]`.
    pub bias: Param,
}

impl Linear {
    /// A layer named `name` with PyTorch-default initialisation.
    pub fn new(
        name: &str,
        inputs: usize,
        outputs: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Linear> {
        let weight = linear_uniform(&[inputs, outputs], inputs, rng, device)?;
        let bias = linear_uniform(&[outputs], inputs, rng, device)?;
        Ok(Linear {
            weight: Param::new(format!("{name}.weight"), weight),
            bias: Param::new(format!("{name}.bias"), bias),
        })
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.weight.shape()[0]
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.weight.shape()[1]
    }

    /// Applies the layer to `[.., in]`, giving `[.., out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let inputs = self.inputs();
        if x.shape().last() != Some(&inputs) {
            return Err(Error::shape(
                "Linear::forward",
                format!(
                    "{}: input {:?} does not end in {inputs}",
                    self.weight.name(),
                    x.shape()
                ),
            ));
        }
        let lead: Vec<usize> = x.shape()[..x.rank() - 1].to_vec();
        let rows: usize = lead.iter().product();
        let y = x
            .reshape(&[rows, inputs])?
            .matmul_bias(&self.weight.get(), &self.bias.get())?;
        let mut out_shape = lead;
        out_shape.push(self.outputs());
        y.reshape(&out_shape)
    }

    /// The layer's parameters.
    pub fn params(&self) -> Vec<Param> {
        vec![self.weight.clone(), self.bias.clone()]
    }
}
