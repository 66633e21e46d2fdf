//! Batched matrix products on the CPU through the `gemm` crate.

use super::CpuStorage;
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
        let mut out = vec![0.0f32; batch * m * n];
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
