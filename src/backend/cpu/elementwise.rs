//! Element-wise unary and broadcast binary ops on the CPU.
//!
//! Each op's definition comes from the op table through [`UnaryOp::with_fn`] /
//! [`BinaryOp::with_fn`], which match the op once and run the kernel below with the
//! definition as a concrete closure: every op gets its own copy of each loop with its
//! arithmetic inlined, which the compiler vectorises (see [`super::simd`]), and every
//! layout path of an op computes the same expression, so the same bits.

use super::simd::{map1, map1_serial, map2, map2_serial};
use super::{is_dense, pool, CpuStorage, PARALLEL_THRESHOLD};
use crate::backend::ops::{BinaryOp, BroadcastLayout, UnaryOp, WithBinaryFn, WithUnaryFn};
use rayon::prelude::*;

/// `dst[i] = f(src[i])`, every element written.
struct UnaryInto<'a> {
    dst: &'a mut [f32],
    src: &'a [f32],
}

impl WithUnaryFn for UnaryInto<'_> {
    type Output = ();
    fn run<F: Fn(f32) -> f32 + Copy + Send + Sync>(self, f: F) {
        map1(self.dst, self.src, f);
    }
}

/// A broadcast binary op over `layout`.
struct BinaryOver<'a> {
    a: &'a [f32],
    b: &'a [f32],
    layout: &'a BroadcastLayout,
}

impl WithBinaryFn for BinaryOver<'_> {
    type Output = Vec<f32>;
    fn run<F: Fn(f32, f32) -> f32 + Copy + Send + Sync>(self, f: F) -> Vec<f32> {
        binary_with(self.a, self.b, self.layout, f)
    }
}

/// `acc[i] += b[i]` on the calling thread.
fn add_assign_serial(acc: &mut [f32], b: &[f32]) {
    super::simd::update1_serial(acc, b, |x, y| x + y);
}

/// `f(a, b)` with `a` and `b` broadcast to `layout.out_shape`.
fn binary_with<F: Fn(f32, f32) -> f32 + Copy + Send + Sync>(
    a: &[f32],
    b: &[f32],
    layout: &BroadcastLayout,
    f: F,
) -> Vec<f32> {
    let len = layout.len();
    let mut out = pool::buffer(len);
    if len == 0 {
        return out;
    }
    let shape = &layout.out_shape;
    let a_dense = is_dense(shape, &layout.lhs_strides) && a.len() == len;
    let b_dense = is_dense(shape, &layout.rhs_strides) && b.len() == len;
    if a_dense && b_dense {
        map2(&mut out, a, b, f);
        return out;
    }
    // General case: walk rows of the last axis, computing each row's base offsets once;
    // rows whose operands are contiguous or repeated (bias adds, per-row scales) run
    // the vectorised slice loops.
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
        let n = dst.len();
        match (sa, sb) {
            (1, 1) => map2_serial(dst, &a[oa..oa + n], &b[ob..ob + n], f),
            (1, 0) => {
                let y = b[ob];
                map1_serial(
                    dst,
                    &a[oa..oa + n],
                    #[inline(always)]
                    move |x| f(x, y),
                );
            }
            (0, 1) => {
                let x = a[oa];
                map1_serial(
                    dst,
                    &b[ob..ob + n],
                    #[inline(always)]
                    move |y| f(x, y),
                );
            }
            _ => {
                for (j, d) in dst.iter_mut().enumerate() {
                    *d = f(a[oa + j * sa], b[ob + j * sb]);
                }
            }
        }
    };
    if len >= PARALLEL_THRESHOLD {
        // Several rows per task when rows are short (a rayon task costs ~µs).
        let rows_per_task = (PARALLEL_THRESHOLD / 4 / inner.max(1)).max(1);
        out.par_chunks_mut(inner * rows_per_task)
            .enumerate()
            .for_each(|(t, block)| {
                for (r, d) in block.chunks_mut(inner).enumerate() {
                    fill_row(t * rows_per_task + r, d);
                }
            });
    } else {
        for (r, d) in out.chunks_mut(inner).enumerate() {
            fill_row(r, d);
        }
    }
    out
}

impl CpuStorage {
    /// `self += rhs` element-wise (same length), in place.
    pub(crate) fn add_assign(&mut self, rhs: &CpuStorage) {
        let (acc, r) = (self.as_mut_slice(), rhs.as_slice());
        if acc.len() >= PARALLEL_THRESHOLD {
            acc.par_chunks_mut(1 << 14)
                .zip(r.par_chunks(1 << 14))
                .for_each(|(a, b)| add_assign_serial(a, b));
        } else {
            add_assign_serial(acc, r);
        }
    }

    /// Applies `op` to every element.
    pub fn unary(&self, op: UnaryOp) -> CpuStorage {
        let src = self.as_slice();
        let mut out = pool::buffer(src.len());
        op.with_fn(UnaryInto { dst: &mut out, src });
        CpuStorage::from_vec(out)
    }

    /// Applies `op` to `self` and `rhs` broadcast to `layout.out_shape`.
    pub fn binary(&self, rhs: &CpuStorage, op: BinaryOp, layout: &BroadcastLayout) -> CpuStorage {
        CpuStorage::from_vec(op.with_fn(BinaryOver {
            a: self.as_slice(),
            b: rhs.as_slice(),
            layout,
        }))
    }
}
