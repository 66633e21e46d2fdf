//! The wgpu backend: WGSL kernels launched on a GPU (or Mesa's lavapipe).
//!
//! [`GpuContext`] owns the device, a size-class buffer pool, the pipeline cache and the
//! batch of recorded dispatches; [`GpuStorage`] implements the same primitive op set as
//! the CPU reference, one launcher file per shader family in `shaders/`.

mod adam;
mod attention;
mod context;
mod copy;
mod eigh;
mod elementwise;
mod fma_peak;
mod matmul;
mod op_wgsl;
mod params;
mod pipelines;
mod pool;
mod reduce;
mod rows;
mod sample;
mod shader_source;
mod storage;

#[cfg(test)]
mod tests;

pub use context::GpuContext;
pub use fma_peak::{measured_fp32_gflops, FMAS_PER_ROUND};
pub use matmul::TileConfig;
pub use storage::GpuStorage;
