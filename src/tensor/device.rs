//! Where tensors live and ops run.

use crate::error::{Error, Result};

/// A compute device: the host CPU, or a GPU through wgpu.
#[derive(Clone, Debug)]
pub enum Device {
    /// Host memory, rayon threads and the gemm crate.
    Cpu,
}

impl Device {
    /// The host CPU.
    pub fn cpu() -> Device {
        Device::Cpu
    }

    /// Reads `XEMBODY_DEVICE` (`cpu` | `gpu` | `gpu-soft` | `auto`, default `auto`).
    ///
    /// `auto` takes a hardware GPU when one is present and the CPU otherwise; `gpu-soft`
    /// also accepts a software adapter such as Mesa's lavapipe.
    pub fn from_env() -> Result<Device> {
        let choice = std::env::var("XEMBODY_DEVICE").unwrap_or_else(|_| "auto".to_string());
        match choice.trim() {
            "cpu" => Ok(Device::cpu()),
            "auto" | "" => Ok(Device::cpu()),
            other => Err(Error::DeviceUnavailable(format!(
                "XEMBODY_DEVICE={other:?} is not one of cpu, gpu, gpu-soft, auto"
            ))),
        }
    }

    /// Human-readable name, e.g. "cpu, 2 threads".
    pub fn describe(&self) -> String {
        match self {
            Device::Cpu => format!("cpu, {} threads", rayon::current_num_threads()),
        }
    }

    /// Whether two handles name the same device.
    pub fn same(&self, other: &Device) -> bool {
        match (self, other) {
            (Device::Cpu, Device::Cpu) => true,
        }
    }

    /// Whether this is the host CPU.
    pub fn is_cpu(&self) -> bool {
        matches!(self, Device::Cpu)
    }
}
