//! Launchers of the row kernels: shaders/softmax.wgsl and shaders/layer_norm.wgsl
//! (forward and backward).

use super::context::grid_2d;
use super::params::{word, LayerNormParams, SoftmaxParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::error::{Error, Result};

/// The layer-norm kernel `entry`, compiled with `flag` (one of FORWARD, BACKWARD_ROWS,
/// BACKWARD_COLUMNS) set.
fn layer_norm_key(entry: &'static str, flag: &'static str) -> KernelKey {
    let mut spec = Specialisation::none();
    for f in ["FORWARD", "BACKWARD_ROWS", "BACKWARD_COLUMNS"] {
        spec = spec.flag(f, f == flag);
    }
    KernelKey {
        shader: Shader::LayerNorm,
        entry,
        spec,
    }
}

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
        let key = layer_norm_key("layer_norm_rows", "FORWARD");
        self.context().dispatch(
            &key,
            &params,
            &[self.buffer(), weight.buffer(), bias.buffer(), out.buffer()],
            grid_2d(rows)?,
        )?;
        Ok(out)
    }

    /// The gradients (d input, d weight, d bias) of [`GpuStorage::layer_norm`] for the
    /// output gradient `g`: one kernel per row for d input (saving each row's mean and
    /// 1 / std), then one thread per column summing d weight and d bias over the rows.
    pub fn layer_norm_backward(
        &self,
        weight: &GpuStorage,
        g: &GpuStorage,
        rows: usize,
        cols: usize,
        eps: f32,
    ) -> Result<(GpuStorage, GpuStorage, GpuStorage)> {
        const OP: &str = "layer_norm backward";
        self.same_context(weight, OP)?;
        self.same_context(g, OP)?;
        check_rows(OP, self.len(), rows, cols)?;
        check_rows(OP, g.len(), rows, cols)?;
        if weight.len() != cols {
            return Err(Error::invalid(
                OP,
                format!("weight holds {} values for {cols} columns", weight.len()),
            ));
        }
        let ctx = self.context();
        let dx = GpuStorage::uninit(ctx, rows * cols)?;
        if rows * cols == 0 {
            // No rows: zero sums; no columns: nothing to hold.
            return Ok((
                dx,
                GpuStorage::full(ctx, cols, 0.0)?,
                GpuStorage::full(ctx, cols, 0.0)?,
            ));
        }
        let params = LayerNormParams {
            rows: word("rows", rows)?,
            cols: word("cols", cols)?,
            eps,
            ..Default::default()
        };
        let stats = GpuStorage::uninit(ctx, 2 * rows)?;
        ctx.dispatch(
            &layer_norm_key("layer_norm_backward_rows", "BACKWARD_ROWS"),
            &params,
            &[
                self.buffer(),
                weight.buffer(),
                g.buffer(),
                dx.buffer(),
                stats.buffer(),
            ],
            grid_2d(rows)?,
        )?;
        let dw = GpuStorage::uninit(ctx, cols)?;
        let db = GpuStorage::uninit(ctx, cols)?;
        ctx.dispatch(
            &layer_norm_key("layer_norm_backward_columns", "BACKWARD_COLUMNS"),
            &params,
            &[
                self.buffer(),
                g.buffer(),
                stats.buffer(),
                dw.buffer(),
                db.buffer(),
            ],
            grid_2d(cols.div_ceil(COLUMN_THREADS))?,
        )?;
        Ok((dx, dw, db))
    }
}

/// Threads per workgroup of the column kernel (`WG` in the shader).
const COLUMN_THREADS: usize = 256;
