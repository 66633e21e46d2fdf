//! Batched matrix products on the CPU through the `gemm` crate.

use super::{pool, CpuStorage};
use crate::backend::ops::MatmulSpec;
use gemm::Parallelism;
use rayon::prelude::*;

/// Below this many multiply-adds per product, gemm runs single-threaded (forking
/// costs more than it saves).
const GEMM_PARALLEL_WORK: usize = 48 * 48 * 48;

impl CpuStorage {
    /// `out[b] = op(self[b]) @ op(rhs[b])` as described by `spec`.
    pub fn matmul(&self, rhs: &CpuStorage, spec: &MatmulSpec) -> CpuStorage {
        let &MatmulSpec { batch, m, n, k, .. } = spec;
        // Every element is written (gemm with read_dst = false, or the k = 0 fill).
        let mut out = pool::buffer(batch * m * n);
        if m == 0 || n == 0 {
            return CpuStorage::from_vec(out);
        }
        let (lhs, rhs) = (self.as_slice(), rhs.as_slice());
        let work = m * n * k;
        if batch > 1 && work < GEMM_PARALLEL_WORK {
            // Many small products: one product per task.
            out.par_chunks_mut(m * n).enumerate().for_each(|(b, dst)| {
                product(spec, lhs, rhs, b, dst, Parallelism::None);
            });
        } else {
            let par = if work >= GEMM_PARALLEL_WORK && rayon::current_num_threads() > 1 {
                Parallelism::Rayon(rayon::current_num_threads())
            } else {
                Parallelism::None
            };
            for (b, dst) in out.chunks_mut(m * n).enumerate() {
                product(spec, lhs, rhs, b, dst, par);
            }
        }
        CpuStorage::from_vec(out)
    }
}

/// Transposes a row-major `[rows, cols]` block into `dst` (`[cols, rows]`), in cache tiles.
fn transpose_into(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    const TILE: usize = 32;
    for r0 in (0..rows).step_by(TILE) {
        for c0 in (0..cols).step_by(TILE) {
            for r in r0..(r0 + TILE).min(rows) {
                for c in c0..(c0 + TILE).min(cols) {
                    dst[c * rows + r] = src[r * cols + c];
                }
            }
        }
    }
}

/// One product of the batch into `dst` (`[m, n]`, row-major).
fn product(
    spec: &MatmulSpec,
    lhs: &[f32],
    rhs: &[f32],
    b: usize,
    dst: &mut [f32],
    par: Parallelism,
) {
    let &MatmulSpec { m, n, k, .. } = spec;
    let lhs = &lhs[b * spec.lhs_batch_stride..][..m * k];
    let rhs = &rhs[b * spec.rhs_batch_stride..][..k * n];
    if k == 0 {
        dst.fill(0.0);
        return;
    }
    // Row and column strides of op(lhs) [m, k] and op(rhs) [k, n] in their buffers.
    let (lhs_rs, lhs_cs) = if spec.lhs_transposed { (1, m) } else { (k, 1) };
    let (rhs_rs, rhs_cs) = if spec.rhs_transposed { (1, k) } else { (n, 1) };
    if spec.rhs_transposed && m > 1 && n > 1 {
        // gemm runs a transposed rhs at half speed into a row-major dst (measured: 49 vs
        // 102 GFLOP/s for 128x1024 @ (3968x1024)^T), so make one side row-major first:
        // either transpose rhs ([n, k], cheap for a weight under a tall activation) and
        // run the plain product, or compute C column-major and transpose the m*n result
        // (cheap for a short batch against a wide weight). Copy whichever is smaller.
        if n * k <= m * n {
            let mut rhs_rows = pool::buffer(k * n);
            transpose_into(rhs, n, k, &mut rhs_rows);
            let plain = MatmulSpec {
                rhs_transposed: false,
                rhs_batch_stride: k * n,
                ..*spec
            };
            product(&plain, lhs, &rhs_rows, 0, dst, par);
            pool::recycle(rhs_rows);
            return;
        }
        let mut col_major = pool::buffer(m * n);
        // SAFETY: as below; col_major holds the m*n elements addressed by rs = 1, cs = m.
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                col_major.as_mut_ptr(),
                m as isize,
                1,
                false,
                lhs.as_ptr(),
                lhs_cs as isize,
                lhs_rs as isize,
                rhs.as_ptr(),
                rhs_cs as isize,
                rhs_rs as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                par,
            );
        }
        transpose_into(&col_major, n, m, dst);
        pool::recycle(col_major);
        return;
    }
    // SAFETY: the slices above hold exactly the m*k, k*n and m*n elements that these
    // strides address (checked by the slicing), dst does not alias lhs or rhs, and
    // read_dst = false so dst's initial contents are never read.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}
