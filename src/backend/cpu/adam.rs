//! The fused Adam/AdamW update on the CPU: one pass over a parameter tensor.

use super::{CpuStorage, PARALLEL_THRESHOLD};
use crate::backend::fused::AdamStepSpec;
use rayon::prelude::*;

/// One element of the update: returns the new (param, m, v).
#[inline]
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

impl CpuStorage {
    /// New (param, m, v) after one Adam step with gradient `grad`.
    pub fn adam_step(
        param: &CpuStorage,
        grad: &CpuStorage,
        m: &CpuStorage,
        v: &CpuStorage,
        spec: &AdamStepSpec,
    ) -> (CpuStorage, CpuStorage, CpuStorage) {
        // One pass: read p, g, m, v and write the three outputs (fresh zeroed pages, not
        // copies of the inputs: copying first would double the memory traffic, which is
        // all this op costs).
        let n = param.len();
        let (p_in, g, m_in, v_in) = (
            param.as_slice(),
            grad.as_slice(),
            m.as_slice(),
            v.as_slice(),
        );
        let mut p_out = vec![0.0f32; n];
        let mut m_out = vec![0.0f32; n];
        let mut v_out = vec![0.0f32; n];
        const CHUNK: usize = 1 << 14;
        type Chunks<'a> = (usize, ((&'a mut [f32], &'a mut [f32]), &'a mut [f32]));
        let apply = |(i, ((po, mo), vo)): Chunks<'_>| {
            let base = i * CHUNK;
            for j in 0..po.len() {
                let k = base + j;
                (po[j], mo[j], vo[j]) = adam_element(p_in[k], g[k], m_in[k], v_in[k], spec);
            }
        };
        if n >= PARALLEL_THRESHOLD {
            p_out
                .par_chunks_mut(CHUNK)
                .zip(m_out.par_chunks_mut(CHUNK))
                .zip(v_out.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(apply);
        } else {
            p_out
                .chunks_mut(CHUNK)
                .zip(m_out.chunks_mut(CHUNK))
                .zip(v_out.chunks_mut(CHUNK))
                .enumerate()
                .for_each(apply);
        }
        (
            CpuStorage::from_vec(p_out),
            CpuStorage::from_vec(m_out),
            CpuStorage::from_vec(v_out),
        )
    }
}
