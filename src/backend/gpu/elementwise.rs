//! Launchers of shaders/elementwise.wgsl: unary ops, broadcast binary ops and fill. The
//! op code and parameter come from the op table, like the shader's switch cases.

use super::context::grid_2d;
use super::params::{
    axes, word, BcastParams, DenseParams, FillParams, UnaryParams, MAX_KERNEL_RANK,
};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::{max_index, merge_axes, GpuStorage};
use crate::backend::ops::{BinaryOp, BroadcastLayout, UnaryOp};
use crate::error::{Error, Result};

/// Threads per workgroup of every element-wise kernel (`WG` in the shader).
const WG: usize = 256;

/// The kernel of elementwise.wgsl selected by `flag`.
fn key(entry: &'static str, flag: &'static str) -> KernelKey {
    let mut spec = Specialisation::none();
    for f in ["UNARY", "BINARY_DENSE", "BINARY_BCAST", "FILL"] {
        spec = spec.flag(f, f == flag);
    }
    KernelKey {
        shader: Shader::Elementwise,
        entry,
        spec,
    }
}

impl GpuStorage {
    /// Applies `op` to every element.
    pub fn unary(&self, op: UnaryOp) -> Result<GpuStorage> {
        let out = GpuStorage::uninit(self.context(), self.len())?;
        let params = UnaryParams {
            len: word("len", self.len())?,
            op: op.code(),
            c: op.param(),
            ..Default::default()
        };
        self.context().dispatch(
            &key("unary_op", "UNARY"),
            &params,
            &[self.buffer(), out.buffer()],
            grid_2d(self.len().div_ceil(WG))?,
        )?;
        Ok(out)
    }

    /// Applies `op` to `self` and `rhs` broadcast to `layout.out_shape`.
    pub fn binary(
        &self,
        rhs: &GpuStorage,
        op: BinaryOp,
        layout: &BroadcastLayout,
    ) -> Result<GpuStorage> {
        self.same_context(rhs, "binary op")?;
        let len = layout.len();
        let rank = layout.out_shape.len();
        if layout.lhs_strides.len() != rank || layout.rhs_strides.len() != rank {
            return Err(Error::invalid(
                "binary op layout",
                format!(
                    "stride ranks {} and {} differ from the output rank {rank}",
                    layout.lhs_strides.len(),
                    layout.rhs_strides.len()
                ),
            ));
        }
        for (name, strides, held) in [
            ("lhs", &layout.lhs_strides, self.len()),
            ("rhs", &layout.rhs_strides, rhs.len()),
        ] {
            if let Some(top) = max_index(&layout.out_shape, strides, 0) {
                if top >= held {
                    return Err(Error::invalid(
                        "binary op layout",
                        format!(
                            "{name} strides {strides:?} over shape {:?} reach element {top} of {held}",
                            layout.out_shape
                        ),
                    ));
                }
            }
        }
        let out = GpuStorage::uninit(self.context(), len)?;
        if len == 0 {
            return Ok(out);
        }
        let (shape, strides) = merge_axes(
            &layout.out_shape,
            &[&layout.lhs_strides, &layout.rhs_strides],
        );
        let code = op.code();
        let grid = grid_2d(len.div_ceil(WG))?;
        let dense = |s: &[usize]| shape.len() <= 1 && s.first().is_none_or(|&x| x == 1);
        if dense(&strides[0]) && dense(&strides[1]) && self.len() == len && rhs.len() == len {
            let params = DenseParams {
                len: word("len", len)?,
                op: code,
                ..Default::default()
            };
            self.context().dispatch(
                &key("binary_dense", "BINARY_DENSE"),
                &params,
                &[self.buffer(), rhs.buffer(), out.buffer()],
                grid,
            )?;
            return Ok(out);
        }
        if shape.len() > MAX_KERNEL_RANK {
            return Err(Error::invalid(
                "binary op layout",
                format!(
                    "{} axes remain after merging (shape {:?}); the GPU kernel takes at most {MAX_KERNEL_RANK}",
                    shape.len(),
                    layout.out_shape
                ),
            ));
        }
        let params = BcastParams {
            len: word("len", len)?,
            op: code,
            rank: word("rank", shape.len())?,
            shape: axes("shape", &shape)?,
            sa: axes("lhs stride", &strides[0])?,
            sb: axes("rhs stride", &strides[1])?,
            ..Default::default()
        };
        self.context().dispatch(
            &key("binary_bcast", "BINARY_BCAST"),
            &params,
            &[self.buffer(), rhs.buffer(), out.buffer()],
            grid,
        )?;
        Ok(out)
    }

    /// Overwrites every element with `value`.
    pub(crate) fn fill(&self, value: f32) -> Result<()> {
        let params = FillParams {
            len: word("len", self.len())?,
            value,
            ..Default::default()
        };
        self.context().dispatch(
            &key("fill", "FILL"),
            &params,
            &[self.buffer()],
            grid_2d(self.len().div_ceil(WG))?,
        )
    }
}
