//! Where tensors live and ops run.

use crate::backend::gpu::GpuContext;
use crate::error::{Error, Result};
use std::sync::{Arc, OnceLock};

/// A compute device: the host CPU, or a GPU through wgpu.
#[derive(Clone, Debug)]
pub enum Device {
    /// Host memory, rayon threads and the gemm crate.
    Cpu,
    /// A wgpu adapter with its queue, buffer pool and pipeline cache.
    Gpu(Arc<GpuContext>),
}

/// The process-wide hardware context (or why there is none), opened once.
static HARDWARE: OnceLock<std::result::Result<Arc<GpuContext>, String>> = OnceLock::new();
/// The process-wide software context, opened only when no hardware adapter exists.
static SOFTWARE: OnceLock<std::result::Result<Arc<GpuContext>, String>> = OnceLock::new();

fn cached(
    slot: &'static OnceLock<std::result::Result<Arc<GpuContext>, String>>,
    allow_software: bool,
) -> Result<Arc<GpuContext>> {
    slot.get_or_init(|| {
        GpuContext::new(allow_software).map_err(|e| match e {
            Error::DeviceUnavailable(why) => why,
            other => other.to_string(),
        })
    })
    .clone()
    .map_err(Error::DeviceUnavailable)
}

impl Device {
    /// The host CPU.
    pub fn cpu() -> Device {
        Device::Cpu
    }

    /// The first hardware GPU adapter (shared by every call); an error saying why when
    /// there is none. Software adapters such as lavapipe are refused: see [`Device::gpu_soft`].
    pub fn gpu() -> Result<Device> {
        cached(&HARDWARE, false).map(Device::Gpu)
    }

    /// A hardware GPU if present, else a software adapter such as Mesa's lavapipe.
    pub fn gpu_soft() -> Result<Device> {
        match cached(&HARDWARE, false) {
            Ok(ctx) => Ok(Device::Gpu(ctx)),
            Err(_) => cached(&SOFTWARE, true).map(Device::Gpu),
        }
    }

    /// Reads `XEMBODY_DEVICE` (`cpu` | `gpu` | `gpu-soft` | `auto`, default `auto`).
    ///
    /// `auto` takes a hardware GPU when one is present and the CPU otherwise; `gpu-soft`
    /// also accepts a software adapter such as Mesa's lavapipe.
    pub fn from_env() -> Result<Device> {
        let choice = std::env::var("XEMBODY_DEVICE").unwrap_or_else(|_| "auto".to_string());
        Device::from_choice(&choice)
    }

    /// The device named by `choice`: `cpu` | `gpu` | `gpu-soft` | `auto` (the values of
    /// `XEMBODY_DEVICE`, also accepted by the examples' `--device` flag).
    pub fn from_choice(choice: &str) -> Result<Device> {
        match choice.trim() {
            "cpu" => Ok(Device::cpu()),
            "gpu" => Device::gpu(),
            "gpu-soft" => Device::gpu_soft(),
            "auto" | "" => Ok(Device::gpu().unwrap_or(Device::Cpu)),
            other => Err(Error::DeviceUnavailable(format!(
                "device {other:?} is not one of cpu, gpu, gpu-soft, auto"
            ))),
        }
    }

    /// Human-readable name, e.g. "cpu, 2 threads" or "llvmpipe (LLVM 15.0.6, 256 bits), Vulkan".
    pub fn describe(&self) -> String {
        match self {
            Device::Cpu => format!("cpu, {} threads", rayon::current_num_threads()),
            Device::Gpu(ctx) => ctx.describe(),
        }
    }

    /// Whether two handles name the same device (for GPUs: the same context).
    pub fn same(&self, other: &Device) -> bool {
        match (self, other) {
            (Device::Cpu, Device::Cpu) => true,
            (Device::Gpu(a), Device::Gpu(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }

    /// Sequences an autoregressive decode should advance together on this device (the
    /// behavior transformer's generation chunk).
    ///
    /// CPU: small, because the chunks run side by side (one per thread, see
    /// [`decode_streams`](Self::decode_streams)) and each step re-reads a chunk's whole
    /// key/value cache (512 KiB per demo at 128 steps), which should stay in the
    /// last-level cache: one chunk of 1,000 would stream its 0.5 GB of caches from memory
    /// every step (10 s on 2 threads before chunks ran side by side). 8, 16 and 32 per
    /// chunk took 4.4-5.4 s alike for 1,000 demos of 128 steps on a Zen 3 EPYC; on a Zen 5
    /// EPYC (1 MiB L2 per core, 32 MiB L3), with the attention row kernel prefetching,
    /// 16 took 2.12 s against 2.43 s at 32 (medians of 7 interleaved runs, 2 threads).
    /// GPU: a batch costs one dispatch per op however large it is, so the chunk is large.
    pub fn decode_batch(&self) -> usize {
        match self {
            Device::Cpu => 16,
            Device::Gpu(_) => 1024,
        }
    }

    /// Frees the buffers this device's pools keep for reuse (the host pool always, and a
    /// GPU's idle device buffers) and returns the bytes freed: for the end of a stage of
    /// work, whose shapes the next stage will not ask for.
    pub fn release_cached_memory(&self) -> Result<u64> {
        let host = crate::backend::cpu::pool::release_all() as u64;
        let device = match self {
            Device::Cpu => 0,
            Device::Gpu(ctx) => ctx.release_cached()?,
        };
        Ok(host + device)
    }

    /// How many decode chunks (of [`decode_batch`](Self::decode_batch) sequences) should
    /// run at once: on the CPU one per thread, each thread running its chunk's ops alone;
    /// on a GPU one, whose ops already fill the device.
    pub fn decode_streams(&self) -> usize {
        match self {
            Device::Cpu => rayon::current_num_threads(),
            Device::Gpu(_) => 1,
        }
    }

    /// Whether this is the host CPU.
    pub fn is_cpu(&self) -> bool {
        matches!(self, Device::Cpu)
    }

    /// The GPU context, when this is a GPU.
    pub fn gpu_context(&self) -> Option<&Arc<GpuContext>> {
        match self {
            Device::Gpu(ctx) => Some(ctx),
            Device::Cpu => None,
        }
    }
}
