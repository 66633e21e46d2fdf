//! [`Storage::decode_rollout`](crate::backend::Storage::decode_rollout) on the CPU: one
//! sequence decoded over buffers allocated once per rollout, with the row kernels the
//! tensor path reaches at batch 1 (`vecmat`, the layer-norm rows, the decode attention
//! rows, the element-wise maps), so each value has that path's bits.

use super::attention::decode_attention;
use super::fast_math;
use super::layer_norm::forward_rows_dispatch;
use super::row_independent::matmul_bias_by_depth_slices;
use super::sample::fill_normals;
use super::simd::{apply_serial, map2_serial, update1_serial};
use super::vecmat::{vecmat, SINGLE_BLOCK_DEPTH};
use crate::backend::decode::{
    DecoderShape, DecoderWeights, FrameDraw, LinearWeights, NormWeights, RolloutSpec,
};
use crate::backend::{SampleSpec, Storage};
use std::ops::Range;

/// The host values of a storage the caller checked to be on the CPU.
fn host(s: &Storage) -> &[f32] {
    match s {
        Storage::Cpu(c) => c.as_slice(),
        // Invariant: decode_rollout dispatches here only when every weight is on the CPU.
        Storage::Gpu(_) => unreachable!("a GPU weight in the CPU rollout"),
    }
}

/// A linear layer's host values and sizes.
#[derive(Clone, Copy)]
struct Linear<'a> {
    w: &'a [f32],
    b: &'a [f32],
    inputs: usize,
    outputs: usize,
}

impl<'a> Linear<'a> {
    fn new(l: &LinearWeights<'a>, inputs: usize, outputs: usize) -> Self {
        Linear {
            w: host(l.weight),
            b: host(l.bias),
            inputs,
            outputs,
        }
    }

    /// Columns `cols` of `x @ w + b` for each of the rows of `x` into the same columns of
    /// `out`'s rows: the arithmetic of the tensor path's linear layer for any number of
    /// rows (one FMA chain per output up to gemm's single block; depth slices summed in
    /// order beyond, as in row-independent mode, which generation runs in).
    fn rows_into(&self, x: &[f32], cols: Range<usize>, out: &mut [f32]) {
        let (k, n) = (self.inputs, self.outputs);
        for (row, dst) in x.chunks_exact(k).zip(out.chunks_exact_mut(n)) {
            let (w, b, dst) = (
                &self.w[cols.start..],
                &self.b[cols.clone()],
                &mut dst[cols.clone()],
            );
            if k <= SINGLE_BLOCK_DEPTH {
                vecmat(row, w, n, Some(b), dst);
            } else {
                matmul_bias_by_depth_slices(row, (1, dst.len(), k), (w, n), b, 1, dst);
            }
        }
    }
}

/// A layer norm's host values.
#[derive(Clone, Copy)]
struct Norm<'a> {
    w: &'a [f32],
    b: &'a [f32],
    eps: f32,
}

impl<'a> Norm<'a> {
    fn new(n: &NormWeights<'a>) -> Self {
        Norm {
            w: host(n.weight),
            b: host(n.bias),
            eps: n.eps,
        }
    }

    fn rows_into(&self, x: &[f32], out: &mut [f32]) {
        forward_rows_dispatch(x, self.w, self.b, self.eps, out);
    }
}

/// One block's host weights and its key/value cache `[heads, capacity, head_dim]` each.
struct Block<'a> {
    ln1: Norm<'a>,
    qkv: Linear<'a>,
    proj: Linear<'a>,
    ln2: Norm<'a>,
    fc1: Linear<'a>,
    fc2: Linear<'a>,
    keys: Vec<f32>,
    values: Vec<f32>,
}

/// Scratch rows of one model pass (at most `rows` new positions).
struct Scratch {
    normed: Vec<f32>,
    qkv: Vec<f32>,
    attended: Vec<f32>,
    branch: Vec<f32>,
    hidden: Vec<f32>,
    /// The attention's log-sum-exps `[heads, rows]` (not needed without gradients).
    lse: Vec<f32>,
}

/// `acc[i] = acc[i] + a[i]`: the tensor path's residual addition.
fn add_into(acc: &mut [f32], a: &[f32]) {
    update1_serial(acc, a, |x, y| x + y);
}

/// The rollout of [`Storage::decode_rollout`] on host weights (already checked).
pub(crate) fn rollout(weights: &DecoderWeights, spec: &RolloutSpec, prefix: &[f32]) -> Vec<f32> {
    let shape = spec.shape;
    let DecoderShape {
        frame: f,
        width: w,
        heads,
        mlp_width: m,
        ..
    } = shape;
    let d = shape.head_dim();
    let p = prefix.len() / f;
    // Every position the rollout feeds: the prefix and all generated frames but the last.
    let cap = p + spec.steps - 1;
    let input = Linear::new(&weights.input, f, w);
    let head = Linear::new(&weights.head, w, 2 * f);
    let final_norm = Norm::new(&weights.final_norm);
    let position = host(weights.position);
    let mut blocks: Vec<Block> = weights
        .blocks
        .iter()
        .map(|b| Block {
            ln1: Norm::new(&b.ln1),
            qkv: Linear::new(&b.qkv, w, 3 * w),
            proj: Linear::new(&b.proj, w, w),
            ln2: Norm::new(&b.ln2),
            fc1: Linear::new(&b.fc1, w, m),
            fc2: Linear::new(&b.fc2, m, w),
            keys: vec![0.0; heads * cap * d],
            values: vec![0.0; heads * cap * d],
        })
        .collect();
    let mut s = Scratch {
        normed: vec![0.0; p * w],
        qkv: vec![0.0; p * 3 * w],
        attended: vec![0.0; p * w],
        branch: vec![0.0; p * w],
        hidden: vec![0.0; p * m],
        lse: vec![0.0; heads * p],
    };
    let mut h = vec![0.0f32; p * w];
    let mut out = vec![0.0f32; 2 * f];
    let mut noise = vec![0.0f32; f];
    let mut next = vec![0.0f32; f];
    let mut frames = Vec::with_capacity((p + spec.steps) * f);
    frames.extend_from_slice(prefix);
    let (mut first, mut rows, mut len) = (0, p, 0);
    for j in 0..spec.steps {
        let x = &frames[first * f..(first + rows) * f];
        let h = &mut h[..rows * w];
        input.rows_into(x, 0..w, h);
        add_into(h, &position[len * w..(len + rows) * w]);
        for b in &mut blocks {
            block_rows(b, &shape, (rows, len, cap), h, &mut s);
        }
        len += rows;
        // The next-frame Gaussian of the last row.
        let normed = &mut s.normed[..w];
        final_norm.rows_into(&h[(rows - 1) * w..], normed);
        head.rows_into(normed, 0..2 * f, &mut out);
        let last = &frames[(first + rows - 1) * f..(first + rows) * f];
        let (delta, raw) = out.split_at_mut(f);
        let bound = spec.logvar;
        let (inv, half, center) = (1.0 / bound.half_range, bound.half_range, bound.center);
        // The log-variance, each op rounded as the tensor path's separate element-wise ops.
        apply_serial(raw, |r| fast_math::tanh(r * inv) * half + center);
        map2_serial(&mut next, last, delta, |x, dx| x + dx);
        if let FrameDraw::Temperature {
            temperature,
            seed,
            start,
        } = spec.draw
        {
            fill_normals(
                &mut noise,
                SampleSpec {
                    seed,
                    offset: j as u64,
                    start,
                },
            );
            for ((y, &lv), &e) in next.iter_mut().zip(raw.iter()).zip(&noise) {
                // The tensor path adds the mean last (`+` commutes, so the same bits).
                *y += fast_math::exp(lv * 0.5) * e * temperature;
            }
        }
        first += rows;
        rows = 1;
        frames.extend_from_slice(&next);
    }
    frames
}

/// One block over `rows` new positions at `len..` (their features `h`, updated in place),
/// appending their keys and values to the block's cache of `cap` rows per head.
fn block_rows(
    b: &mut Block,
    shape: &DecoderShape,
    (rows, len, cap): (usize, usize, usize),
    h: &mut [f32],
    s: &mut Scratch,
) {
    let (w, heads, m) = (shape.width, shape.heads, shape.mlp_width);
    let d = shape.head_dim();
    let normed = &mut s.normed[..rows * w];
    let qkv = &mut s.qkv[..rows * 3 * w];
    b.ln1.rows_into(h, normed);
    b.qkv.rows_into(normed, 0..3 * w, qkv);
    for (r, row) in qkv.chunks_exact(3 * w).enumerate() {
        for head in 0..heads {
            let at = (head * cap + len + r) * d;
            b.keys[at..at + d].copy_from_slice(&row[w + head * d..][..d]);
            b.values[at..at + d].copy_from_slice(&row[2 * w + head * d..][..d]);
        }
    }
    let attended = &mut s.attended[..rows * w];
    decode_attention(
        qkv,
        (&b.keys, &b.values, cap),
        (rows, len, heads, d),
        shape.scale(),
        (attended, &mut s.lse),
    );
    let branch = &mut s.branch[..rows * w];
    b.proj.rows_into(attended, 0..w, branch);
    add_into(h, branch);
    b.ln2.rows_into(h, normed);
    let hidden = &mut s.hidden[..rows * m];
    b.fc1.rows_into(normed, 0..m, hidden);
    apply_serial(hidden, fast_math::gelu);
    b.fc2.rows_into(hidden, 0..w, branch);
    add_into(h, branch);
}
