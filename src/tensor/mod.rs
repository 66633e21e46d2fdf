//! Tensors: shapes, devices, the op set and reverse-mode autograd.

pub mod device;

pub use device::Device;
