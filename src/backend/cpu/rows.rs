//! Row-wise ops on the CPU: axis reductions and softmax.

use super::{pool, CpuStorage, PARALLEL_THRESHOLD};
use crate::backend::ops::{ReduceDims, ReduceOp};
use rayon::prelude::*;

fn reduce_init(op: ReduceOp) -> f32 {
    match op {
        ReduceOp::Sum => 0.0,
        ReduceOp::Max => f32::NEG_INFINITY,
        ReduceOp::Min => f32::INFINITY,
    }
}

#[inline]
fn reduce_step(op: ReduceOp, acc: f32, x: f32) -> f32 {
    match op {
        ReduceOp::Sum => acc + x,
        // NaN propagates: a NaN input must not be hidden by max/min.
        ReduceOp::Max => {
            if x > acc || x.is_nan() {
                x
            } else {
                acc
            }
        }
        ReduceOp::Min => {
            if x < acc || x.is_nan() {
                x
            } else {
                acc
            }
        }
    }
}

/// Sum of a contiguous slice with 8 independent accumulators (vectorises, and the
/// pairwise-ish split keeps the rounding error of long sums small).
#[inline(always)]
pub(super) fn sum_contiguous(xs: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = xs.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i];
        }
    }
    let mut s = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
    for &x in tail {
        s += x;
    }
    s
}

impl CpuStorage {
    /// Reduces the middle axis of `[outer, len, inner]` to `[outer, inner]`.
    pub fn reduce(&self, op: ReduceOp, dims: ReduceDims) -> CpuStorage {
        let ReduceDims { outer, len, inner } = dims;
        let src = self.as_slice();
        let mut out = pool::buffer(outer * inner);
        out.fill(reduce_init(op));
        if out.is_empty() {
            // Nothing to reduce into (and chunks of `inner` = 0 elements are invalid).
            return CpuStorage::from_vec(out);
        }
        if inner == 1 {
            let one = |(o, dst): (usize, &mut f32)| {
                let row = &src[o * len..(o + 1) * len];
                *dst = match op {
                    ReduceOp::Sum => sum_contiguous(row),
                    _ => row
                        .iter()
                        .fold(reduce_init(op), |a, &x| reduce_step(op, a, x)),
                };
            };
            if outer > 1 && outer * len >= PARALLEL_THRESHOLD {
                out.par_iter_mut().enumerate().for_each(one);
            } else if outer == 1 && len >= PARALLEL_THRESHOLD && op == ReduceOp::Sum {
                // One long sum: partial sums in parallel, combined in a fixed order so the
                // result does not depend on how rayon scheduled the chunks.
                let partial: Vec<f32> = src.par_chunks(1 << 14).map(sum_contiguous).collect();
                out[0] = partial.iter().sum();
            } else {
                out.iter_mut().enumerate().for_each(one);
            }
        } else {
            let one = |(o, dst): (usize, &mut [f32])| {
                for r in 0..len {
                    let row = &src[(o * len + r) * inner..(o * len + r + 1) * inner];
                    for (d, &x) in dst.iter_mut().zip(row) {
                        *d = reduce_step(op, *d, x);
                    }
                }
            };
            if outer > 1 && outer * len * inner >= PARALLEL_THRESHOLD {
                out.par_chunks_mut(inner).enumerate().for_each(one);
            } else {
                out.chunks_mut(inner).enumerate().for_each(one);
            }
        }
        CpuStorage::from_vec(out)
    }

    /// Softmax, or log-softmax, of each row of `[rows, cols]` (max-subtracted for range).
    pub fn softmax(&self, rows: usize, cols: usize, log: bool) -> CpuStorage {
        let src = self.as_slice();
        // Every element is written below (cols = 0 leaves an empty buffer).
        let mut out = pool::buffer(rows * cols);
        if cols == 0 {
            return CpuStorage::from_vec(out);
        }
        let one = |(r, dst): (usize, &mut [f32])| {
            let row = &src[r * cols..(r + 1) * cols];
            let max = row.iter().fold(f32::NEG_INFINITY, |a, &x| a.max(x));
            let mut sum = 0.0f32;
            for (d, &x) in dst.iter_mut().zip(row) {
                *d = (x - max).exp();
                sum += *d;
            }
            if log {
                let log_sum = sum.ln();
                for (d, &x) in dst.iter_mut().zip(row) {
                    *d = x - max - log_sum;
                }
            } else {
                let inv = 1.0 / sum;
                dst.iter_mut().for_each(|d| *d *= inv);
            }
        };
        if rows > 1 && rows * cols >= PARALLEL_THRESHOLD {
            out.par_chunks_mut(cols).enumerate().for_each(one);
        } else {
            out.chunks_mut(cols).enumerate().for_each(one);
        }
        CpuStorage::from_vec(out)
    }
}
