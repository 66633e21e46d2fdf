//! Launcher of shaders/adam.wgsl: one fused Adam/AdamW update per parameter tensor.

use super::context::grid_2d;
use super::params::{word, AdamParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::backend::fused::AdamStepSpec;
use crate::error::{Error, Result};

/// Threads per workgroup, one element each.
const THREADS: usize = 256;

impl GpuStorage {
    /// New (param, m, v) after one Adam step with gradient `grad`.
    pub fn adam_step(
        param: &GpuStorage,
        grad: &GpuStorage,
        m: &GpuStorage,
        v: &GpuStorage,
        spec: &AdamStepSpec,
    ) -> Result<(GpuStorage, GpuStorage, GpuStorage)> {
        for other in [grad, m, v] {
            param.same_context(other, "adam_step")?;
            if other.len() != param.len() {
                return Err(Error::invalid(
                    "adam_step",
                    format!("buffers of {} and {} values", param.len(), other.len()),
                ));
            }
        }
        let ctx = param.context();
        let len = param.len();
        let outs = [
            GpuStorage::uninit(ctx, len)?,
            GpuStorage::uninit(ctx, len)?,
            GpuStorage::uninit(ctx, len)?,
        ];
        if len > 0 {
            let params = AdamParams {
                len: word("len", len)?,
                decoupled: u32::from(spec.decoupled),
                lr: spec.lr,
                beta1: spec.beta1,
                beta2: spec.beta2,
                eps: spec.eps,
                weight_decay: spec.weight_decay,
                bias_correction1: spec.bias_correction1,
                bias_correction2: spec.bias_correction2,
                ..Default::default()
            };
            let key = KernelKey {
                shader: Shader::Adam,
                entry: "adam_step",
                spec: Specialisation::none(),
            };
            ctx.dispatch(
                &key,
                &params,
                &[
                    param.buffer(),
                    grad.buffer(),
                    m.buffer(),
                    v.buffer(),
                    outs[0].buffer(),
                    outs[1].buffer(),
                    outs[2].buffer(),
                ],
                grid_2d(len.div_ceil(THREADS))?,
            )?;
        }
        let [p, m, v] = outs;
        Ok((p, m, v))
    }
}
