//! Element-wise unary and broadcast binary ops on the CPU.
//!
//! Each op is matched once, outside its loop, so every arm is a tight loop the compiler
//! vectorises (see [`super::simd`]); exp-based ops use the vectorisable forms of
//! [`super::fast_math`], the rest the definitions of [`crate::backend::ops`].

use super::fast_math;
use super::simd::{map1, map1_serial, map2, map2_serial};
use super::{is_dense, pool, CpuStorage, PARALLEL_THRESHOLD};
use crate::backend::ops::{binary_scalar, unary_scalar, BinaryOp, BroadcastLayout, UnaryOp};
use rayon::prelude::*;

/// `dst[i] = op(src[i])`, every element written.
fn unary_into(dst: &mut [f32], src: &[f32], op: UnaryOp) {
    match op {
        UnaryOp::Neg => map1(dst, src, |x| -x),
        UnaryOp::Exp => map1(dst, src, fast_math::exp),
        UnaryOp::Sqrt => map1(dst, src, f32::sqrt),
        UnaryOp::Tanh => map1(dst, src, fast_math::tanh),
        UnaryOp::Sigmoid => map1(dst, src, fast_math::sigmoid),
        UnaryOp::Relu => map1(dst, src, |x| x.max(0.0)),
        UnaryOp::Gelu => map1(dst, src, fast_math::gelu),
        UnaryOp::GeluGrad => map1(dst, src, fast_math::gelu_grad),
        UnaryOp::Recip => map1(dst, src, |x| 1.0 / x),
        UnaryOp::Square => map1(dst, src, |x| x * x),
        UnaryOp::Abs => map1(dst, src, f32::abs),
        UnaryOp::AddScalar(c) => map1(dst, src, move |x| x + c),
        UnaryOp::MulScalar(c) => map1(dst, src, move |x| x * c),
        // Rare or call-bound (ln, powf, step, sign): the scalar definitions.
        other => map1(dst, src, move |x| unary_scalar(other, x)),
    }
}

/// `acc[i] += b[i]` on the calling thread.
fn add_assign_serial(acc: &mut [f32], b: &[f32]) {
    super::simd::update1_serial(acc, b, |x, y| x + y);
}

/// `dst[i] = op(a[i], b[i])` on the calling thread.
fn binary_slices(dst: &mut [f32], a: &[f32], b: &[f32], op: BinaryOp) {
    match op {
        BinaryOp::Add => map2_serial(dst, a, b, |x, y| x + y),
        BinaryOp::Sub => map2_serial(dst, a, b, |x, y| x - y),
        BinaryOp::Mul => map2_serial(dst, a, b, |x, y| x * y),
        BinaryOp::Div => map2_serial(dst, a, b, |x, y| x / y),
        BinaryOp::GeluBackward => map2_serial(dst, a, b, |g, x| g * fast_math::gelu_grad(x)),
        other => map2_serial(dst, a, b, move |x, y| binary_scalar(other, x, y)),
    }
}

/// `dst[i] = op(a[i], b)` on the calling thread.
fn binary_scalar_rhs(dst: &mut [f32], a: &[f32], b: f32, op: BinaryOp) {
    match op {
        BinaryOp::Add => map1_serial(dst, a, |x| x + b),
        BinaryOp::Sub => map1_serial(dst, a, |x| x - b),
        BinaryOp::Mul => map1_serial(dst, a, |x| x * b),
        BinaryOp::Div => map1_serial(dst, a, |x| x / b),
        other => map1_serial(dst, a, move |x| binary_scalar(other, x, b)),
    }
}

/// `dst[i] = op(a, b[i])` on the calling thread.
fn binary_scalar_lhs(dst: &mut [f32], a: f32, b: &[f32], op: BinaryOp) {
    match op {
        BinaryOp::Add => map1_serial(dst, b, |y| a + y),
        BinaryOp::Sub => map1_serial(dst, b, |y| a - y),
        BinaryOp::Mul => map1_serial(dst, b, |y| a * y),
        BinaryOp::Div => map1_serial(dst, b, |y| a / y),
        other => map1_serial(dst, b, move |y| binary_scalar(other, a, y)),
    }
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
        unary_into(&mut out, src, op);
        CpuStorage::from_vec(out)
    }

    /// Applies `op` to `self` and `rhs` broadcast to `layout.out_shape`.
    pub fn binary(&self, rhs: &CpuStorage, op: BinaryOp, layout: &BroadcastLayout) -> CpuStorage {
        let len = layout.len();
        let mut out = pool::buffer(len);
        if len == 0 {
            return CpuStorage::from_vec(out);
        }
        let (a, b) = (self.as_slice(), rhs.as_slice());
        let shape = &layout.out_shape;
        let a_dense = is_dense(shape, &layout.lhs_strides) && a.len() == len;
        let b_dense = is_dense(shape, &layout.rhs_strides) && b.len() == len;
        if a_dense && b_dense {
            match op {
                BinaryOp::Add => map2(&mut out, a, b, |x, y| x + y),
                BinaryOp::Sub => map2(&mut out, a, b, |x, y| x - y),
                BinaryOp::Mul => map2(&mut out, a, b, |x, y| x * y),
                BinaryOp::Div => map2(&mut out, a, b, |x, y| x / y),
                BinaryOp::GeluBackward => map2(&mut out, a, b, |g, x| g * fast_math::gelu_grad(x)),
                other => map2(&mut out, a, b, move |x, y| binary_scalar(other, x, y)),
            }
            return CpuStorage::from_vec(out);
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
                (1, 1) => binary_slices(dst, &a[oa..oa + n], &b[ob..ob + n], op),
                (1, 0) => binary_scalar_rhs(dst, &a[oa..oa + n], b[ob], op),
                (0, 1) => binary_scalar_lhs(dst, a[oa], &b[ob..ob + n], op),
                _ => {
                    for (j, d) in dst.iter_mut().enumerate() {
                        *d = binary_scalar(op, a[oa + j * sa], b[ob + j * sb]);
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
        CpuStorage::from_vec(out)
    }
}
