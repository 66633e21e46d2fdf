//! Storage per device and the one dispatch point from tensor ops to kernels.
//!
//! [`Storage`] is the backend contract: the storage trait of the design notes, written as
//! an enum so that every op matches every variant once, and a backend that lacks an op
//! does not compile. Every method is implemented by every backend, the fused ones
//! included (layer norm forward and backward, packed attention, matmul with a bias,
//! products and block copies accumulated in place), and returns a `Result`, never an
//! `Option` asking the caller to compose a fallback: the tensor and model layers never
//! ask which device they are on (a test below holds them to it). The CPU backend is the
//! reference; the GPU backend must agree with it within each op's tolerance (see
//! kernels-tests). Operands on different devices give [`Error::DeviceMismatch`].

pub mod cpu;
pub mod decode;
pub mod fused;
pub mod gpu;
pub(crate) mod op_table;
pub mod ops;
pub mod philox;

use crate::error::{Error, Result};
use crate::tensor::Device;
pub use fused::{AdamStepSpec, AttentionSpec, EighSpec, SampleSpec};
pub use ops::{
    BinaryOp, BlockCopy, BroadcastLayout, Derivative, MatmulSpec, ReduceDims, ReduceOp,
    StridedLayout, UnaryOp, WithBinaryFn, WithUnaryFn,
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

    /// `self @ rhs + bias` (bias `[n]` added to every row) for one untransposed 2-D
    /// product, the bias added as the product is stored.
    pub fn matmul_bias(&self, rhs: &Storage, bias: &Storage, spec: &MatmulSpec) -> Result<Storage> {
        if spec.batch != 1 || spec.lhs_transposed || spec.rhs_transposed || bias.len() != spec.n {
            return Err(Error::invalid(
                "matmul_bias",
                format!(
                    "needs one untransposed 2-D product and a bias per column, got {spec:?} and {} bias values",
                    bias.len()
                ),
            ));
        }
        match (self, rhs, bias) {
            (Storage::Cpu(a), Storage::Cpu(b), Storage::Cpu(c)) => {
                Ok(Storage::Cpu(a.matmul_bias(b, c, spec)))
            }
            (Storage::Gpu(a), Storage::Gpu(b), Storage::Gpu(c)) => {
                Ok(Storage::Gpu(a.matmul_bias(b, c, spec)?))
            }
            (a, b, c) => Err(fused::first_mismatch("matmul_bias", &[a, b, c])),
        }
    }

    /// [`matmul_bias`](Storage::matmul_bias) against columns `start..start + spec.n` of a
    /// row-major `[spec.k, cols]` weight and of its `[cols]` bias: read in place on the
    /// CPU (the bits of a product with a copy of the block), copied out on a GPU.
    pub fn matmul_bias_columns(
        &self,
        rhs: &Storage,
        bias: &Storage,
        spec: &MatmulSpec,
        (start, cols): (usize, usize),
    ) -> Result<Storage> {
        const OP: &str = "matmul_bias_columns";
        if spec.batch != 1
            || spec.lhs_transposed
            || spec.rhs_transposed
            || start + spec.n > cols
            || rhs.len() != spec.k * cols
            || bias.len() != cols
        {
            return Err(Error::invalid(
                OP,
                format!(
                    "needs one untransposed 2-D product on columns {start}..{} of a [{}, {cols}] weight with {cols} bias values, got {spec:?}, {} weight and {} bias values",
                    start + spec.n,
                    spec.k,
                    rhs.len(),
                    bias.len()
                ),
            ));
        }
        match (self, rhs, bias) {
            (Storage::Cpu(a), Storage::Cpu(b), Storage::Cpu(c)) => Ok(Storage::Cpu(
                a.matmul_bias_columns(b, c, spec, (start, cols)),
            )),
            (Storage::Gpu(_), Storage::Gpu(_), Storage::Gpu(_)) => {
                // The GPU kernel reads a contiguous weight: copy the block out first (on
                // the device, the same values as narrowing the tensor).
                let (k, n) = (spec.k, spec.n);
                let weight = rhs.copy_strided(&StridedLayout {
                    shape: vec![k, n],
                    strides: vec![cols, 1],
                    offset: start,
                })?;
                let bias = bias.copy_strided(&StridedLayout {
                    shape: vec![n],
                    strides: vec![1],
                    offset: start,
                })?;
                self.matmul_bias(&weight, &bias, spec)
            }
            (a, b, c) => Err(fused::first_mismatch(OP, &[a, b, c])),
        }
    }

    /// `self += lhs^T @ rhs` in place for 2-D operands (`lhs` `[k, m]`, `rhs` `[k, n]`,
    /// `self` `[m, n]`): the product is added as it is computed, with no product-sized
    /// temporary.
    pub fn add_transposed_product(
        &mut self,
        lhs: &Storage,
        rhs: &Storage,
        (m, n, k): (usize, usize, usize),
    ) -> Result<()> {
        const OP: &str = "add_transposed_product";
        if self.len() != m * n || lhs.len() < k * m || rhs.len() < k * n {
            return Err(Error::invalid(
                OP,
                format!(
                    "[{k}, {m}]^T @ [{k}, {n}] onto [{m}, {n}] from buffers of {}, {} and {} values",
                    lhs.len(),
                    rhs.len(),
                    self.len()
                ),
            ));
        }
        match (&mut *self, lhs, rhs) {
            (Storage::Cpu(acc), Storage::Cpu(a), Storage::Cpu(b)) => {
                acc.add_transposed_product(a, b, (m, n, k));
                Ok(())
            }
            (Storage::Gpu(acc), Storage::Gpu(a), Storage::Gpu(b)) => {
                acc.add_transposed_product(a, b, (m, n, k))
            }
            (acc, a, b) => Err(fused::first_mismatch(OP, &[&*acc, a, b])),
        }
    }

    /// Writes (or adds) the block `block` of `src` into this buffer in place.
    pub fn copy_block_into(&mut self, src: &Storage, block: &BlockCopy) -> Result<()> {
        block.check(src.len(), self.len())?;
        match (&mut *self, src) {
            (Storage::Cpu(dst), Storage::Cpu(src)) => {
                dst.copy_block_into(src, block);
                Ok(())
            }
            (Storage::Gpu(dst), Storage::Gpu(src)) => dst.copy_block_into(src, block),
            (dst, src) => Err(mismatch("block copy", dst, src)),
        }
    }

    /// `self += rhs` element by element, in place (equal lengths).
    pub fn add_assign(&mut self, rhs: &Storage) -> Result<()> {
        if self.len() != rhs.len() {
            return Err(Error::invalid(
                "add_assign",
                format!("{} values += {} values", self.len(), rhs.len()),
            ));
        }
        self.copy_block_into(rhs, &BlockCopy::whole(rhs.len(), true))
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

    /// The gradients (d input, d weight, d bias) of [`Storage::layer_norm`] for the
    /// output gradient `g`, in one fused pass per backend.
    pub fn layer_norm_backward(
        &self,
        weight: &Storage,
        g: &Storage,
        rows: usize,
        cols: usize,
        eps: f32,
    ) -> Result<(Storage, Storage, Storage)> {
        const OP: &str = "layer_norm backward";
        if self.len() != rows * cols || g.len() != rows * cols || weight.len() != cols {
            return Err(Error::invalid(
                OP,
                format!(
                    "[{rows}, {cols}] input and gradient with a weight per column, got {}, {} and {} values",
                    self.len(),
                    g.len(),
                    weight.len()
                ),
            ));
        }
        match (self, weight, g) {
            (Storage::Cpu(x), Storage::Cpu(w), Storage::Cpu(g)) => {
                let (dx, dw, db) = x.layer_norm_backward(w, g, rows, cols, eps);
                Ok((Storage::Cpu(dx), Storage::Cpu(dw), Storage::Cpu(db)))
            }
            (Storage::Gpu(x), Storage::Gpu(w), Storage::Gpu(g)) => {
                let (dx, dw, db) = x.layer_norm_backward(w, g, rows, cols, eps)?;
                Ok((Storage::Gpu(dx), Storage::Gpu(dw), Storage::Gpu(db)))
            }
            (x, w, g) => Err(fused::first_mismatch(OP, &[x, w, g])),
        }
    }
}

#[cfg(test)]
mod tests {
    /// The contract's other half: outside `src/backend` no code names a backend's
    /// storage or asks which device it is on, so no op can grow a device-specific path
    /// (or a slow fallback chosen at run time) above this layer.
    #[test]
    fn nothing_above_the_backend_branches_on_the_device() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let backend = root.join("backend");
        let mut dirs = vec![root.clone()];
        let mut files = 0;
        while let Some(dir) = dirs.pop() {
            for entry in std::fs::read_dir(&dir).unwrap().flatten() {
                let path = entry.path();
                if path.is_dir() {
                    if path != backend {
                        dirs.push(path);
                    }
                    continue;
                }
                if path.extension().is_none_or(|e| e != "rs") {
                    continue;
                }
                files += 1;
                let text = std::fs::read_to_string(&path).unwrap();
                for needle in [
                    "Storage::Cpu",
                    "Storage::Gpu",
                    "CpuStorage",
                    "GpuStorage",
                    ".is_cpu()",
                    ".gpu_context()",
                ] {
                    assert!(
                        !text.contains(needle),
                        "{} uses {needle}: device-specific code belongs in src/backend",
                        path.display()
                    );
                }
            }
        }
        assert!(files > 100, "{files} files scanned");
    }
}
