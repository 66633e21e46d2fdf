//! Storage per device and the one dispatch point from tensor ops to kernels.
//!
//! [`Storage`] is the storage trait of the design notes, written as an enum so the tensor
//! layer matches once per op: every variant implements the same primitive set from
//! [`ops`]. The CPU backend is the reference; the GPU backend must agree with it within
//! each op's tolerance (see kernels-tests). Operands on different devices give
//! [`Error::DeviceMismatch`].

pub mod cpu;
pub mod fused;
pub mod gpu;
pub(crate) mod op_table;
pub mod ops;
pub mod philox;

use crate::error::{Error, Result};
use crate::tensor::Device;
pub use fused::{AdamStepSpec, AttentionSpec, EighSpec, SampleSpec};
pub use ops::{
    BinaryOp, BroadcastLayout, Derivative, MatmulSpec, ReduceDims, ReduceOp, StridedLayout,
    UnaryOp, WithBinaryFn, WithUnaryFn,
};

/// Dense f32 values on one device.
#[derive(Debug)]
pub enum Storage {
    /// Host memory.
    Cpu(cpu::CpuStorage),
    /// A wgpu device buffer.
    Gpu(gpu::GpuStorage),
}

/// The error for an op whose operands live on different devices.
fn mismatch(op: &'static str, lhs: &Storage, rhs: &Storage) -> Error {
    Error::DeviceMismatch {
        op,
        lhs: lhs.device().describe(),
        rhs: rhs.device().describe(),
    }
}

impl Storage {
    /// Moves host values onto `device`.
    pub fn from_vec(values: Vec<f32>, device: &Device) -> Result<Storage> {
        match device {
            Device::Cpu => Ok(Storage::Cpu(cpu::CpuStorage::from_vec(values))),
            Device::Gpu(ctx) => Ok(Storage::Gpu(gpu::GpuStorage::from_slice(ctx, &values)?)),
        }
    }

    /// `len` copies of `value` on `device` (filled on the device, no transfer).
    pub fn full(len: usize, value: f32, device: &Device) -> Result<Storage> {
        match device {
            Device::Cpu => Ok(Storage::Cpu(cpu::CpuStorage::full(len, value))),
            Device::Gpu(ctx) => Ok(Storage::Gpu(gpu::GpuStorage::full(ctx, len, value)?)),
        }
    }

    /// The device holding the values.
    pub fn device(&self) -> Device {
        match self {
            Storage::Cpu(_) => Device::Cpu,
            Storage::Gpu(s) => Device::Gpu(s.context().clone()),
        }
    }

    /// A copy of the values on `device` (a device-side copy when it is already there).
    pub fn to_device(&self, device: &Device) -> Result<Storage> {
        match (self, device) {
            (Storage::Cpu(s), Device::Cpu) => Ok(Storage::Cpu(s.clone())),
            (Storage::Gpu(s), Device::Gpu(ctx)) if std::sync::Arc::ptr_eq(s.context(), ctx) => {
                let layout = StridedLayout {
                    shape: vec![s.len()],
                    strides: vec![1],
                    offset: 0,
                };
                Ok(Storage::Gpu(s.copy_strided(&layout)?))
            }
            _ => Storage::from_vec(self.to_vec()?, device),
        }
    }

    /// Number of f32 values held.
    pub fn len(&self) -> usize {
        match self {
            Storage::Cpu(s) => s.len(),
            Storage::Gpu(s) => s.len(),
        }
    }

    /// Whether no values are held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Copies the values to host memory (blocks on the device if needed).
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        match self {
            Storage::Cpu(s) => Ok(s.as_slice().to_vec()),
            Storage::Gpu(s) => s.to_vec(),
        }
    }

    /// Element-wise op of one operand.
    pub fn unary(&self, op: UnaryOp) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.unary(op))),
            Storage::Gpu(s) => Ok(Storage::Gpu(s.unary(op)?)),
        }
    }

    /// Element-wise op of two operands broadcast by `layout`.
    pub fn binary(&self, rhs: &Storage, op: BinaryOp, layout: &BroadcastLayout) -> Result<Storage> {
        match (self, rhs) {
            (Storage::Cpu(a), Storage::Cpu(b)) => Ok(Storage::Cpu(a.binary(b, op, layout))),
            (Storage::Gpu(a), Storage::Gpu(b)) => Ok(Storage::Gpu(a.binary(b, op, layout)?)),
            _ => Err(mismatch("binary op", self, rhs)),
        }
    }

    /// Reduction of the middle axis of `[outer, len, inner]`.
    pub fn reduce(&self, op: ReduceOp, dims: ReduceDims) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.reduce(op, dims))),
            Storage::Gpu(s) => Ok(Storage::Gpu(s.reduce(op, dims)?)),
        }
    }

    /// Batched matrix product.
    pub fn matmul(&self, rhs: &Storage, spec: &MatmulSpec) -> Result<Storage> {
        match (self, rhs) {
            (Storage::Cpu(a), Storage::Cpu(b)) => Ok(Storage::Cpu(a.matmul(b, spec))),
            (Storage::Gpu(a), Storage::Gpu(b)) => Ok(Storage::Gpu(a.matmul(b, spec)?)),
            _ => Err(mismatch("matmul", self, rhs)),
        }
    }

    /// `self @ rhs + bias` (rows) for plain 2-D operands on the CPU; `None` on devices
    /// without the fused form (the caller adds the bias after the product).
    pub fn matmul_bias(&self, rhs: &Storage, bias: &Storage, spec: &MatmulSpec) -> Option<Storage> {
        match (self, rhs, bias) {
            (Storage::Cpu(a), Storage::Cpu(b), Storage::Cpu(c)) => {
                Some(Storage::Cpu(a.matmul_bias(b, c, spec)))
            }
            _ => None,
        }
    }

    /// `self += lhs^T @ rhs` in place for 2-D operands (`lhs` `[k, m]`, `rhs` `[k, n]`,
    /// `self` `[m, n]`) on the CPU; false, leaving `self` as it was, on devices without
    /// the in-place form (the caller adds the product itself).
    pub fn add_transposed_product(
        &mut self,
        lhs: &Storage,
        rhs: &Storage,
        dims: (usize, usize, usize),
    ) -> bool {
        match (self, lhs, rhs) {
            (Storage::Cpu(acc), Storage::Cpu(a), Storage::Cpu(b)) => {
                acc.add_transposed_product(a, b, dims);
                true
            }
            _ => false,
        }
    }

    /// Gathers a strided view into a new contiguous buffer.
    pub fn copy_strided(&self, layout: &StridedLayout) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.copy_strided(layout))),
            Storage::Gpu(s) => Ok(Storage::Gpu(s.copy_strided(layout)?)),
        }
    }

    /// Concatenates `[rows, cols_i]` blocks side by side into `[rows, sum cols_i]`.
    pub fn cat_columns(parts: &[(&Storage, usize)], rows: usize) -> Result<Storage> {
        let first = parts
            .first()
            .ok_or_else(|| Error::invalid("cat", "no tensors to concatenate"))?;
        match first.0 {
            Storage::Cpu(_) => {
                let cpu_parts = parts
                    .iter()
                    .map(|(s, c)| match s {
                        Storage::Cpu(s) => Ok((s, *c)),
                        other => Err(mismatch("cat", first.0, other)),
                    })
                    .collect::<Result<Vec<(&cpu::CpuStorage, usize)>>>()?;
                Ok(Storage::Cpu(cpu::CpuStorage::cat_columns(&cpu_parts, rows)))
            }
            Storage::Gpu(_) => {
                let gpu_parts = parts
                    .iter()
                    .map(|(s, c)| match s {
                        Storage::Gpu(s) => Ok((s, *c)),
                        other => Err(mismatch("cat", first.0, other)),
                    })
                    .collect::<Result<Vec<(&gpu::GpuStorage, usize)>>>()?;
                Ok(Storage::Gpu(gpu::GpuStorage::cat_columns(
                    &gpu_parts, rows,
                )?))
            }
        }
    }

    /// Softmax (or log-softmax) over the last axis of `[rows, cols]`.
    pub fn softmax(&self, rows: usize, cols: usize, log: bool) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.softmax(rows, cols, log))),
            Storage::Gpu(s) => Ok(Storage::Gpu(s.softmax(rows, cols, log)?)),
        }
    }

    /// Layer normalisation over the last axis of `[rows, cols]` with affine weight and bias.
    pub fn layer_norm(
        &self,
        weight: &Storage,
        bias: &Storage,
        rows: usize,
        cols: usize,
        eps: f32,
    ) -> Result<Storage> {
        match (self, weight, bias) {
            (Storage::Cpu(x), Storage::Cpu(w), Storage::Cpu(b)) => {
                Ok(Storage::Cpu(x.layer_norm(w, b, rows, cols, eps)))
            }
            (Storage::Gpu(x), Storage::Gpu(w), Storage::Gpu(b)) => {
                Ok(Storage::Gpu(x.layer_norm(w, b, rows, cols, eps)?))
            }
            (x, w, b) => {
                let odd = if !x.device().same(&w.device()) { w } else { b };
                Err(mismatch("layer_norm", x, odd))
            }
        }
    }
}
