//! Layer normalisation on the CPU, forward and backward, one row per step.
//!
//! Every row sum runs over 8 fixed lanes ([`sum_contiguous`] and the helpers here), so
//! the loops vectorise and a row's result depends only on that row (not on the thread
//! count or batch size). The row kernels are compiled twice, plain and with AVX-512
//! enabled, like the element-wise maps; both give the same bits (no fused multiply-adds
//! are formed either way). Measured before this layout: the scalar backward was 4% of a
//! behavior-transformer training step, the forward 1.7%.

use super::rows::sum_contiguous;
use super::simd::has_avx512;
use super::{pool, CpuStorage, PARALLEL_THRESHOLD};
use rayon::prelude::*;

/// Rows per task of the backward pass (its weight and bias sums are taken per task and
/// the tasks added in order).
const ROWS_PER_TASK: usize = 64;

/// Sum of `(x - mean)^2` over `xs`, on the 8 lanes of [`sum_contiguous`].
#[inline(always)]
fn sum_squared_deviation(xs: &[f32], mean: f32) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = xs.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            let d = c[i] - mean;
            acc[i] += d * d;
        }
    }
    let mut s = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
    for &x in tail {
        s += (x - mean) * (x - mean);
    }
    s
}

/// Sum of `a[i] * b[i]`, on 8 lanes.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ta, tb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
    for (x, y) in ta.iter().zip(tb) {
        s += x * y;
    }
    s
}

/// The mean and reciprocal standard deviation (biased variance) of a row.
#[inline(always)]
fn row_stats(row: &[f32], eps: f32) -> (f32, f32) {
    let n = row.len() as f32;
    let mean = sum_contiguous(row) / n;
    let var = sum_squared_deviation(row, mean) / n;
    (mean, 1.0 / (var + eps).sqrt())
}

/// Normalises the rows of `src` into `dst` (both `[rows, w.len()]`).
#[inline(always)]
fn forward_rows(src: &[f32], w: &[f32], b: &[f32], eps: f32, dst: &mut [f32]) {
    let cols = w.len();
    for (row, out) in src.chunks_exact(cols).zip(dst.chunks_exact_mut(cols)) {
        let (mean, rstd) = row_stats(row, eps);
        for (((o, &x), &wj), &bj) in out.iter_mut().zip(row).zip(w).zip(b) {
            *o = (x - mean) * rstd * wj + bj;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn forward_rows_avx512(src: &[f32], w: &[f32], b: &[f32], eps: f32, dst: &mut [f32]) {
    forward_rows(src, w, b, eps, dst)
}

/// [`forward_rows`] through the AVX-512 copy when the CPU has it.
pub(super) fn forward_rows_dispatch(src: &[f32], w: &[f32], b: &[f32], eps: f32, dst: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: the CPU supports every feature the copy was compiled for.
        unsafe { forward_rows_avx512(src, w, b, eps, dst) };
        return;
    }
    forward_rows(src, w, b, eps, dst)
}

/// Scratch rows of one backward task.
struct BackwardScratch {
    xhat: Vec<f32>,
    dxhat: Vec<f32>,
}

/// The backward pass over the rows of one task: writes `dx`, adds into `dw` and `db`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_rows(
    x: &[f32],
    g: &[f32],
    w: &[f32],
    eps: f32,
    dx: &mut [f32],
    dw: &mut [f32],
    db: &mut [f32],
    scratch: &mut BackwardScratch,
) {
    let cols = w.len();
    let n = cols as f32;
    let (xhat, dxhat) = (&mut scratch.xhat[..], &mut scratch.dxhat[..]);
    for ((xr, gr), dx_row) in x
        .chunks_exact(cols)
        .zip(g.chunks_exact(cols))
        .zip(dx.chunks_exact_mut(cols))
    {
        let (mean, rstd) = row_stats(xr, eps);
        for ((((xh, dxh), &xv), &gv), &wv) in
            xhat.iter_mut().zip(dxhat.iter_mut()).zip(xr).zip(gr).zip(w)
        {
            *xh = (xv - mean) * rstd;
            *dxh = gv * wv;
        }
        let a = sum_contiguous(dxhat) / n;
        let c = dot(dxhat, xhat) / n;
        for (((dwj, dbj), &gv), &xh) in dw.iter_mut().zip(db.iter_mut()).zip(gr).zip(&*xhat) {
            *dwj += gv * xh;
            *dbj += gv;
        }
        for ((d, &dxh), &xh) in dx_row.iter_mut().zip(&*dxhat).zip(&*xhat) {
            *d = (dxh - a - xh * c) * rstd;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn backward_rows_avx512(
    x: &[f32],
    g: &[f32],
    w: &[f32],
    eps: f32,
    dx: &mut [f32],
    dw: &mut [f32],
    db: &mut [f32],
    scratch: &mut BackwardScratch,
) {
    backward_rows(x, g, w, eps, dx, dw, db, scratch)
}

/// [`backward_rows`] through the AVX-512 copy when the CPU has it.
#[allow(clippy::too_many_arguments)]
fn backward_rows_dispatch(
    x: &[f32],
    g: &[f32],
    w: &[f32],
    eps: f32,
    dx: &mut [f32],
    dw: &mut [f32],
    db: &mut [f32],
    scratch: &mut BackwardScratch,
) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: the CPU supports every feature the copy was compiled for.
        unsafe { backward_rows_avx512(x, g, w, eps, dx, dw, db, scratch) };
        return;
    }
    backward_rows(x, g, w, eps, dx, dw, db, scratch)
}

impl CpuStorage {
    /// `(x - mean) / sqrt(var + eps) * weight + bias` per row of `[rows, cols]`
    /// (biased variance, as PyTorch's LayerNorm).
    pub fn layer_norm(
        &self,
        weight: &CpuStorage,
        bias: &CpuStorage,
        rows: usize,
        cols: usize,
        eps: f32,
    ) -> CpuStorage {
        let (src, w, b) = (self.as_slice(), weight.as_slice(), bias.as_slice());
        // Every element is written below (cols = 0 leaves an empty buffer).
        let mut out = pool::buffer(rows * cols);
        if cols == 0 || rows == 0 {
            return CpuStorage::from_vec(out);
        }
        let src = &src[..rows * cols];
        if rows > 1 && rows * cols >= PARALLEL_THRESHOLD {
            out.par_chunks_mut(ROWS_PER_TASK * cols)
                .zip(src.par_chunks(ROWS_PER_TASK * cols))
                .for_each(|(dst, s)| forward_rows_dispatch(s, w, b, eps, dst));
        } else {
            forward_rows_dispatch(src, w, b, eps, &mut out);
        }
        CpuStorage::from_vec(out)
    }

    /// Gradients (dx, dweight, dbias) of [`CpuStorage::layer_norm`] for output gradient
    /// `g`, in one pass per row: with xhat the normalised row and dxhat = g weight,
    /// dx = rstd (dxhat - mean(dxhat) - xhat mean(dxhat xhat)), dweight = sum_rows g xhat,
    /// dbias = sum_rows g. The column sums are taken per fixed block of rows and the
    /// blocks added in order, so the result does not depend on the thread count.
    pub fn layer_norm_backward(
        &self,
        weight: &CpuStorage,
        g: &CpuStorage,
        rows: usize,
        cols: usize,
        eps: f32,
    ) -> (CpuStorage, CpuStorage, CpuStorage) {
        let (x, w, g) = (self.as_slice(), weight.as_slice(), g.as_slice());
        // Every element is written below.
        let mut dx = pool::buffer(rows * cols);
        let mut dw = vec![0.0f32; cols];
        let mut db = vec![0.0f32; cols];
        if cols == 0 || rows == 0 {
            return (
                CpuStorage::from_vec(dx),
                CpuStorage::from_vec(dw),
                CpuStorage::from_vec(db),
            );
        }
        let task = ROWS_PER_TASK * cols;
        let block = |((dst, x), g): ((&mut [f32], &[f32]), &[f32])| -> (Vec<f32>, Vec<f32>) {
            let mut dw = vec![0.0f32; cols];
            let mut db = vec![0.0f32; cols];
            let mut scratch = BackwardScratch {
                xhat: vec![0.0; cols],
                dxhat: vec![0.0; cols],
            };
            backward_rows_dispatch(x, g, w, eps, dst, &mut dw, &mut db, &mut scratch);
            (dw, db)
        };
        let (x, g) = (&x[..rows * cols], &g[..rows * cols]);
        let partials: Vec<(Vec<f32>, Vec<f32>)> = if rows * cols >= PARALLEL_THRESHOLD {
            dx.par_chunks_mut(task)
                .zip(x.par_chunks(task))
                .zip(g.par_chunks(task))
                .map(block)
                .collect()
        } else {
            dx.chunks_mut(task)
                .zip(x.chunks(task))
                .zip(g.chunks(task))
                .map(block)
                .collect()
        };
        for (pw, pb) in &partials {
            dw.iter_mut().zip(pw).for_each(|(a, b)| *a += b);
            db.iter_mut().zip(pb).for_each(|(a, b)| *a += b);
        }
        (
            CpuStorage::from_vec(dx),
            CpuStorage::from_vec(dw),
            CpuStorage::from_vec(db),
        )
    }
}
