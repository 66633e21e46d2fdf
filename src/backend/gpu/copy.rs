//! Launchers of shaders/copy.wgsl: strided gathers, blocks written or added in place,
//! and column concatenation (one block per part).

use super::context::grid_2d;
use super::params::{axes, word, BlockParams, GatherParams, MAX_KERNEL_RANK};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::{max_index, merge_axes, GpuStorage};
use crate::backend::ops::{BlockCopy, StridedLayout};
use crate::error::{Error, Result};
use std::sync::Arc;

/// Threads per workgroup (`WG` in the shader).
const WG: usize = 256;

fn gather_key() -> KernelKey {
    KernelKey {
        shader: Shader::Copy,
        entry: "gather",
        spec: Specialisation::none()
            .flag("GATHER", true)
            .flag("BLOCK", false)
            .flag("ADD", false),
    }
}

fn block_key(add: bool) -> KernelKey {
    KernelKey {
        shader: Shader::Copy,
        entry: "copy_block",
        spec: Specialisation::none()
            .flag("GATHER", false)
            .flag("BLOCK", true)
            .flag("ADD", add),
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
            &gather_key(),
            &params,
            &[self.buffer(), out.buffer()],
            grid_2d(len.div_ceil(WG))?,
        )?;
        Ok(out)
    }

    /// Writes (or adds) the block `block` of `src` into this buffer in place.
    pub fn copy_block_into(&mut self, src: &GpuStorage, block: &BlockCopy) -> Result<()> {
        self.same_context(src, "block copy")?;
        block.check(src.len(), self.len())?;
        self.write_block(src, block)
    }

    /// [`GpuStorage::copy_block_into`] after its checks, also used to fill a fresh
    /// output (which is only written through `&self`, never read before).
    fn write_block(&self, src: &GpuStorage, block: &BlockCopy) -> Result<()> {
        let len = block.rows * block.cols;
        if len == 0 {
            return Ok(());
        }
        let ctx = self.context();
        let one_run =
            block.rows == 1 || (block.src_stride == block.cols && block.dst_stride == block.cols);
        if one_run && !block.add {
            // One contiguous run on both sides: a plain buffer copy.
            return ctx.copy(
                src.buffer(),
                block.src_offset,
                self.buffer(),
                block.dst_offset,
                len,
            );
        }
        let params = BlockParams {
            rows: word("block rows", block.rows)?,
            cols: word("block columns", block.cols)?,
            src_offset: word("source offset", block.src_offset)?,
            src_stride: word("source stride", block.src_stride)?,
            dst_offset: word("destination offset", block.dst_offset)?,
            dst_stride: word("destination stride", block.dst_stride)?,
            ..Default::default()
        };
        ctx.dispatch(
            &block_key(block.add),
            &params,
            &[src.buffer(), self.buffer()],
            grid_2d(len.div_ceil(WG))?,
        )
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
            out.write_block(
                part,
                &BlockCopy {
                    rows,
                    cols: *cols,
                    src_offset: 0,
                    src_stride: *cols,
                    dst_offset: col_offset,
                    dst_stride: total,
                    add: false,
                },
            )?;
            col_offset += cols;
        }
        Ok(out)
    }
}
