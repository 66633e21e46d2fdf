//! Element-wise unary and broadcast binary ops on the CPU.

use super::{is_dense, CpuStorage, PARALLEL_THRESHOLD};
use crate::backend::ops::{binary_scalar, unary_scalar, BinaryOp, BroadcastLayout, UnaryOp};
use rayon::prelude::*;

/// Rows handed to one rayon task in element-wise loops.
const CHUNK: usize = 1 << 14;

impl CpuStorage {
    /// Applies `op` to every element.
    pub fn unary(&self, op: UnaryOp) -> CpuStorage {
        let src = self.as_slice();
        let mut out = vec![0.0f32; src.len()];
        let apply = |dst: &mut [f32], src: &[f32]| {
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = unary_scalar(op, s);
            }
        };
        if src.len() >= PARALLEL_THRESHOLD {
            out.par_chunks_mut(CHUNK)
                .zip(src.par_chunks(CHUNK))
                .for_each(|(d, s)| apply(d, s));
        } else {
            apply(&mut out, src);
        }
        CpuStorage::from_vec(out)
    }

    /// Applies `op` to `self` and `rhs` broadcast to `layout.out_shape`.
    pub fn binary(&self, rhs: &CpuStorage, op: BinaryOp, layout: &BroadcastLayout) -> CpuStorage {
        let len = layout.len();
        let mut out = vec![0.0f32; len];
        if len == 0 {
            return CpuStorage::from_vec(out);
        }
        let (a, b) = (self.as_slice(), rhs.as_slice());
        let shape = &layout.out_shape;
        let a_dense = is_dense(shape, &layout.lhs_strides) && a.len() == len;
        let b_dense = is_dense(shape, &layout.rhs_strides) && b.len() == len;
        if a_dense && b_dense {
            let apply = |(d, (x, y)): (&mut [f32], (&[f32], &[f32]))| {
                for ((d, &x), &y) in d.iter_mut().zip(x).zip(y) {
                    *d = binary_scalar(op, x, y);
                }
            };
            if len >= PARALLEL_THRESHOLD {
                out.par_chunks_mut(CHUNK)
                    .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
                    .for_each(apply);
            } else {
                apply((&mut out, (a, b)));
            }
            return CpuStorage::from_vec(out);
        }
        // General case: walk rows of the last axis, computing each row's base offsets once.
        let rank = shape.len();
        let inner = if rank == 0 { 1 } else { shape[rank - 1] };
        let (sa, sb) = if rank == 0 {
            (0, 0)
        } else {
            (layout.lhs_strides[rank - 1], layout.rhs_strides[rank - 1])
        };
        let fill_row = |row: usize, dst: &mut [f32]| {
            let (mut oa, mut ob) = (0usize, 0usize);
            let mut rem = row;
            for axis in (0..rank.saturating_sub(1)).rev() {
                let dim = shape[axis];
                let i = rem % dim;
                rem /= dim;
                oa += i * layout.lhs_strides[axis];
                ob += i * layout.rhs_strides[axis];
            }
            for (j, d) in dst.iter_mut().enumerate() {
                *d = binary_scalar(op, a[oa + j * sa], b[ob + j * sb]);
            }
        };
        if len >= PARALLEL_THRESHOLD {
            out.par_chunks_mut(inner)
                .enumerate()
                .for_each(|(r, d)| fill_row(r, d));
        } else {
            for (r, d) in out.chunks_mut(inner).enumerate() {
                fill_row(r, d);
            }
        }
        CpuStorage::from_vec(out)
    }
}
