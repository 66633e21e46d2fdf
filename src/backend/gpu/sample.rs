//! Launchers of shaders/sample.wgsl: Philox normals and the fused reparameterisation.

use super::context::{grid_2d, GpuContext};
use super::params::{word, SampleParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::backend::fused::SampleSpec;
use crate::error::{Error, Result};
use std::sync::Arc;

/// Threads per workgroup; each thread makes one Philox block of four values (the first
/// and last block of an unaligned slice are only partly written).
const THREADS: usize = 256;

fn launch(
    ctx: &Arc<GpuContext>,
    len: usize,
    sample: SampleSpec,
    inputs: &[&GpuStorage],
) -> Result<GpuStorage> {
    let out = GpuStorage::uninit(ctx, len)?;
    if len == 0 {
        return Ok(out);
    }
    // Output 0 is lane `skip` of block `first_block`; every block this call touches must
    // have a 32-bit index (the shader's counter word 1 is 0).
    let first_block = sample.start / 4;
    let last_block = (sample.start + len as u64 - 1) / 4;
    if last_block > u32::MAX as u64 {
        return Err(Error::invalid(
            "randn",
            format!(
                "elements {}..{} lie past the 2^34 elements of one stream",
                sample.start,
                sample.start + len as u64
            ),
        ));
    }
    let skip = (sample.start % 4) as usize;
    // The 64-bit seed and offset in 32-bit halves (the truncations are the split).
    let params = SampleParams {
        len: word("len", len)?,
        seed_lo: sample.seed as u32,
        seed_hi: (sample.seed >> 32) as u32,
        off_lo: sample.offset as u32,
        off_hi: (sample.offset >> 32) as u32,
        // Must stay 0: the shader's fma barrier (see SampleParams).
        zero: 0,
        first_block: first_block as u32,
        skip: skip as u32,
    };
    let key = KernelKey {
        shader: Shader::Sample,
        entry: "normals",
        spec: Specialisation::none().flag("REPARAM", !inputs.is_empty()),
    };
    let mut buffers: Vec<&wgpu::Buffer> = inputs.iter().map(|s| s.buffer()).collect();
    buffers.push(out.buffer());
    ctx.dispatch(
        &key,
        &params,
        &buffers,
        grid_2d((skip + len).div_ceil(4).div_ceil(THREADS))?,
    )?;
    Ok(out)
}

impl GpuStorage {
    /// `len` standard normals of stream `sample`, bit-identical to the CPU's.
    pub fn randn(ctx: &Arc<GpuContext>, len: usize, sample: SampleSpec) -> Result<GpuStorage> {
        launch(ctx, len, sample, &[])
    }

    /// `mu + exp(0.5 logvar) * eps`, eps the normals of stream `sample`.
    pub fn reparameterize(
        mu: &GpuStorage,
        logvar: &GpuStorage,
        sample: SampleSpec,
    ) -> Result<GpuStorage> {
        mu.same_context(logvar, "reparameterize")?;
        if mu.len() != logvar.len() {
            return Err(Error::invalid(
                "reparameterize",
                format!("mu holds {} values, logvar {}", mu.len(), logvar.len()),
            ));
        }
        launch(mu.context(), mu.len(), sample, &[mu, logvar])
    }
}
