//! Launcher of shaders/reduce.wgsl: reductions of the middle axis of `[outer, len, inner]`.

use super::context::grid_2d;
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::{GpuStorage, Params};
use crate::backend::ops::{ReduceDims, ReduceOp};
use crate::error::{Error, Result};

/// Outputs along `inner` covered by one workgroup of the COLS kernel (`CX` in the shader).
const COLS_PER_GROUP: usize = 32;

impl GpuStorage {
    /// Reduces the middle axis of `[outer, len, inner]` to `[outer, inner]`.
    pub fn reduce(&self, op: ReduceOp, dims: ReduceDims) -> Result<GpuStorage> {
        let ReduceDims { outer, len, inner } = dims;
        if outer * len * inner != self.len() {
            return Err(Error::invalid(
                "reduce",
                format!(
                    "dims [{outer}, {len}, {inner}] do not cover the {} values held",
                    self.len()
                ),
            ));
        }
        let out = GpuStorage::uninit(self.context(), outer * inner)?;
        if outer * inner == 0 {
            return Ok(out);
        }
        let code = match op {
            ReduceOp::Sum => 0,
            ReduceOp::Max => 1,
            ReduceOp::Min => 2,
        };
        let params = Params::new()
            .u32("outer", outer)?
            .u32("len", len)?
            .u32("inner", inner)?
            .u32("op", code)?
            .bytes();
        let rows = inner == 1;
        let (entry, groups) = if rows {
            ("reduce_rows", outer)
        } else {
            ("reduce_cols", outer * inner.div_ceil(COLS_PER_GROUP))
        };
        let key = KernelKey {
            shader: Shader::Reduce,
            entry,
            spec: Specialisation::none()
                .flag("ROWS", rows)
                .flag("COLS", !rows),
        };
        self.context().dispatch(
            &key,
            &params,
            &[self.buffer(), out.buffer()],
            grid_2d(groups)?,
        )?;
        Ok(out)
    }
}
