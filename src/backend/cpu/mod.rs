//! The CPU backend: the reference implementation of every op and the CI fallback.
//!
//! Element-wise ops and reductions split across rayon threads once a tensor is large
//! enough to amortise the fork; matmul calls the `gemm` crate (AVX-512 kernels with
//! rayon), chosen over matrixmultiply by the measurements in DESIGN.md and benches/.

mod adam;
mod attention;
pub(crate) mod decode;
mod eigh;
mod elementwise;
#[cfg(test)]
mod elementwise_bits;
pub(crate) mod fast_math;
mod layer_norm;
mod lockstep;
mod matmul;
pub(crate) mod pool;
mod row_independent;
mod rows;
mod sample;
pub(crate) mod simd;
mod team_backoff;
mod vecmat;

pub use adam::adam_element;
pub use eigh::{jacobi_eigh, JACOBI_REL_TOL};
pub use row_independent::row_independent;

use super::ops::{BlockCopy, StridedLayout};

/// Below this many elements an op runs on the calling thread (a rayon fork costs ~µs).
pub(crate) const PARALLEL_THRESHOLD: usize = 1 << 15;

/// Dense f32 values in host memory (large buffers return to the recycling pool, `pool.rs`, when dropped).
#[derive(Debug, PartialEq)]
pub struct CpuStorage {
    data: Vec<f32>,
}

impl Clone for CpuStorage {
    fn clone(&self) -> Self {
        let mut data = pool::buffer(self.data.len());
        data.copy_from_slice(&self.data);
        CpuStorage { data }
    }
}

impl Drop for CpuStorage {
    fn drop(&mut self) {
        pool::recycle(std::mem::take(&mut self.data));
    }
}

impl CpuStorage {
    /// Wraps host values.
    pub fn from_vec(data: Vec<f32>) -> Self {
        Self { data }
    }

    /// `len` copies of `value`.
    pub fn full(len: usize, value: f32) -> Self {
        let data = if value == 0.0 && value.is_sign_positive() {
            pool::zeroed(len)
        } else {
            let mut data = pool::buffer(len);
            data.fill(value);
            data
        };
        Self { data }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The values.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Takes the values out.
    pub fn into_vec(mut self) -> Vec<f32> {
        std::mem::take(&mut self.data)
    }

    /// The values, writable.
    pub(crate) fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Gathers a strided view into a contiguous buffer.
    pub fn copy_strided(&self, layout: &StridedLayout) -> CpuStorage {
        let len: usize = layout.shape.iter().product();
        // Every element is written below.
        let mut out = pool::buffer(len);
        if len == 0 {
            return CpuStorage::from_vec(out);
        }
        let rank = layout.shape.len();
        if rank == 0 {
            out[0] = self.data[layout.offset];
            return CpuStorage::from_vec(out);
        }
        let inner = layout.shape[rank - 1];
        let inner_stride = layout.strides[rank - 1];
        let src = &self.data;
        let fill_row = |row: usize, dst: &mut [f32]| {
            // Offset of this row's first element: decompose the row index over the outer axes.
            let mut rem = row;
            let mut base = layout.offset;
            for axis in (0..rank - 1).rev() {
                let dim = layout.shape[axis];
                base += (rem % dim) * layout.strides[axis];
                rem /= dim;
            }
            if inner_stride == 1 {
                dst.copy_from_slice(&src[base..base + inner]);
            } else {
                for (j, d) in dst.iter_mut().enumerate() {
                    *d = src[base + j * inner_stride];
                }
            }
        };
        if len >= PARALLEL_THRESHOLD {
            use rayon::prelude::*;
            out.par_chunks_mut(inner)
                .enumerate()
                .for_each(|(row, dst)| fill_row(row, dst));
        } else {
            for (row, dst) in out.chunks_mut(inner).enumerate() {
                fill_row(row, dst);
            }
        }
        CpuStorage::from_vec(out)
    }

    /// Places `[rows, cols_i]` blocks side by side.
    pub fn cat_columns(parts: &[(&CpuStorage, usize)], rows: usize) -> CpuStorage {
        let total: usize = parts.iter().map(|(_, c)| c).sum();
        let mut out = pool::buffer(rows * total);
        if total > 0 {
            for (r, dst) in out.chunks_mut(total).enumerate() {
                let mut start = 0;
                for (part, cols) in parts {
                    dst[start..start + cols].copy_from_slice(&part.data[r * cols..(r + 1) * cols]);
                    start += cols;
                }
            }
        }
        CpuStorage::from_vec(out)
    }

    /// Writes (or adds) the block `block` of `src` into this buffer in place; the caller
    /// has checked it with [`BlockCopy::check`].
    pub fn copy_block_into(&mut self, src: &CpuStorage, block: &BlockCopy) {
        if block.rows == 0 || block.cols == 0 {
            return;
        }
        let whole = block.rows == 1
            && block.src_offset == 0
            && block.dst_offset == 0
            && block.cols == self.len()
            && block.cols == src.len();
        if block.add && whole {
            // A whole-buffer running sum: the vectorised, parallel add.
            self.add_assign(src);
            return;
        }
        let (dst, src) = (self.as_mut_slice(), src.as_slice());
        for r in 0..block.rows {
            let from = &src[block.src_offset + r * block.src_stride..][..block.cols];
            let to = &mut dst[block.dst_offset + r * block.dst_stride..][..block.cols];
            if block.add {
                to.iter_mut().zip(from).for_each(|(a, b)| *a += b);
            } else {
                to.copy_from_slice(from);
            }
        }
    }
}

/// Whether a broadcast operand reads its buffer in plain order (no repetition, no gaps).
pub(crate) fn is_dense(layout_shape: &[usize], strides: &[usize]) -> bool {
    let mut expected = 1;
    for (&dim, &stride) in layout_shape.iter().zip(strides).rev() {
        if dim != 1 && stride != expected {
            return false;
        }
        expected *= dim;
    }
    true
}
