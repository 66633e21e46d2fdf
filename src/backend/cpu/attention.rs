//! Fused causal attention on the CPU: blocked online-softmax forward saving the
//! log-sum-exp, and a blocked backward that recomputes the probabilities from it.
//!
//! Queries and keys are cut into blocks of [`BLOCK`] rows; the scores of one
//! (query block, key block) pair, a `[BLOCK, BLOCK]` tile, are the only score storage,
//! and every product inside a tile runs through the `gemm` crate's small-matrix kernels.
//! The forward keeps per-row running max and sum and rescales its output accumulator once
//! per key block (the FlashAttention-2 recurrence, Dao 2023); memory is
//! O(rows x head_dim + BLOCK^2) per task, never O(time^2). Tasks are (head, query block)
//! for the forward and one head for the backward (which computes each tile once for dq,
//! dk and dv together), run in parallel by rayon.

use super::rows::sum_contiguous;
use super::simd::apply_serial;
use super::{fast_math, pool, CpuStorage};
use crate::backend::fused::AttentionSpec;
use gemm::Parallelism;
use rayon::prelude::*;

/// Rows per query or key block.
const BLOCK: usize = 64;

/// A strided read-only matrix operand: element (r, c) is `data[r * rs + c * cs]`.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    /// Row-major `[rows, cols]` starting at `data[0]`.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of a row-major `[rows, cols]` block.
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            rs: 1,
            cs: cols,
        }
    }

    /// Whether an `[m, n]` view stays inside `data`.
    fn covers(&self, m: usize, n: usize) -> bool {
        m == 0 || n == 0 || (m - 1) * self.rs + (n - 1) * self.cs < self.data.len()
    }
}

/// `c = (accumulate ? c : 0) + beta * a b` for `a` `[m, k]`, `b` `[k, n]` and `c` the
/// row-major `[m, n]` prefix of `c`, single-threaded.
fn gemm_into(
    (m, n, k): (usize, usize, usize),
    a: Mat,
    b: Mat,
    c: &mut [f32],
    accumulate: bool,
    beta: f32,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(0.0);
        }
        return;
    }
    // Invariant of the callers below: every view lies inside its slice. Checked here so
    // a wrong extent stops before the unchecked kernel.
    assert!(a.covers(m, k) && b.covers(k, n) && c.len() >= m * n);
    // SAFETY: the assertion above bounds every element gemm addresses in a, b and c; c
    // is a distinct &mut slice, so it aliases neither operand; with read_dst = false
    // its old contents are never read.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            1.0,
            beta,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// Dot product with 8 independent accumulators (vectorises).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ta, tb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
    for (x, y) in ta.iter().zip(tb) {
        s += x * y;
    }
    s
}

/// Largest element (-inf for an empty slice), with 8 independent lanes (vectorises).
fn row_max(xs: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; 8];
    let chunks = xs.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            acc[i] = acc[i].max(c[i]);
        }
    }
    tail.iter()
        .chain(&acc)
        .fold(f32::NEG_INFINITY, |a, &x| a.max(x))
}

/// The (query rows, key rows) tile recomputed by the backward: probabilities and dS.
struct Tile {
    /// `[bq, bk]` scores, then probabilities p = exp(s - lse) (0 where masked).
    p: Vec<f32>,
    /// `[bq, bk]` dO . v, then dS = p (dp - delta).
    ds: Vec<f32>,
}

impl Tile {
    fn new() -> Self {
        Tile {
            p: vec![0.0; BLOCK * BLOCK],
            ds: vec![0.0; BLOCK * BLOCK],
        }
    }
}

/// Operands of one head, sliced from the full buffers.
struct Head<'a> {
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    g: &'a [f32],
    lse: &'a [f32],
    delta: &'a [f32],
}

/// One head's task in the backward: its index and its (dq, dk) and dv output chunks.
type HeadGrads<'a> = (usize, ((&'a mut [f32], &'a mut [f32]), &'a mut [f32]));

/// Recomputes `tile` for query rows `i0..i0+bq` and keys `j0..j0+bk` of one head.
fn backward_tile(
    spec: &AttentionSpec,
    h: &Head,
    (i0, bq): (usize, usize),
    (j0, bk): (usize, usize),
    tile: &mut Tile,
) {
    let d = spec.head_dim;
    let q = Mat::rows(&h.q[i0 * d..(i0 + bq) * d], d);
    let g = Mat::rows(&h.g[i0 * d..(i0 + bq) * d], d);
    let kt = Mat::transposed(&h.k[j0 * d..(j0 + bk) * d], d);
    let vt = Mat::transposed(&h.v[j0 * d..(j0 + bk) * d], d);
    gemm_into((bq, bk, d), q, kt, &mut tile.p, false, spec.scale);
    gemm_into((bq, bk, d), g, vt, &mut tile.ds, false, 1.0);
    for r in 0..bq {
        let visible = spec.keys_for(i0 + r).saturating_sub(j0).min(bk);
        let (lse, delta) = (h.lse[i0 + r], h.delta[i0 + r]);
        let p = &mut tile.p[r * bk..(r + 1) * bk];
        let ds = &mut tile.ds[r * bk..(r + 1) * bk];
        let (p_seen, p_masked) = p.split_at_mut(visible);
        let (ds_seen, ds_masked) = ds.split_at_mut(visible);
        apply_serial(p_seen, |s| fast_math::exp(s - lse));
        for (p, ds) in p_seen.iter().zip(ds_seen.iter_mut()) {
            *ds = *p * (*ds - delta);
        }
        p_masked.fill(0.0);
        ds_masked.fill(0.0);
    }
}

impl CpuStorage {
    /// Output `[bh, q_len, d]` and log-sum-exp `[bh, q_len]` of causal attention.
    pub fn attention_forward(
        q: &CpuStorage,
        k: &CpuStorage,
        v: &CpuStorage,
        spec: &AttentionSpec,
    ) -> (CpuStorage, CpuStorage) {
        let &AttentionSpec {
            batch_heads,
            q_len,
            kv_len,
            head_dim: d,
            scale,
            kv_stride,
            ..
        } = spec;
        let rows = batch_heads * q_len;
        // out accumulates per key block; every lse element is written.
        let mut out = pool::zeroed(rows * d);
        let mut lse = pool::buffer(rows);
        if rows == 0 || d == 0 {
            // d = 0: every score is 0, so the softmax is uniform over the visible keys.
            for (r, l) in lse.iter_mut().enumerate() {
                *l = (spec.keys_for(r % q_len.max(1)) as f32).ln();
            }
            return (CpuStorage::from_vec(out), CpuStorage::from_vec(lse));
        }
        let (q, k, v) = (q.as_slice(), k.as_slice(), v.as_slice());
        let blocks = q_len.div_ceil(BLOCK);
        // One task per (head, query block): its rows of out and lse are disjoint chunks.
        let mut tasks: Vec<(usize, &mut [f32], &mut [f32])> =
            Vec::with_capacity(batch_heads * blocks);
        for (b, (o_head, l_head)) in out
            .chunks_mut(q_len * d)
            .zip(lse.chunks_mut(q_len))
            .enumerate()
        {
            for (o, l) in o_head.chunks_mut(BLOCK * d).zip(l_head.chunks_mut(BLOCK)) {
                tasks.push((b, o, l));
            }
        }
        let run = |block_index: usize, (b, o, l): (usize, &mut [f32], &mut [f32])| {
            let i0 = (block_index % blocks) * BLOCK;
            let bq = l.len();
            let q_blk = Mat::rows(&q[(b * q_len + i0) * d..(b * q_len + i0 + bq) * d], d);
            let kv = &k[b * kv_stride * d..][..kv_len * d];
            let vv = &v[b * kv_stride * d..][..kv_len * d];
            let mut s = vec![0.0f32; bq * BLOCK];
            let mut m = vec![f32::NEG_INFINITY; bq];
            let mut sum = vec![0.0f32; bq];
            let block_keys = spec.keys_for(i0 + bq - 1);
            for j0 in (0..block_keys).step_by(BLOCK) {
                let bk = BLOCK.min(block_keys - j0);
                let kt = Mat::transposed(&kv[j0 * d..(j0 + bk) * d], d);
                gemm_into((bq, bk, d), q_blk, kt, &mut s, false, scale);
                for r in 0..bq {
                    let visible = spec.keys_for(i0 + r).saturating_sub(j0).min(bk);
                    let row = &mut s[r * bk..(r + 1) * bk];
                    let tile_max = row_max(&row[..visible]);
                    let new_m = m[r].max(tile_max);
                    // Block 0 shows every row key 0, so new_m is finite from then on;
                    // exp(-inf) = 0 drops the empty initial accumulator.
                    let correction = fast_math::exp(m[r] - new_m);
                    if correction != 1.0 {
                        sum[r] *= correction;
                        o[r * d..(r + 1) * d]
                            .iter_mut()
                            .for_each(|x| *x *= correction);
                    }
                    apply_serial(&mut row[..visible], |x| fast_math::exp(x - new_m));
                    let add = sum_contiguous(&row[..visible]);
                    row[visible..].fill(0.0);
                    sum[r] += add;
                    m[r] = new_m;
                }
                let v_blk = Mat::rows(&vv[j0 * d..(j0 + bk) * d], d);
                gemm_into((bq, d, bk), Mat::rows(&s, bk), v_blk, o, true, 1.0);
            }
            for r in 0..bq {
                let inv = 1.0 / sum[r];
                o[r * d..(r + 1) * d].iter_mut().for_each(|x| *x *= inv);
                l[r] = m[r] + sum[r].ln();
            }
        };
        if tasks.len() > 1 && rows * kv_len * d >= 1 << 16 {
            tasks
                .into_par_iter()
                .enumerate()
                .for_each(|(i, t)| run(i, t));
        } else {
            tasks.into_iter().enumerate().for_each(|(i, t)| run(i, t));
        }
        (CpuStorage::from_vec(out), CpuStorage::from_vec(lse))
    }

    /// Gradients (dq, dk, dv) of causal attention given the forward's output and
    /// log-sum-exp and the output gradient; probabilities are recomputed per tile.
    pub fn attention_backward(
        q: &CpuStorage,
        k: &CpuStorage,
        v: &CpuStorage,
        out: &CpuStorage,
        lse: &CpuStorage,
        d_out: &CpuStorage,
        spec: &AttentionSpec,
    ) -> (CpuStorage, CpuStorage, CpuStorage) {
        let &AttentionSpec {
            batch_heads,
            q_len,
            kv_len,
            head_dim: d,
            scale,
            kv_stride,
            ..
        } = spec;
        let rows = batch_heads * q_len;
        // Accumulated over blocks.
        let mut dq = pool::zeroed(rows * d);
        let mut dk = pool::zeroed(batch_heads * kv_stride * d);
        let mut dv = pool::zeroed(batch_heads * kv_stride * d);
        if rows == 0 || d == 0 {
            return (
                CpuStorage::from_vec(dq),
                CpuStorage::from_vec(dk),
                CpuStorage::from_vec(dv),
            );
        }
        let (q, k, v) = (q.as_slice(), k.as_slice(), v.as_slice());
        let (o, lse, g) = (out.as_slice(), lse.as_slice(), d_out.as_slice());
        // delta_i = dO_i . O_i = sum_j p_ij dp_ij, the softmax-backward correction.
        let mut delta = pool::buffer(rows);
        for (r, dl) in delta.iter_mut().enumerate() {
            *dl = dot(&g[r * d..(r + 1) * d], &o[r * d..(r + 1) * d]);
        }
        let head = |b: usize| Head {
            q: &q[b * q_len * d..(b + 1) * q_len * d],
            k: &k[b * kv_stride * d..][..kv_len * d],
            v: &v[b * kv_stride * d..][..kv_len * d],
            g: &g[b * q_len * d..(b + 1) * q_len * d],
            lse: &lse[b * q_len..(b + 1) * q_len],
            delta: &delta[b * q_len..(b + 1) * q_len],
        };
        // One task per head: each (query block, key block) tile is recomputed once and
        // feeds all three gradients, dq_blk += scale dS K_kb, dk_kb += scale dS^T Q_blk
        // and dv_kb += P^T dO_blk; a head's dq, dk and dv are its own chunks, so tasks
        // never share an output.
        let head_task = |(b, ((dq_head, dk_head), dv_head)): HeadGrads<'_>| {
            let h = head(b);
            let mut tile = Tile::new();
            for i0 in (0..q_len).step_by(BLOCK) {
                let bq = BLOCK.min(q_len - i0);
                let q_blk = Mat::rows(&h.q[i0 * d..(i0 + bq) * d], d);
                let g_blk = Mat::rows(&h.g[i0 * d..(i0 + bq) * d], d);
                let block_keys = spec.keys_for(i0 + bq - 1);
                for j0 in (0..block_keys).step_by(BLOCK) {
                    let bk = BLOCK.min(block_keys - j0);
                    backward_tile(spec, &h, (i0, bq), (j0, bk), &mut tile);
                    let k_blk = Mat::rows(&h.k[j0 * d..(j0 + bk) * d], d);
                    let dq_dst = &mut dq_head[i0 * d..(i0 + bq) * d];
                    gemm_into(
                        (bq, d, bk),
                        Mat::rows(&tile.ds, bk),
                        k_blk,
                        dq_dst,
                        true,
                        scale,
                    );
                    let pt = Mat::transposed(&tile.p[..bq * bk], bk);
                    let dst = Mat::transposed(&tile.ds[..bq * bk], bk);
                    let dv_dst = &mut dv_head[j0 * d..(j0 + bk) * d];
                    gemm_into((bk, d, bq), pt, g_blk, dv_dst, true, 1.0);
                    let dk_dst = &mut dk_head[j0 * d..(j0 + bk) * d];
                    gemm_into((bk, d, bq), dst, q_blk, dk_dst, true, scale);
                }
            }
        };
        let per_head = dq
            .chunks_mut(q_len * d)
            .zip(dk.chunks_mut(kv_stride * d))
            .zip(dv.chunks_mut(kv_stride * d));
        if batch_heads > 1 && rows * kv_len * d >= 1 << 16 {
            per_head
                .collect::<Vec<_>>()
                .into_par_iter()
                .enumerate()
                .for_each(head_task);
        } else {
            per_head.enumerate().for_each(head_task);
        }
        (
            CpuStorage::from_vec(dq),
            CpuStorage::from_vec(dk),
            CpuStorage::from_vec(dv),
        )
    }
}
