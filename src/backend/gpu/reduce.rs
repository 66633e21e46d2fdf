//! Launcher of shaders/reduce.wgsl: reductions of the middle axis of `[outer, len, inner]`.

use super::context::grid_2d;
use super::params::{word, ReduceParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::backend::ops::{ReduceDims, ReduceOp};
use crate::error::{Error, Result};

/// Outputs along `inner` covered by one workgroup of the COLS kernel (`CX` in the shader).
const COLS_PER_GROUP: usize = 32;

/// Rows longer than this are split into segments when there are few rows, so that a long
/// reduction (a loss over a whole batch) spreads over many workgroups instead of one.
const SPLIT_LEN: usize = 16_384;

/// Elements per segment of a split row.
const SEGMENT_LEN: usize = 4096;

/// Rows at or above this count already fill the GPU; they are never split.
const SPLIT_MAX_ROWS: usize = 256;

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
        if outer * inner == 0 {
            return GpuStorage::uninit(self.context(), 0);
        }
        let rows = inner == 1;
        let segs = if rows && len > SPLIT_LEN && outer < SPLIT_MAX_ROWS {
            len.div_ceil(SEGMENT_LEN)
        } else {
            1
        };
        let seg_len = len.div_ceil(segs).max(1);
        let params = ReduceParams {
            outer: word("outer", outer)?,
            len: word("len", len)?,
            inner: word("inner", inner)?,
            op: op.code(),
            seg_len: word("segment length", seg_len)?,
            segs: word("segments", segs)?,
            ..Default::default()
        };
        // With segments the first pass writes [outer, segs] partials, reduced again below.
        let out = GpuStorage::uninit(self.context(), outer * inner * segs)?;
        let (entry, groups) = if rows {
            ("reduce_rows", outer * segs)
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
        if segs > 1 {
            // Sum, max and min are associative, and max/min NaN propagation survives.
            return out.reduce(
                op,
                ReduceDims {
                    outer,
                    len: segs,
                    inner: 1,
                },
            );
        }
        Ok(out)
    }
}
