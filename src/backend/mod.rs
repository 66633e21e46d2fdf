//! Storage per device and the one dispatch point from tensor ops to kernels.
//!
//! [`Storage`] is the storage trait of the design notes, written as an enum so the tensor
//! layer matches once per op: every variant implements the same primitive set from
//! [`ops`]. The CPU backend is the reference; the GPU backend must agree with it within
//! each op's tolerance (see kernels-tests).

pub mod cpu;
pub mod fused;
pub mod ops;
pub mod philox;

use crate::error::{Error, Result};
use crate::tensor::Device;
pub use fused::{AdamStepSpec, AttentionSpec, EighSpec, SampleSpec};
pub use ops::{
    BinaryOp, BroadcastLayout, MatmulSpec, ReduceDims, ReduceOp, StridedLayout, UnaryOp,
};

/// Dense f32 values on one device.
#[derive(Debug)]
pub enum Storage {
    /// Host memory.
    Cpu(cpu::CpuStorage),
}

impl Storage {
    /// Moves host values onto `device`.
    pub fn from_vec(values: Vec<f32>, device: &Device) -> Result<Storage> {
        match device {
            Device::Cpu => Ok(Storage::Cpu(cpu::CpuStorage::from_vec(values))),
        }
    }

    /// `len` copies of `value` on `device`.
    pub fn full(len: usize, value: f32, device: &Device) -> Result<Storage> {
        match device {
            Device::Cpu => Ok(Storage::Cpu(cpu::CpuStorage::full(len, value))),
        }
    }

    /// Number of f32 values held.
    pub fn len(&self) -> usize {
        match self {
            Storage::Cpu(s) => s.len(),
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
        }
    }

    /// Element-wise op of one operand.
    pub fn unary(&self, op: UnaryOp) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.unary(op))),
        }
    }

    /// Element-wise op of two operands broadcast by `layout`.
    pub fn binary(&self, rhs: &Storage, op: BinaryOp, layout: &BroadcastLayout) -> Result<Storage> {
        match (self, rhs) {
            (Storage::Cpu(a), Storage::Cpu(b)) => Ok(Storage::Cpu(a.binary(b, op, layout))),
        }
    }

    /// Reduction of the middle axis of `[outer, len, inner]`.
    pub fn reduce(&self, op: ReduceOp, dims: ReduceDims) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.reduce(op, dims))),
        }
    }

    /// Batched matrix product.
    pub fn matmul(&self, rhs: &Storage, spec: &MatmulSpec) -> Result<Storage> {
        match (self, rhs) {
            (Storage::Cpu(a), Storage::Cpu(b)) => Ok(Storage::Cpu(a.matmul(b, spec))),
        }
    }

    /// Gathers a strided view into a new contiguous buffer.
    pub fn copy_strided(&self, layout: &StridedLayout) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.copy_strided(layout))),
        }
    }

    /// Concatenates `[rows, cols_i]` blocks side by side into `[rows, sum cols_i]`.
    pub fn cat_columns(parts: &[(&Storage, usize)], rows: usize) -> Result<Storage> {
        let first = parts
            .first()
            .ok_or_else(|| Error::invalid("cat", "no tensors to concatenate"))?;
        match first.0 {
            Storage::Cpu(_) => {
                let cpu_parts: Vec<(&cpu::CpuStorage, usize)> = parts
                    .iter()
                    .map(|(s, c)| match s {
                        Storage::Cpu(s) => (s, *c),
                    })
                    .collect();
                Ok(Storage::Cpu(cpu::CpuStorage::cat_columns(&cpu_parts, rows)))
            }
        }
    }

    /// Softmax (or log-softmax) over the last axis of `[rows, cols]`.
    pub fn softmax(&self, rows: usize, cols: usize, log: bool) -> Result<Storage> {
        match self {
            Storage::Cpu(s) => Ok(Storage::Cpu(s.softmax(rows, cols, log))),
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
        }
    }
}
