//! The fused model kernels (attention, counter-based sampling, batched eigh, Adam): their
//! descriptors and the dispatch from [`Storage`] to each backend.
//!
//! These are primitives beside the element-wise/reduction/matmul set of [`super::ops`]:
//! each is one kernel (or one small family) per device, with the CPU version as the
//! reference the GPU must match.

use super::{mismatch, Storage};
use crate::error::Result;
use crate::tensor::Device;

/// One fused causal attention call: queries `[batch_heads, q_len, head_dim]` against
/// keys and values `[batch_heads, kv_len, head_dim]`, all contiguous.
///
/// Query row `i` attends to keys `0..=query_offset + i` (plain causal attention has
/// `query_offset = 0` and `q_len = kv_len`; a KV-cache step has `query_offset =` the
/// number of cached positions before the new rows).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttentionSpec {
    /// Product of the batch and head axes.
    pub batch_heads: usize,
    /// Query rows per head.
    pub q_len: usize,
    /// Key/value rows per head.
    pub kv_len: usize,
    /// Features per head.
    pub head_dim: usize,
    /// Multiplier of q.k before the softmax (usually 1/sqrt(head_dim)).
    pub scale: f32,
    /// Absolute position of query row 0.
    pub query_offset: usize,
    /// Rows allotted to each head in the k and v buffers (`>= kv_len`): `kv_len` for
    /// dense tensors, more for a KV cache with spare capacity.
    pub kv_stride: usize,
}

impl AttentionSpec {
    /// Number of keys query row `i` attends to.
    #[inline]
    pub fn keys_for(&self, i: usize) -> usize {
        (self.query_offset + i + 1).min(self.kv_len)
    }
}

/// Where each head's rows sit in a buffer: row `r` of head `bh` (of `batch * heads`)
/// starts at `(bh / heads) * batch_stride + (bh % heads) * head_stride + offset +
/// r * row_stride` and holds `head_dim` consecutive values. Distinct (head, row) pairs
/// address disjoint spans in every layout built here.
#[derive(Clone, Copy, Debug)]
pub(crate) struct HeadRows {
    /// Heads per batch entry (1 for dense `[batch * heads, rows, d]`).
    pub(crate) heads: usize,
    /// Distance between batch entries.
    pub(crate) batch_stride: usize,
    /// Distance between the heads of one batch entry.
    pub(crate) head_stride: usize,
    /// Distance between rows of one head.
    pub(crate) row_stride: usize,
    /// Index of row 0 of head 0.
    pub(crate) offset: usize,
}

impl HeadRows {
    /// Dense `[batch_heads, rows_per_head, d]`.
    pub(crate) fn dense(rows_per_head: usize, d: usize) -> Self {
        HeadRows {
            heads: 1,
            batch_stride: rows_per_head * d,
            head_stride: 0,
            row_stride: d,
            offset: 0,
        }
    }

    /// Block `part` of `parts` in `[batch, time, parts * heads * d]`: each time step holds
    /// `parts` blocks of `heads * d` values, heads side by side in each.
    pub(crate) fn packed(parts: usize, part: usize, heads: usize, time: usize, d: usize) -> Self {
        let width = heads * d;
        HeadRows {
            heads,
            batch_stride: time * parts * width,
            head_stride: d,
            row_stride: parts * width,
            offset: part * width,
        }
    }

    /// Index of row `r` of head `bh`.
    pub(crate) fn at(&self, bh: usize, r: usize) -> usize {
        (bh / self.heads) * self.batch_stride
            + (bh % self.heads) * self.head_stride
            + self.offset
            + r * self.row_stride
    }
}

/// Layouts of one attention call's operands.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AttentionLayout {
    pub(crate) q: HeadRows,
    pub(crate) k: HeadRows,
    pub(crate) v: HeadRows,
    /// The output, and the output gradient in backward.
    pub(crate) out: HeadRows,
}

impl AttentionLayout {
    /// Dense q and output `[bh, q_len, d]`, k and v `[bh, kv_stride, d]`.
    pub(crate) fn dense(spec: &AttentionSpec) -> Self {
        let d = spec.head_dim;
        let q = HeadRows::dense(spec.q_len, d);
        let kv = HeadRows::dense(spec.kv_stride, d);
        AttentionLayout {
            q,
            k: kv,
            v: kv,
            out: q,
        }
    }

    /// q, k, v read from one packed `[batch, time, 3 * heads * d]` projection; output
    /// `[batch, time, heads * d]`.
    pub(crate) fn packed(heads: usize, spec: &AttentionSpec) -> Self {
        let (t, d) = (spec.q_len, spec.head_dim);
        AttentionLayout {
            q: HeadRows::packed(3, 0, heads, t, d),
            k: HeadRows::packed(3, 1, heads, t, d),
            v: HeadRows::packed(3, 2, heads, t, d),
            out: HeadRows::packed(1, 0, heads, t, d),
        }
    }
}

/// A counter-based random stream: `(seed, offset)` names it, the element index is the
/// counter (see [`super::philox`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SampleSpec {
    /// Philox key.
    pub seed: u64,
    /// Stream selector (counter words 2 and 3).
    pub offset: u64,
    /// Index of the stream element the first output value takes (output `i` is element
    /// `start + i`), so a slice of a long stream costs only its own length.
    pub start: u64,
}

/// A batch of symmetric `[n, n]` matrices, contiguous.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EighSpec {
    /// Number of matrices.
    pub batch: usize,
    /// Order of each matrix.
    pub n: usize,
}

/// Hyper-parameters of one fused Adam/AdamW update of one parameter tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamStepSpec {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the first-moment average.
    pub beta1: f32,
    /// Decay of the second-moment average.
    pub beta2: f32,
    /// Added to sqrt(v_hat) in the denominator.
    pub eps: f32,
    /// Weight decay coefficient (0 disables it).
    pub weight_decay: f32,
    /// AdamW (decoupled: p -= lr wd p) instead of an L2 term added to the gradient.
    pub decoupled: bool,
    /// Bias correction of m: 1 - beta1^step.
    pub bias_correction1: f32,
    /// Bias correction of v: 1 - beta2^step.
    pub bias_correction2: f32,
}

impl Storage {
    /// Causal attention forward: the output `[batch_heads, q_len, head_dim]` and the
    /// per-row log-sum-exp of the scaled scores `[batch_heads, q_len]`.
    pub fn attention_forward(
        q: &Storage,
        k: &Storage,
        v: &Storage,
        spec: &AttentionSpec,
    ) -> Result<(Storage, Storage)> {
        match (q, k, v) {
            (Storage::Cpu(q), Storage::Cpu(k), Storage::Cpu(v)) => {
                let (o, lse) = super::cpu::CpuStorage::attention_forward(q, k, v, spec);
                Ok((Storage::Cpu(o), Storage::Cpu(lse)))
            }
            (Storage::Gpu(q), Storage::Gpu(k), Storage::Gpu(v)) => {
                let (o, lse) = super::gpu::GpuStorage::attention_forward(q, k, v, spec)?;
                Ok((Storage::Gpu(o), Storage::Gpu(lse)))
            }
            (q, k, v) => Err(first_mismatch("causal_attention", &[q, k, v])),
        }
    }

    /// Causal self-attention over a packed projection `[batch, time, 3 * heads * d]`, read
    /// in place: the output `[batch, time, heads * d]` and the log-sum-exp
    /// `[batch * heads, time]`.
    pub fn attention_packed_forward(
        qkv: &Storage,
        heads: usize,
        spec: &AttentionSpec,
    ) -> Result<(Storage, Storage)> {
        match qkv {
            Storage::Cpu(x) => {
                let (o, lse) = super::cpu::CpuStorage::attention_packed_forward(x, heads, spec);
                Ok((Storage::Cpu(o), Storage::Cpu(lse)))
            }
            Storage::Gpu(x) => {
                let (o, lse) = super::gpu::GpuStorage::attention_packed_forward(x, heads, spec)?;
                Ok((Storage::Gpu(o), Storage::Gpu(lse)))
            }
        }
    }

    /// The packed projection's gradient `[batch, time, 3 * heads * d]` for
    /// [`Storage::attention_packed_forward`], from its output, log-sum-exp and output
    /// gradient.
    pub fn attention_packed_backward(
        qkv: &Storage,
        out: &Storage,
        lse: &Storage,
        d_out: &Storage,
        heads: usize,
        spec: &AttentionSpec,
    ) -> Result<Storage> {
        match (qkv, out, lse, d_out) {
            (Storage::Cpu(x), Storage::Cpu(o), Storage::Cpu(lse), Storage::Cpu(g)) => {
                Ok(Storage::Cpu(
                    super::cpu::CpuStorage::attention_packed_backward(x, o, lse, g, heads, spec),
                ))
            }
            (Storage::Gpu(x), Storage::Gpu(o), Storage::Gpu(lse), Storage::Gpu(g)) => {
                Ok(Storage::Gpu(
                    super::gpu::GpuStorage::attention_packed_backward(x, o, lse, g, heads, spec)?,
                ))
            }
            (x, o, lse, g) => Err(first_mismatch(
                "causal_attention_packed backward",
                &[x, o, lse, g],
            )),
        }
    }

    /// Causal attention backward from the saved output and log-sum-exp: (dq, dk, dv).
    #[allow(clippy::too_many_arguments)]
    pub fn attention_backward(
        q: &Storage,
        k: &Storage,
        v: &Storage,
        out: &Storage,
        lse: &Storage,
        d_out: &Storage,
        spec: &AttentionSpec,
    ) -> Result<(Storage, Storage, Storage)> {
        match (q, k, v, out, lse, d_out) {
            (
                Storage::Cpu(q),
                Storage::Cpu(k),
                Storage::Cpu(v),
                Storage::Cpu(o),
                Storage::Cpu(lse),
                Storage::Cpu(g),
            ) => {
                let (dq, dk, dv) =
                    super::cpu::CpuStorage::attention_backward(q, k, v, o, lse, g, spec);
                Ok((Storage::Cpu(dq), Storage::Cpu(dk), Storage::Cpu(dv)))
            }
            (
                Storage::Gpu(q),
                Storage::Gpu(k),
                Storage::Gpu(v),
                Storage::Gpu(o),
                Storage::Gpu(lse),
                Storage::Gpu(g),
            ) => {
                let (dq, dk, dv) =
                    super::gpu::GpuStorage::attention_backward(q, k, v, o, lse, g, spec)?;
                Ok((Storage::Gpu(dq), Storage::Gpu(dk), Storage::Gpu(dv)))
            }
            (q, k, v, o, lse, g) => Err(first_mismatch(
                "causal_attention backward",
                &[q, k, v, o, lse, g],
            )),
        }
    }

    /// `len` standard normals of stream `sample` on `device`.
    pub fn randn(len: usize, sample: SampleSpec, device: &Device) -> Result<Storage> {
        match device {
            Device::Cpu => Ok(Storage::Cpu(super::cpu::CpuStorage::randn(len, sample))),
            Device::Gpu(ctx) => Ok(Storage::Gpu(super::gpu::GpuStorage::randn(
                ctx, len, sample,
            )?)),
        }
    }

    /// `mu + exp(0.5 logvar) * eps` with eps the normals of stream `sample`.
    pub fn reparameterize(mu: &Storage, logvar: &Storage, sample: SampleSpec) -> Result<Storage> {
        match (mu, logvar) {
            (Storage::Cpu(mu), Storage::Cpu(lv)) => Ok(Storage::Cpu(
                super::cpu::CpuStorage::reparameterize(mu, lv, sample),
            )),
            (Storage::Gpu(mu), Storage::Gpu(lv)) => Ok(Storage::Gpu(
                super::gpu::GpuStorage::reparameterize(mu, lv, sample)?,
            )),
            (a, b) => Err(mismatch("reparameterize", a, b)),
        }
    }

    /// Eigen-decomposition of each symmetric matrix: eigenvalues ascending `[batch, n]`
    /// and eigenvectors as columns `[batch, n, n]`.
    pub fn eigh(&self, spec: EighSpec) -> Result<(Storage, Storage)> {
        match self {
            Storage::Cpu(a) => {
                let (w, v) = a.eigh(spec);
                Ok((Storage::Cpu(w), Storage::Cpu(v)))
            }
            Storage::Gpu(a) => {
                let (w, v) = a.eigh(spec)?;
                Ok((Storage::Gpu(w), Storage::Gpu(v)))
            }
        }
    }

    /// One fused Adam update: the new (param, m, v). The moments are consumed so that a
    /// backend may update their buffers in place.
    pub fn adam_step(
        param: &Storage,
        grad: &Storage,
        m: Storage,
        v: Storage,
        spec: &AdamStepSpec,
    ) -> Result<(Storage, Storage, Storage)> {
        match (param, grad, m, v) {
            (Storage::Cpu(p), Storage::Cpu(g), Storage::Cpu(m), Storage::Cpu(v)) => {
                let (p, m, v) = super::cpu::CpuStorage::adam_step(p, g, m, v, spec);
                Ok((Storage::Cpu(p), Storage::Cpu(m), Storage::Cpu(v)))
            }
            (Storage::Gpu(p), Storage::Gpu(g), Storage::Gpu(m), Storage::Gpu(v)) => {
                let (p, m, v) = super::gpu::GpuStorage::adam_step(p, g, &m, &v, spec)?;
                Ok((Storage::Gpu(p), Storage::Gpu(m), Storage::Gpu(v)))
            }
            (p, g, m, v) => Err(first_mismatch("adam_step", &[p, g, &m, &v])),
        }
    }
}

/// The mismatch error for the first operand on another device than the first one.
pub(super) fn first_mismatch(op: &'static str, operands: &[&Storage]) -> crate::error::Error {
    let Some(&first) = operands.first() else {
        return crate::error::Error::invalid(op, "no operands");
    };
    let other = operands
        .iter()
        .find(|s| std::mem::discriminant(**s) != std::mem::discriminant(first))
        .copied()
        .unwrap_or(first);
    mismatch(op, first, other)
}
