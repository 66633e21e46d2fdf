//! The fused Adam/AdamW update on the CPU: one pass over a parameter tensor, with the
//! moment buffers updated in place.

use super::simd::has_avx512;
use super::{pool, CpuStorage, PARALLEL_THRESHOLD};
use crate::backend::fused::AdamStepSpec;
use rayon::prelude::*;

/// Elements per rayon task.
const CHUNK: usize = 1 << 14;

/// One element of the update: returns the new (param, m, v).
#[inline(always)]
pub fn adam_element(p: f32, g: f32, m: f32, v: f32, s: &AdamStepSpec) -> (f32, f32, f32) {
    let g = if s.decoupled {
        g
    } else {
        g + s.weight_decay * p
    };
    let m = s.beta1 * m + (1.0 - s.beta1) * g;
    let v = s.beta2 * v + (1.0 - s.beta2) * g * g;
    let m_hat = m / s.bias_correction1;
    let v_hat = v / s.bias_correction2;
    let p = if s.decoupled {
        p - s.lr * s.weight_decay * p
    } else {
        p
    };
    (p - s.lr * m_hat / (v_hat.sqrt() + s.eps), m, v)
}

/// One chunk: `p_out` from `p_in`, `g`; `m` and `v` overwritten with their new values.
#[inline(always)]
fn update_body(
    p_out: &mut [f32],
    p_in: &[f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    s: &AdamStepSpec,
) {
    for ((((po, &p), &g), m), v) in p_out.iter_mut().zip(p_in).zip(g).zip(m).zip(v) {
        (*po, *m, *v) = adam_element(p, g, *m, *v, s);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn update_avx512(
    p_out: &mut [f32],
    p_in: &[f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    s: &AdamStepSpec,
) {
    update_body(p_out, p_in, g, m, v, s)
}

/// One chunk, through the AVX-512 copy when the CPU has it (same bits either way).
fn update(
    p_out: &mut [f32],
    p_in: &[f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    s: &AdamStepSpec,
) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: the CPU supports every feature the copy was compiled for.
        unsafe { update_avx512(p_out, p_in, g, m, v, s) };
        return;
    }
    update_body(p_out, p_in, g, m, v, s)
}

impl CpuStorage {
    /// The new parameter after one Adam step with gradient `grad`; `m` and `v` are
    /// consumed and returned updated (in place: the step is memory-bound, and fresh
    /// buffers would add page faults to the 7 streams it must move anyway).
    pub fn adam_step(
        param: &CpuStorage,
        grad: &CpuStorage,
        mut m: CpuStorage,
        mut v: CpuStorage,
        spec: &AdamStepSpec,
    ) -> (CpuStorage, CpuStorage, CpuStorage) {
        let n = param.len();
        let (p_in, g) = (param.as_slice(), grad.as_slice());
        // Every element is written by the update.
        let mut p_out = pool::buffer(n);
        let (ms, vs) = (m.as_mut_slice(), v.as_mut_slice());
        if n >= PARALLEL_THRESHOLD {
            p_out
                .par_chunks_mut(CHUNK)
                .zip(p_in.par_chunks(CHUNK))
                .zip(g.par_chunks(CHUNK))
                .zip(ms.par_chunks_mut(CHUNK))
                .zip(vs.par_chunks_mut(CHUNK))
                .for_each(|((((po, p), g), m), v)| update(po, p, g, m, v, spec));
        } else {
            update(&mut p_out, p_in, g, ms, vs, spec);
        }
        (CpuStorage::from_vec(p_out), m, v)
    }
}
