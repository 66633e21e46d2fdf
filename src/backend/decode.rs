//! One sequence's autoregressive rollout through a pre-norm decoder-only transformer with
//! a Gaussian next-frame head, as one backend op ([`Storage::decode_rollout`]).
//!
//! A generation step at batch 1 is a few hundred tiny ops; through tensors each one pays
//! for shape checks, graph bookkeeping and a pooled buffer, about a quarter of a 128-step
//! rollout on the CPU (perf, 2026-12-21). Here the whole rollout is one call: the CPU
//! runs it over preallocated buffers ([`super::cpu`]'s `decode`); other devices compose
//! their own kernels (`generic_rollout`). Both compute every value with the ops and
//! the order of the tensor path (`BehaviorTransformer::forward_cached` then the sample),
//! so a sequence decoded here has the bits it has in a batch.

use super::{MatmulSpec, SampleSpec, Storage, UnaryOp};
use crate::backend::fused::AttentionSpec;
use crate::backend::ops::{BinaryOp, BlockCopy, BroadcastLayout, StridedLayout};
use crate::error::{Error, Result};

const OP: &str = "Storage::decode_rollout";

/// A linear layer `y = x @ weight + bias`, the weight `[inputs, outputs]` row-major.
#[derive(Clone, Copy, Debug)]
pub struct LinearWeights<'a> {
    /// `[inputs, outputs]`.
    pub weight: &'a Storage,
    /// `[outputs]`.
    pub bias: &'a Storage,
}

/// A layer norm over the last axis.
#[derive(Clone, Copy, Debug)]
pub struct NormWeights<'a> {
    /// Per-feature gain.
    pub weight: &'a Storage,
    /// Per-feature offset.
    pub bias: &'a Storage,
    /// Added to the variance.
    pub eps: f32,
}

/// One block: `x + proj(attn(qkv(ln1 x)))`, then `x + fc2(gelu(fc1(ln2 x)))`.
#[derive(Clone, Copy, Debug)]
pub struct BlockWeights<'a> {
    /// Norm before attention.
    pub ln1: NormWeights<'a>,
    /// Fused query/key/value projection `[width, 3 width]` (q, k, v thirds; head `h`
    /// owns columns `h * head_dim..` of each).
    pub qkv: LinearWeights<'a>,
    /// Output projection `[width, width]`.
    pub proj: LinearWeights<'a>,
    /// Norm before the MLP.
    pub ln2: NormWeights<'a>,
    /// `[width, mlp_width]`, followed by GELU (tanh form).
    pub fc1: LinearWeights<'a>,
    /// `[mlp_width, width]`.
    pub fc2: LinearWeights<'a>,
}

/// The whole model: input projection plus learned positions, blocks, final norm, head.
#[derive(Clone, Debug)]
pub struct DecoderWeights<'a> {
    /// `[frame, width]`.
    pub input: LinearWeights<'a>,
    /// `[context, width]`, row `i` added at position `i`.
    pub position: &'a Storage,
    /// The blocks, in order.
    pub blocks: Vec<BlockWeights<'a>>,
    /// Norm before the head.
    pub final_norm: NormWeights<'a>,
    /// `[width, 2 frame]`: the mean's step from the input frame, then the raw log-variance.
    pub head: LinearWeights<'a>,
}

/// Sizes of the model and of the rollout.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecoderShape {
    /// Values per frame.
    pub frame: usize,
    /// Width of the residual stream.
    pub width: usize,
    /// Attention heads (dividing `width`).
    pub heads: usize,
    /// Hidden width of each MLP.
    pub mlp_width: usize,
    /// Positions with an embedding.
    pub context: usize,
}

/// How the head's raw log-variance `r` is bounded: `tanh(r * (1 / half_range)) *
/// half_range + center`, each product and sum rounded as written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogVarBound {
    /// Half the width of the log-variance's range.
    pub half_range: f32,
    /// Middle of the range.
    pub center: f32,
}

/// How each next frame is drawn from its predicted Gaussian.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrameDraw {
    /// The mean.
    Mean,
    /// `((exp(logvar * 0.5) * eps) * temperature) + mean`, with the `frame` normals of
    /// generated frame `j` taken from Philox stream `(seed, offset j)` at element `start`.
    Temperature {
        /// Multiplier of the standard deviation.
        temperature: f32,
        /// Philox key.
        seed: u64,
        /// Stream element of the first noise value of every frame.
        start: u64,
    },
}

/// One rollout: `steps` frames generated after a normalised prefix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutSpec {
    /// Model sizes.
    pub shape: DecoderShape,
    /// The log-variance bound of the head.
    pub logvar: LogVarBound,
    /// Sampling of each frame.
    pub draw: FrameDraw,
    /// Frames to generate (at least 1).
    pub steps: usize,
}

impl DecoderShape {
    /// Features per head.
    pub fn head_dim(&self) -> usize {
        self.width / self.heads.max(1)
    }

    /// The softmax scale 1/sqrt(head_dim), computed as the attention layer does.
    pub(crate) fn scale(&self) -> f32 {
        1.0 / (self.head_dim() as f32).sqrt()
    }
}

impl Storage {
    /// The prefix (`p >= 1` normalised frames, `p * frame` values on the host) followed by
    /// `spec.steps` generated frames, `(p + steps) * frame` values: the prefix runs
    /// through the model at once, then each drawn frame is fed back, with every block's
    /// keys and values kept (the result of `forward_cached` and its sample, bit for bit).
    pub fn decode_rollout(
        weights: &DecoderWeights,
        spec: &RolloutSpec,
        prefix: &[f32],
    ) -> Result<Vec<f32>> {
        check(weights, spec, prefix)?;
        let mut all = vec![weights.position, weights.input.weight, weights.input.bias];
        all.extend([weights.head.weight, weights.head.bias]);
        all.extend([weights.final_norm.weight, weights.final_norm.bias]);
        for b in &weights.blocks {
            all.extend([b.ln1.weight, b.ln1.bias, b.ln2.weight, b.ln2.bias]);
            for l in [b.qkv, b.proj, b.fc1, b.fc2] {
                all.extend([l.weight, l.bias]);
            }
        }
        let cpu = all.iter().all(|s| matches!(s, Storage::Cpu(_)));
        let gpu = all.iter().all(|s| matches!(s, Storage::Gpu(_)));
        match (cpu, gpu) {
            (true, _) => Ok(super::cpu::decode::rollout(weights, spec, prefix)),
            (_, true) => generic_rollout(weights, spec, prefix),
            _ => Err(super::fused::first_mismatch(OP, &all)),
        }
    }
}

/// Checks every weight's length against `spec.shape` and the prefix against the context.
fn check(weights: &DecoderWeights, spec: &RolloutSpec, prefix: &[f32]) -> Result<()> {
    let DecoderShape {
        frame,
        width,
        heads,
        mlp_width,
        context,
    } = spec.shape;
    if frame == 0 || width == 0 || heads == 0 || mlp_width == 0 || !width.is_multiple_of(heads) {
        return Err(Error::invalid(
            OP,
            format!(
                "sizes must be positive with heads dividing the width, got {:?}",
                spec.shape
            ),
        ));
    }
    if prefix.is_empty() || !prefix.len().is_multiple_of(frame) {
        return Err(Error::shape(
            OP,
            format!(
                "a prefix of {} values is not whole frames of {frame}",
                prefix.len()
            ),
        ));
    }
    let p = prefix.len() / frame;
    if spec.steps == 0 || p + spec.steps - 1 > context {
        return Err(Error::invalid(
            OP,
            format!(
                "{p} prefix frames and {} generated need {} positions; the context is {context} (and steps must be > 0)",
                spec.steps,
                p + spec.steps.max(1) - 1
            ),
        ));
    }
    let sized = |name: &str, s: &Storage, len: usize| -> Result<()> {
        if s.len() == len {
            Ok(())
        } else {
            Err(Error::shape(
                OP,
                format!(
                    "{name} holds {} values, the shape {:?} needs {len}",
                    s.len(),
                    spec.shape
                ),
            ))
        }
    };
    let linear = |name: &str, l: &LinearWeights, (i, o): (usize, usize)| -> Result<()> {
        sized(&format!("{name} weight"), l.weight, i * o)?;
        sized(&format!("{name} bias"), l.bias, o)
    };
    let norm = |name: &str, n: &NormWeights| -> Result<()> {
        sized(&format!("{name} weight"), n.weight, width)?;
        sized(&format!("{name} bias"), n.bias, width)
    };
    linear("input", &weights.input, (frame, width))?;
    sized("position", weights.position, context * width)?;
    for (i, b) in weights.blocks.iter().enumerate() {
        norm(&format!("block {i} ln1"), &b.ln1)?;
        linear(&format!("block {i} qkv"), &b.qkv, (width, 3 * width))?;
        linear(&format!("block {i} proj"), &b.proj, (width, width))?;
        norm(&format!("block {i} ln2"), &b.ln2)?;
        linear(&format!("block {i} fc1"), &b.fc1, (width, mlp_width))?;
        linear(&format!("block {i} fc2"), &b.fc2, (mlp_width, width))?;
    }
    norm("final norm", &weights.final_norm)?;
    linear("head", &weights.head, (width, 2 * frame))
}

/// One untransposed `[rows, inputs] @ [inputs, outputs]` product.
fn product(rows: usize, inputs: usize, outputs: usize) -> MatmulSpec {
    MatmulSpec {
        batch: 1,
        m: rows,
        n: outputs,
        k: inputs,
        lhs_batch_stride: 0,
        rhs_batch_stride: 0,
        lhs_transposed: false,
        rhs_transposed: false,
    }
}

/// `x @ w + b` for `rows` rows.
fn linear(
    x: &Storage,
    l: &LinearWeights,
    (rows, inputs, outputs): (usize, usize, usize),
) -> Result<Storage> {
    x.matmul_bias(l.weight, l.bias, &product(rows, inputs, outputs))
}

/// Element-wise `a op b` of two dense operands of `len` values.
fn dense(a: &Storage, b: &Storage, op: BinaryOp, len: usize) -> Result<Storage> {
    a.binary(
        b,
        op,
        &BroadcastLayout {
            out_shape: vec![len],
            lhs_strides: vec![1],
            rhs_strides: vec![1],
        },
    )
}

/// `[rows, cols]` at `offset` of `s` with row stride `stride`, as a dense copy.
fn block(
    s: &Storage,
    (rows, cols): (usize, usize),
    stride: usize,
    offset: usize,
) -> Result<Storage> {
    s.copy_strided(&StridedLayout {
        shape: vec![rows, cols],
        strides: vec![stride, 1],
        offset,
    })
}

/// The rollout composed of the device's own kernels, one op per step of the tensor path
/// (the GPU's implementation; it runs on the CPU too, as the fused path's reference).
pub(crate) fn generic_rollout(
    weights: &DecoderWeights,
    spec: &RolloutSpec,
    prefix: &[f32],
) -> Result<Vec<f32>> {
    let shape = spec.shape;
    let (f, w, heads, d) = (shape.frame, shape.width, shape.heads, shape.head_dim());
    let device = weights.position.device();
    let p = prefix.len() / f;
    let cap = shape.context;
    let mut caches = Vec::with_capacity(weights.blocks.len());
    for _ in &weights.blocks {
        caches.push((
            Storage::full(heads * cap * d, 0.0, &device)?,
            Storage::full(heads * cap * d, 0.0, &device)?,
        ));
    }
    // Every frame stays on the device until the end: one read back, not one per step.
    let mut frames = Storage::full((p + spec.steps) * f, 0.0, &device)?;
    let mut x = Storage::from_vec(prefix.to_vec(), &device)?;
    let frame_rows = |count: usize, at: usize| BlockCopy {
        rows: 1,
        cols: count * f,
        src_offset: 0,
        src_stride: count * f,
        dst_offset: at * f,
        dst_stride: count * f,
        add: false,
    };
    frames.copy_block_into(&x, &frame_rows(p, 0))?;
    let mut rows = p;
    let mut len = 0;
    for j in 0..spec.steps {
        // Embedding of the new rows at positions len..len + rows.
        let position = block(weights.position, (rows, w), w, len * w)?;
        let mut h = dense(
            &linear(&x, &weights.input, (rows, f, w))?,
            &position,
            BinaryOp::Add,
            rows * w,
        )?;
        for (b, (kc, vc)) in weights.blocks.iter().zip(caches.iter_mut()) {
            let n1 = h.layer_norm(b.ln1.weight, b.ln1.bias, rows, w, b.ln1.eps)?;
            let third = |i: usize| -> Result<Storage> {
                let spec = product(rows, w, w);
                let part =
                    n1.matmul_bias_columns(b.qkv.weight, b.qkv.bias, &spec, (i * w, 3 * w))?;
                // [rows, heads, d] -> [heads, rows, d].
                part.copy_strided(&StridedLayout {
                    shape: vec![heads, rows, d],
                    strides: vec![d, w, 1],
                    offset: 0,
                })
            };
            let (q, k, v) = (third(0)?, third(1)?, third(2)?);
            let append = BlockCopy {
                rows: heads,
                cols: rows * d,
                src_offset: 0,
                src_stride: rows * d,
                dst_offset: len * d,
                dst_stride: cap * d,
                add: false,
            };
            kc.copy_block_into(&k, &append)?;
            vc.copy_block_into(&v, &append)?;
            let attention = AttentionSpec {
                batch_heads: heads,
                q_len: rows,
                kv_len: len + rows,
                head_dim: d,
                scale: shape.scale(),
                query_offset: len,
                kv_stride: cap,
            };
            let (y, _) = Storage::attention_forward(&q, kc, vc, &attention)?;
            // [heads, rows, d] -> [rows, heads * d].
            let merged = y.copy_strided(&StridedLayout {
                shape: vec![rows, heads, d],
                strides: vec![d, rows * d, 1],
                offset: 0,
            })?;
            let a = linear(&merged, &b.proj, (rows, w, w))?;
            h = dense(&h, &a, BinaryOp::Add, rows * w)?;
            let n2 = h.layer_norm(b.ln2.weight, b.ln2.bias, rows, w, b.ln2.eps)?;
            let hidden = linear(&n2, &b.fc1, (rows, w, shape.mlp_width))?.unary(UnaryOp::Gelu)?;
            let m = linear(&hidden, &b.fc2, (rows, shape.mlp_width, w))?;
            h = dense(&h, &m, BinaryOp::Add, rows * w)?;
        }
        len += rows;
        // The last row's next-frame Gaussian.
        let last = block(&h, (1, w), w, (rows - 1) * w)?;
        let x_last = block(&x, (1, f), f, (rows - 1) * f)?;
        let normed = last.layer_norm(
            weights.final_norm.weight,
            weights.final_norm.bias,
            1,
            w,
            weights.final_norm.eps,
        )?;
        let out = linear(&normed, &weights.head, (1, w, 2 * f))?;
        let delta = block(&out, (1, f), 2 * f, 0)?;
        let raw = block(&out, (1, f), 2 * f, f)?;
        let bound = spec.logvar;
        let logvar = raw
            .unary(UnaryOp::MulScalar(1.0 / bound.half_range))?
            .unary(UnaryOp::Tanh)?
            .unary(UnaryOp::MulScalar(bound.half_range))?
            .unary(UnaryOp::AddScalar(bound.center))?;
        let mean = dense(&x_last, &delta, BinaryOp::Add, f)?;
        let next = match spec.draw {
            FrameDraw::Mean => mean,
            FrameDraw::Temperature {
                temperature,
                seed,
                start,
            } => {
                let eps = Storage::randn(
                    f,
                    SampleSpec {
                        seed,
                        offset: j as u64,
                        start,
                    },
                    &device,
                )?;
                let scaled = dense(
                    &logvar.unary(UnaryOp::MulScalar(0.5))?.unary(UnaryOp::Exp)?,
                    &eps,
                    BinaryOp::Mul,
                    f,
                )?
                .unary(UnaryOp::MulScalar(temperature))?;
                dense(&scaled, &mean, BinaryOp::Add, f)?
            }
        };
        frames.copy_block_into(&next, &frame_rows(1, p + j))?;
        x = next;
        rows = 1;
    }
    frames.to_vec()
}
