//! The `--device` flag shared by every command that runs models.

use crate::error::Result;
use crate::tensor::Device;
use clap::{Args, ValueEnum};

/// A device choice (the values of `XEMBODY_DEVICE`, see [`Device::from_choice`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DeviceChoice {
    /// The CPU backend.
    Cpu,
    /// The first hardware GPU (an error if there is none).
    Gpu,
    /// Any wgpu adapter, software ones such as lavapipe included.
    GpuSoft,
    /// A hardware GPU if present, else the CPU.
    Auto,
}

impl DeviceChoice {
    /// The choice as `XEMBODY_DEVICE` spells it.
    pub fn name(self) -> &'static str {
        match self {
            DeviceChoice::Cpu => "cpu",
            DeviceChoice::Gpu => "gpu",
            DeviceChoice::GpuSoft => "gpu-soft",
            DeviceChoice::Auto => "auto",
        }
    }
}

/// Where models train and generate.
#[derive(Clone, Copy, Debug, Default, Args)]
pub struct DeviceArg {
    /// Device to run models on [default: XEMBODY_DEVICE, else auto].
    #[arg(long, value_enum)]
    pub device: Option<DeviceChoice>,
}

impl DeviceArg {
    /// The device named by `--device`, else by `XEMBODY_DEVICE` (see [`Device::from_env`]).
    pub fn device(&self) -> Result<Device> {
        match self.device {
            Some(choice) => Device::from_choice(choice.name()),
            None => Device::from_env(),
        }
    }
}
