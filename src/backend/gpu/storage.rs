//! Dense f32 values in a pooled device buffer, and the helpers every launcher uses.

use super::context::GpuContext;
use super::pool::FirstWrite;
use crate::error::{Error, Result};
use std::sync::Arc;

/// Dense f32 values on a wgpu device; the buffer returns to the pool on drop.
pub struct GpuStorage {
    ctx: Arc<GpuContext>,
    /// Always `Some` until drop (taken there to hand it back to the pool).
    buffer: Option<wgpu::Buffer>,
    len: usize,
}

impl std::fmt::Debug for GpuStorage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "GpuStorage({} floats on {})",
            self.len,
            self.ctx.describe()
        )
    }
}

impl Drop for GpuStorage {
    fn drop(&mut self) {
        if let Some(buffer) = self.buffer.take() {
            self.ctx.release(buffer);
        }
    }
}

impl GpuStorage {
    /// Uploads host values.
    pub fn from_slice(ctx: &Arc<GpuContext>, values: &[f32]) -> Result<GpuStorage> {
        let buffer = ctx.upload(values)?;
        Ok(GpuStorage {
            ctx: ctx.clone(),
            buffer: Some(buffer),
            len: values.len(),
        })
    }

    /// `len` copies of `value`, written by a kernel (no host transfer).
    pub fn full(ctx: &Arc<GpuContext>, len: usize, value: f32) -> Result<GpuStorage> {
        let out = GpuStorage::uninit(ctx, len)?;
        out.fill(value)?;
        Ok(out)
    }

    /// A buffer for a kernel's output; its contents are undefined until a kernel writes it.
    pub(crate) fn uninit(ctx: &Arc<GpuContext>, len: usize) -> Result<GpuStorage> {
        let buffer = ctx.alloc(len, FirstWrite::Command)?;
        Ok(GpuStorage {
            ctx: ctx.clone(),
            buffer: Some(buffer),
            len,
        })
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The context (device) holding the values.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Copies the values to the host, submitting pending work and waiting for it.
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        self.ctx.read(self.buffer(), self.len)
    }

    /// The device buffer (at least `len` floats; the pool may hand out more).
    pub(crate) fn buffer(&self) -> &wgpu::Buffer {
        // Invariant: `buffer` is only taken in Drop.
        self.buffer
            .as_ref()
            .expect("GpuStorage buffer is present until drop")
    }

    /// Fails unless `other` lives on the same context (operands of one kernel).
    pub(crate) fn same_context(&self, other: &GpuStorage, op: &'static str) -> Result<()> {
        if Arc::ptr_eq(&self.ctx, &other.ctx) {
            Ok(())
        } else {
            Err(Error::DeviceMismatch {
                op,
                lhs: self.ctx.describe(),
                rhs: format!("another context on {}", other.ctx.describe()),
            })
        }
    }
}

/// Drops unit axes and merges neighbours that are contiguous in every operand, so the
/// kernels' index decomposition does as few divisions as possible.
pub(crate) fn merge_axes(shape: &[usize], strides: &[&[usize]]) -> (Vec<usize>, Vec<Vec<usize>>) {
    let mut out_shape: Vec<usize> = Vec::new();
    let mut out_strides: Vec<Vec<usize>> = vec![Vec::new(); strides.len()];
    for (axis, &dim) in shape.iter().enumerate() {
        if dim == 1 {
            continue;
        }
        let mergeable = !out_shape.is_empty()
            && strides
                .iter()
                .zip(&out_strides)
                .all(|(s, o)| o[o.len() - 1] == s[axis] * dim);
        if mergeable {
            let last = out_shape.len() - 1;
            out_shape[last] *= dim;
            for (s, o) in strides.iter().zip(out_strides.iter_mut()) {
                o[last] = s[axis];
            }
        } else {
            out_shape.push(dim);
            for (s, o) in strides.iter().zip(out_strides.iter_mut()) {
                o.push(s[axis]);
            }
        }
    }
    (out_shape, out_strides)
}

/// Largest element index a strided walk of `shape` reaches (`None` when empty).
pub(crate) fn max_index(shape: &[usize], strides: &[usize], offset: usize) -> Option<usize> {
    if shape.contains(&0) {
        return None;
    }
    Some(
        offset
            + shape
                .iter()
                .zip(strides)
                .map(|(&d, &s)| (d - 1) * s)
                .sum::<usize>(),
    )
}
