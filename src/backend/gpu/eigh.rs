//! Launcher of shaders/eigh.wgsl: batched parallel-order Jacobi, one workgroup per matrix.

use super::context::grid_2d;
use super::params::{word, EighParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::backend::fused::EighSpec;
use crate::error::{Error, Result};

/// Largest order kept in workgroup memory (A and V: 2 x 4 KiB).
const SHARED_MAX_N: usize = 32;

/// Largest order of the rotation table (128 pairs).
pub const MAX_GPU_EIGH_N: usize = 256;

/// A rotation is skipped when |a_pq| <= this times sqrt(|a_pp a_qq|) (a couple of f32
/// ulps); a sweep that rotates nothing ends the iteration.
pub const GPU_JACOBI_REL_TOL: f32 = 1e-7;

/// Upper bound on sweeps (convergence is quadratic; 6-12 are typical at n = 128).
const MAX_SWEEPS: usize = 30;

/// Sweeps per dispatch: small matrices sweep quickly; large ones are split so that no
/// dispatch runs long (about 50 ms per sweep at n = 128 on lavapipe).
fn sweeps_per_dispatch(n: usize) -> usize {
    if n <= 32 {
        MAX_SWEEPS
    } else if n <= 64 {
        4
    } else {
        1
    }
}

fn key(entry: &'static str, flag: &'static str, shared: bool) -> KernelKey {
    let mut spec = Specialisation::none();
    for f in ["INIT", "SWEEP", "FINISH"] {
        spec = spec.flag(f, f == flag);
    }
    KernelKey {
        shader: Shader::Eigh,
        entry,
        spec: spec.flag("SHARED", shared),
    }
}

impl GpuStorage {
    /// Eigenvalues `[batch, n]` ascending and eigenvectors (columns) `[batch, n, n]`.
    pub fn eigh(&self, spec: EighSpec) -> Result<(GpuStorage, GpuStorage)> {
        let EighSpec { batch, n } = spec;
        if n > MAX_GPU_EIGH_N {
            return Err(Error::invalid(
                "eigh",
                format!("n = {n} exceeds {MAX_GPU_EIGH_N}, the largest the GPU kernel supports"),
            ));
        }
        if self.len() != batch * n * n {
            return Err(Error::invalid(
                "eigh",
                format!("{spec:?} does not match a buffer of {} floats", self.len()),
            ));
        }
        let ctx = self.context();
        let w = GpuStorage::uninit(ctx, batch * n)?;
        let v = GpuStorage::uninit(ctx, batch * n * n)?;
        if batch * n == 0 {
            return Ok((w, v));
        }
        // Per matrix: A, V, the converged flag and ||A||_F^2 (see shaders/eigh.wgsl).
        let scratch = GpuStorage::uninit(ctx, batch * (2 * n * n + 2))?;
        let shared = n <= SHARED_MAX_N;
        let per = sweeps_per_dispatch(n);
        let params = EighParams {
            batch: word("batch", batch)?,
            n: word("n", n)?,
            sweeps: word("sweeps", per)?,
            tol: GPU_JACOBI_REL_TOL,
            ..Default::default()
        };
        let groups = grid_2d(batch)?;
        ctx.dispatch(
            &key("eigh_init", "INIT", false),
            &params,
            &[self.buffer(), scratch.buffer()],
            groups,
        )?;
        for _ in 0..MAX_SWEEPS.div_ceil(per) {
            ctx.dispatch(
                &key("eigh_sweep", "SWEEP", shared),
                &params,
                &[scratch.buffer()],
                groups,
            )?;
        }
        ctx.dispatch(
            &key("eigh_finish", "FINISH", false),
            &params,
            &[scratch.buffer(), w.buffer(), v.buffer()],
            groups,
        )?;
        Ok((w, v))
    }
}
