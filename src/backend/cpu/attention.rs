//! Fused causal attention on the CPU: online-softmax forward saving the log-sum-exp, and
//! a backward that recomputes the probabilities from it.
//!
//! Each query row streams its keys in tiles of [`KEY_TILE`]: the scores of one tile are
//! the only score storage, the running max and sum are rescaled once per tile (the
//! FlashAttention-2 recurrence), so memory is O(rows x head_dim), never O(time^2).

use super::CpuStorage;
use crate::backend::fused::AttentionSpec;
use rayon::prelude::*;

/// Keys scored at once per query row.
const KEY_TILE: usize = 64;

/// Below this many score evaluations the kernel runs on the calling thread.
const PARALLEL_WORK: usize = 1 << 14;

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

/// `acc += w * x`.
#[inline]
fn axpy(acc: &mut [f32], w: f32, x: &[f32]) {
    for (a, &b) in acc.iter_mut().zip(x) {
        *a += w * b;
    }
}

/// Whether `work` score evaluations are worth splitting across threads.
fn parallel(work: usize) -> bool {
    work >= PARALLEL_WORK && rayon::current_num_threads() > 1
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
            ..
        } = spec;
        let rows = batch_heads * q_len;
        let mut out = vec![0.0f32; rows * d];
        let mut lse = vec![0.0f32; rows];
        if rows == 0 || d == 0 {
            // d = 0: every score is 0, so the softmax is uniform over the visible keys.
            for (r, l) in lse.iter_mut().enumerate() {
                *l = (spec.keys_for(r % q_len.max(1)) as f32).ln();
            }
            return (CpuStorage::from_vec(out), CpuStorage::from_vec(lse));
        }
        let (q, k, v) = (q.as_slice(), k.as_slice(), v.as_slice());
        let row = |r: usize, (o, l): (&mut [f32], &mut f32)| {
            let (b, i) = (r / q_len, r % q_len);
            let q_row = &q[r * d..(r + 1) * d];
            let kv_base = b * kv_len * d;
            let n_keys = spec.keys_for(i);
            let mut scores = [0.0f32; KEY_TILE];
            let mut m = f32::NEG_INFINITY;
            let mut sum = 0.0f32;
            for start in (0..n_keys).step_by(KEY_TILE) {
                let len = KEY_TILE.min(n_keys - start);
                let mut tile_max = f32::NEG_INFINITY;
                for (j, s) in scores[..len].iter_mut().enumerate() {
                    let kr = kv_base + (start + j) * d;
                    *s = scale * dot(q_row, &k[kr..kr + d]);
                    tile_max = tile_max.max(*s);
                }
                let new_m = m.max(tile_max);
                // exp(-inf) = 0 on the first tile: nothing accumulated yet.
                let correction = (m - new_m).exp();
                sum *= correction;
                o.iter_mut().for_each(|x| *x *= correction);
                for (j, &s) in scores[..len].iter().enumerate() {
                    let p = (s - new_m).exp();
                    sum += p;
                    let vr = kv_base + (start + j) * d;
                    axpy(o, p, &v[vr..vr + d]);
                }
                m = new_m;
            }
            let inv = 1.0 / sum;
            o.iter_mut().for_each(|x| *x *= inv);
            *l = m + sum.ln();
        };
        if parallel(rows * kv_len * d / 2) {
            out.par_chunks_mut(d)
                .zip(lse.par_iter_mut())
                .enumerate()
                .for_each(|(r, x)| row(r, x));
        } else {
            out.chunks_mut(d)
                .zip(lse.iter_mut())
                .enumerate()
                .for_each(|(r, x)| row(r, x));
        }
        (CpuStorage::from_vec(out), CpuStorage::from_vec(lse))
    }

    /// Gradients (dq, dk, dv) of causal attention given the forward's output and
    /// log-sum-exp and the output gradient; probabilities are recomputed per score.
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
            query_offset,
        } = spec;
        let rows = batch_heads * q_len;
        let mut dq = vec![0.0f32; rows * d];
        let mut dk = vec![0.0f32; batch_heads * kv_len * d];
        let mut dv = vec![0.0f32; batch_heads * kv_len * d];
        if rows == 0 || d == 0 {
            return (
                CpuStorage::from_vec(dq),
                CpuStorage::from_vec(dk),
                CpuStorage::from_vec(dv),
            );
        }
        let (q, k, v) = (q.as_slice(), k.as_slice(), v.as_slice());
        let (o, lse, g) = (out.as_slice(), lse.as_slice(), d_out.as_slice());
        // D_i = dO_i . O_i = sum_j p_ij dp_ij, the softmax-backward correction per row.
        let delta: Vec<f32> = (0..rows)
            .map(|r| dot(&g[r * d..(r + 1) * d], &o[r * d..(r + 1) * d]))
            .collect();
        let work = rows * kv_len * d;
        // dq_i = scale sum_j p_ij (dp_ij - D_i) k_j, one query row per task.
        let dq_row = |r: usize, dst: &mut [f32]| {
            let (b, i) = (r / q_len, r % q_len);
            let kv_base = b * kv_len * d;
            let (q_row, g_row) = (&q[r * d..(r + 1) * d], &g[r * d..(r + 1) * d]);
            for j in 0..spec.keys_for(i) {
                let kr = &k[kv_base + j * d..kv_base + (j + 1) * d];
                let vr = &v[kv_base + j * d..kv_base + (j + 1) * d];
                let p = (scale * dot(q_row, kr) - lse[r]).exp();
                let ds = p * (dot(g_row, vr) - delta[r]);
                axpy(dst, scale * ds, kr);
            }
        };
        if parallel(work) {
            dq.par_chunks_mut(d)
                .enumerate()
                .for_each(|(r, x)| dq_row(r, x));
        } else {
            dq.chunks_mut(d).enumerate().for_each(|(r, x)| dq_row(r, x));
        }
        // dk_j = scale sum_i p_ij (dp_ij - D_i) q_i and dv_j = sum_i p_ij dO_i over the
        // queries that see key j (i >= j - query_offset), one key row per task.
        let dkv_row = |kr_index: usize, (dk_row, dv_row): (&mut [f32], &mut [f32])| {
            let (b, j) = (kr_index / kv_len, kr_index % kv_len);
            let kr = &k[kr_index * d..(kr_index + 1) * d];
            let vr = &v[kr_index * d..(kr_index + 1) * d];
            for i in j.saturating_sub(query_offset)..q_len {
                let r = b * q_len + i;
                if j >= spec.keys_for(i) {
                    continue;
                }
                let (q_row, g_row) = (&q[r * d..(r + 1) * d], &g[r * d..(r + 1) * d]);
                let p = (scale * dot(q_row, kr) - lse[r]).exp();
                let ds = p * (dot(g_row, vr) - delta[r]);
                axpy(dk_row, scale * ds, q_row);
                axpy(dv_row, p, g_row);
            }
        };
        if parallel(work) {
            dk.par_chunks_mut(d)
                .zip(dv.par_chunks_mut(d))
                .enumerate()
                .for_each(|(r, x)| dkv_row(r, x));
        } else {
            dk.chunks_mut(d)
                .zip(dv.chunks_mut(d))
                .enumerate()
                .for_each(|(r, x)| dkv_row(r, x));
        }
        (
            CpuStorage::from_vec(dq),
            CpuStorage::from_vec(dk),
            CpuStorage::from_vec(dv),
        )
    }
}
