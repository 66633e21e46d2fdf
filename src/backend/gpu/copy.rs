//! Launchers of shaders/copy.wgsl: strided gathers and column concatenation.

use super::context::grid_2d;
use super::params::{axes, word, CatParams, GatherParams, MAX_KERNEL_RANK};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::{max_index, merge_axes, GpuStorage};
use crate::backend::ops::StridedLayout;
use crate::error::{Error, Result};
use std::sync::Arc;

/// Threads per workgroup (`WG` in the shader).
const WG: usize = 256;

fn key(entry: &'static str, gather: bool) -> KernelKey {
    KernelKey {
        shader: Shader::Copy,
        entry,
        spec: Specialisation::none()
            .flag("GATHER", gather)
            .flag("CAT", !gather),
    }
}

impl GpuStorage {
    /// Gathers a strided view into a new contiguous buffer.
    pub fn copy_strided(&self, layout: &StridedLayout) -> Result<GpuStorage> {
        if layout.strides.len() != layout.shape.len() {
            return Err(Error::invalid(
                "copy_strided layout",
                format!(
                    "{} strides for a shape of rank {}",
                    layout.strides.len(),
                    layout.shape.len()
                ),
            ));
        }
        let len: usize = layout.shape.iter().product();
        if let Some(top) = max_index(&layout.shape, &layout.strides, layout.offset) {
            if top >= self.len() {
                return Err(Error::invalid(
                    "copy_strided layout",
                    format!(
                        "shape {:?}, strides {:?}, offset {} reach element {top} of {}",
                        layout.shape,
                        layout.strides,
                        layout.offset,
                        self.len()
                    ),
                ));
            }
        }
        let out = GpuStorage::uninit(self.context(), len)?;
        if len == 0 {
            return Ok(out);
        }
        let (shape, strides) = merge_axes(&layout.shape, &[&layout.strides]);
        if shape.len() == 1 && strides[0][0] == 1 {
            // A contiguous window: a plain buffer copy.
            self.context()
                .copy(self.buffer(), layout.offset, out.buffer(), 0, len)?;
            return Ok(out);
        }
        if shape.is_empty() {
            self.context()
                .copy(self.buffer(), layout.offset, out.buffer(), 0, 1)?;
            return Ok(out);
        }
        if shape.len() > MAX_KERNEL_RANK {
            return Err(Error::invalid(
                "copy_strided layout",
                format!(
                    "{} axes remain after merging (shape {:?}); the GPU kernel takes at most {MAX_KERNEL_RANK}",
                    shape.len(),
                    layout.shape
                ),
            ));
        }
        let params = GatherParams {
            len: word("len", len)?,
            rank: word("rank", shape.len())?,
            offset: word("offset", layout.offset)?,
            shape: axes("shape", &shape)?,
            strides: axes("stride", &strides[0])?,
            ..Default::default()
        };
        self.context().dispatch(
            &key("gather", true),
            &params,
            &[self.buffer(), out.buffer()],
            grid_2d(len.div_ceil(WG))?,
        )?;
        Ok(out)
    }

    /// Places `[rows, cols_i]` blocks side by side into `[rows, sum cols_i]`.
    pub fn cat_columns(parts: &[(&GpuStorage, usize)], rows: usize) -> Result<GpuStorage> {
        let (first, _) = parts
            .first()
            .ok_or_else(|| Error::invalid("cat", "no tensors to concatenate"))?;
        let ctx: &Arc<_> = first.context();
        let total: usize = parts.iter().map(|(_, c)| c).sum();
        for (i, (part, cols)) in parts.iter().enumerate() {
            first.same_context(part, "cat")?;
            if part.len() != rows * cols {
                return Err(Error::invalid(
                    "cat",
                    format!(
                        "part {i} holds {} values, not {rows} rows x {cols} columns",
                        part.len()
                    ),
                ));
            }
        }
        let out = GpuStorage::uninit(ctx, rows * total)?;
        let mut col_offset = 0;
        for (part, cols) in parts {
            if rows == 1 || parts.len() == 1 {
                // Each block is one contiguous run of the output.
                ctx.copy(part.buffer(), 0, out.buffer(), col_offset, rows * cols)?;
            } else if rows * cols > 0 {
                let params = CatParams {
                    rows: word("rows", rows)?,
                    cols: word("cols", *cols)?,
                    total: word("total cols", total)?,
                    col_offset: word("column offset", col_offset)?,
                };
                ctx.dispatch(
                    &key("cat_block", false),
                    &params,
                    &[part.buffer(), out.buffer()],
                    grid_2d((rows * cols).div_ceil(WG))?,
                )?;
            }
            col_offset += cols;
        }
        Ok(out)
    }
}
