//! Fused neural-network ops: softmax, log-softmax, layer norm; and composite losses.

use super::backprop::Op;
use super::Tensor;
use crate::error::{Error, Result};

impl Tensor {
    fn last_axis_rows(&self, op: &'static str) -> Result<(usize, usize)> {
        let cols = *self
            .shape()
            .last()
            .ok_or_else(|| Error::shape(op, "needs at least one axis, got a scalar"))?;
        Ok((self.numel() / cols.max(1), cols))
    }

    /// Softmax over the last axis.
    pub fn softmax(&self) -> Result<Tensor> {
        let (rows, cols) = self.last_axis_rows("softmax")?;
        let storage = self.storage().softmax(rows, cols, false)?;
        Ok(Tensor::derived(
            storage,
            self.shape().to_vec(),
            self.device(),
            &[self],
            || Op::Softmax(self.clone()),
        ))
    }

    /// Log-softmax over the last axis.
    pub fn log_softmax(&self) -> Result<Tensor> {
        let (rows, cols) = self.last_axis_rows("log_softmax")?;
        let storage = self.storage().softmax(rows, cols, true)?;
        Ok(Tensor::derived(
            storage,
            self.shape().to_vec(),
            self.device(),
            &[self],
            || Op::LogSoftmax(self.clone()),
        ))
    }

    /// Layer normalisation over the last axis: `(x - mean) / sqrt(var + eps) * weight + bias`,
    /// with `weight` and `bias` of shape `[last]` (biased variance, as PyTorch).
    pub fn layer_norm(&self, weight: &Tensor, bias: &Tensor, eps: f32) -> Result<Tensor> {
        const OP: &str = "layer_norm";
        let (rows, cols) = self.last_axis_rows(OP)?;
        self.same_device(OP, weight)?;
        self.same_device(OP, bias)?;
        if weight.shape() != [cols] || bias.shape() != [cols] {
            return Err(Error::shape(
                OP,
                format!(
                    "input {:?} needs weight and bias of shape [{cols}], got {:?} and {:?}",
                    self.shape(),
                    weight.shape(),
                    bias.shape()
                ),
            ));
        }
        let storage =
            self.storage()
                .layer_norm(weight.storage(), bias.storage(), rows, cols, eps)?;
        Ok(Tensor::derived(
            storage,
            self.shape().to_vec(),
            self.device(),
            &[self, weight, bias],
            || Op::LayerNorm {
                input: self.clone(),
                weight: weight.clone(),
                bias: bias.clone(),
                eps,
            },
        ))
    }

    /// The gradients (d input, d weight, d bias) of [`Tensor::layer_norm`] for the output
    /// gradient `g`, from the backend's fused kernel.
    pub(crate) fn layer_norm_backward(
        input: &Tensor,
        weight: &Tensor,
        g: &Tensor,
        eps: f32,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let (rows, cols) = input.last_axis_rows("layer_norm backward")?;
        let (dx, dw, db) =
            input
                .storage()
                .layer_norm_backward(weight.storage(), g.storage(), rows, cols, eps)?;
        let plain = |s, like: &Tensor| {
            Tensor::from_storage(s, like.shape().to_vec(), like.device().clone(), None)
        };
        Ok((plain(dx, input), plain(dw, weight), plain(db, weight)))
    }

    /// Mean squared error between two tensors of the same shape, as a scalar.
    pub fn mse_loss(&self, target: &Tensor) -> Result<Tensor> {
        if self.shape() != target.shape() {
            return Err(Error::shape(
                "mse_loss",
                format!(
                    "prediction {:?} and target {:?} differ",
                    self.shape(),
                    target.shape()
                ),
            ));
        }
        self.sub(target)?.square()?.mean_all()
    }
}
