//! Batched symmetric eigen-decomposition on the CPU: cyclic Jacobi in f64.
//!
//! Cyclic Jacobi (Golub & Van Loan, "Matrix Computations", 4th ed., section 8.5) is slow
//! for large n but unconditionally robust: it converges for every symmetric matrix,
//! handles repeated and clustered eigenvalues without special cases, and gives
//! eigenvectors orthogonal to working precision. Working in f64 makes the f32 results
//! accurate to f32 rounding, which is what the GPU kernel is compared against.

use super::CpuStorage;
use crate::backend::fused::EighSpec;
use rayon::prelude::*;

/// Sweeps stop once the off-diagonal Frobenius norm is below this fraction of the
/// matrix's Frobenius norm.
pub const JACOBI_REL_TOL: f64 = 1e-15;

/// Upper bound on sweeps (quadratic convergence needs about 6-12 for n <= 128).
const MAX_SWEEPS: usize = 60;

/// Eigenvalues (ascending) into `w` and eigenvectors as columns into `vecs` of one
/// symmetric `[n, n]` matrix `a` (only its symmetric part is used).
pub fn jacobi_eigh(a: &[f32], n: usize, w: &mut [f32], vecs: &mut [f32]) {
    let mut m = vec![0.0f64; n * n];
    for i in 0..n {
        for j in 0..n {
            m[i * n + j] = 0.5 * (a[i * n + j] as f64 + a[j * n + i] as f64);
        }
    }
    // Eigenvectors as rows of `vt` (V^T), so each rotation updates two contiguous rows.
    let mut vt = vec![0.0f64; n * n];
    for i in 0..n {
        vt[i * n + i] = 1.0;
    }
    let norm2: f64 = m.iter().map(|x| x * x).sum();
    let tol2 = JACOBI_REL_TOL * JACOBI_REL_TOL * norm2;
    for _ in 0..MAX_SWEEPS {
        let mut off2 = 0.0;
        for i in 0..n {
            for j in i + 1..n {
                off2 += 2.0 * m[i * n + j] * m[i * n + j];
            }
        }
        if off2 <= tol2 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                // Zero a_pq with the rotation of Golub & Van Loan's sym.schur2.
                let (app, aqq) = (m[p * n + p], m[q * n + q]);
                let tau = (aqq - app) / (2.0 * apq);
                let t = if tau.abs() > 1e150 {
                    0.5 / tau
                } else {
                    tau.signum() / (tau.abs() + (1.0 + tau * tau).sqrt())
                };
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = t * c;
                // A is kept symmetric: rotate rows p and q (contiguous), mirror them into
                // columns p and q, and set the 2x2 block from the closed form.
                let (head, tail) = m.split_at_mut(q * n);
                let row_p = &mut head[p * n..(p + 1) * n];
                let row_q = &mut tail[..n];
                for (x, y) in row_p.iter_mut().zip(row_q.iter_mut()) {
                    let (xp, xq) = (*x, *y);
                    *x = c * xp - s * xq;
                    *y = s * xp + c * xq;
                }
                for k in 0..n {
                    if k != p && k != q {
                        m[k * n + p] = m[p * n + k];
                        m[k * n + q] = m[q * n + k];
                    }
                }
                m[p * n + p] = app - t * apq;
                m[q * n + q] = aqq + t * apq;
                m[p * n + q] = 0.0;
                m[q * n + p] = 0.0;
                let (head, tail) = vt.split_at_mut(q * n);
                let vp = &mut head[p * n..(p + 1) * n];
                let vq = &mut tail[..n];
                for (x, y) in vp.iter_mut().zip(vq.iter_mut()) {
                    let (xp, xq) = (*x, *y);
                    *x = c * xp - s * xq;
                    *y = s * xp + c * xq;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| m[i * n + i].total_cmp(&m[j * n + j]));
    for (col, &src) in order.iter().enumerate() {
        w[col] = m[src * n + src] as f32;
        for r in 0..n {
            vecs[r * n + col] = vt[src * n + r] as f32;
        }
    }
}

impl CpuStorage {
    /// Eigenvalues `[batch, n]` ascending and eigenvectors (columns) `[batch, n, n]`.
    pub fn eigh(&self, spec: EighSpec) -> (CpuStorage, CpuStorage) {
        let EighSpec { batch, n } = spec;
        let mut w = vec![0.0f32; batch * n];
        let mut vecs = vec![0.0f32; batch * n * n];
        if n == 0 {
            return (CpuStorage::from_vec(w), CpuStorage::from_vec(vecs));
        }
        let a = self.as_slice();
        let one = |(b, (wb, vb)): (usize, (&mut [f32], &mut [f32]))| {
            jacobi_eigh(&a[b * n * n..(b + 1) * n * n], n, wb, vb);
        };
        if batch > 1 {
            w.par_chunks_mut(n)
                .zip(vecs.par_chunks_mut(n * n))
                .enumerate()
                .for_each(one);
        } else {
            w.chunks_mut(n)
                .zip(vecs.chunks_mut(n * n))
                .enumerate()
                .for_each(one);
        }
        (CpuStorage::from_vec(w), CpuStorage::from_vec(vecs))
    }
}
