//! Launchers of the row kernels: shaders/softmax.wgsl and shaders/layer_norm.wgsl.

use super::context::grid_2d;
use super::params::{word, LayerNormParams, SoftmaxParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::error::{Error, Result};

fn check_rows(op: &str, held: usize, rows: usize, cols: usize) -> Result<()> {
    if rows * cols != held {
        return Err(Error::invalid(
            op,
            format!("[{rows}, {cols}] does not cover the {held} values held"),
        ));
    }
    Ok(())
}

impl GpuStorage {
    /// Softmax, or log-softmax, of each row of `[rows, cols]` (max-subtracted for range).
    pub fn softmax(&self, rows: usize, cols: usize, log: bool) -> Result<GpuStorage> {
        check_rows("softmax", self.len(), rows, cols)?;
        let out = GpuStorage::uninit(self.context(), rows * cols)?;
        if rows * cols == 0 {
            return Ok(out);
        }
        let params = SoftmaxParams {
            rows: word("rows", rows)?,
            cols: word("cols", cols)?,
            ..Default::default()
        };
        let key = KernelKey {
            shader: Shader::Softmax,
            entry: "softmax_rows",
            spec: Specialisation::none().flag("LOG", log),
        };
        self.context().dispatch(
            &key,
            &params,
            &[self.buffer(), out.buffer()],
            grid_2d(rows)?,
        )?;
        Ok(out)
    }

    /// `(x - mean) / sqrt(var + eps) * weight + bias` per row of `[rows, cols]`
    /// (biased variance, as PyTorch's LayerNorm).
    pub fn layer_norm(
        &self,
        weight: &GpuStorage,
        bias: &GpuStorage,
        rows: usize,
        cols: usize,
        eps: f32,
    ) -> Result<GpuStorage> {
        self.same_context(weight, "layer_norm")?;
        self.same_context(bias, "layer_norm")?;
        check_rows("layer_norm", self.len(), rows, cols)?;
        if weight.len() != cols || bias.len() != cols {
            return Err(Error::invalid(
                "layer_norm",
                format!(
                    "weight ({}) and bias ({}) must hold one value per column ({cols})",
                    weight.len(),
                    bias.len()
                ),
            ));
        }
        let out = GpuStorage::uninit(self.context(), rows * cols)?;
        if rows * cols == 0 {
            return Ok(out);
        }
        let params = LayerNormParams {
            rows: word("rows", rows)?,
            cols: word("cols", cols)?,
            eps,
            ..Default::default()
        };
        let key = KernelKey {
            shader: Shader::LayerNorm,
            entry: "layer_norm_rows",
            spec: Specialisation::none(),
        };
        self.context().dispatch(
            &key,
            &params,
            &[self.buffer(), weight.buffer(), bias.buffer(), out.buffer()],
            grid_2d(rows)?,
        )?;
        Ok(out)
    }
}
