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
        let mut p_out = param.as_slice().to_vec();
        let mut m_out = m.as_slice().to_vec();
        let mut v_out = v.as_slice().to_vec();
        let g = grad.as_slice();
        let apply = |((p, m), (v, &g)): ((&mut f32, &mut f32), (&mut f32, &f32))| {
            (*p, *m, *v) = adam_element(*p, g, *m, *v, spec);
        };
        if p_out.len() >= PARALLEL_THRESHOLD {
            p_out
                .par_iter_mut()
                .zip(m_out.par_iter_mut())
                .zip(v_out.par_iter_mut().zip(g.par_iter()))
                .for_each(apply);
        } else {
            p_out
                .iter_mut()
                .zip(m_out.iter_mut())
                .zip(v_out.iter_mut().zip(g))
                .for_each(apply);
        }
        (
            CpuStorage::from_vec(p_out),
            CpuStorage::from_vec(m_out),
            CpuStorage::from_vec(v_out),
        )
    }
}
