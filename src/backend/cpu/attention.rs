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
//!
//! Operands are addressed through [`HeadRows`] layouts, so the same kernels serve dense
//! `[batch * heads, time, head_dim]` tensors and a packed projection `[batch, time,
//! 3 * heads * head_dim]` read in place (a transformer's fused QKV product), whose output
//! and gradient come back in the `[batch, time, heads * head_dim]` order the next product
//! wants: no per-head transposes either way.

use super::rows::sum_contiguous;
use super::simd::apply_serial;
use super::{fast_math, pool, CpuStorage};
use crate::backend::fused::{AttentionLayout, AttentionSpec, HeadRows};
use gemm::Parallelism;
use rayon::prelude::*;

mod decode_rows;
use decode_rows::forward_rows_into;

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

/// Lanes of the independent accumulators in [`dot`] and the row kernels (one AVX2
/// register of f32).
const LANES: usize = 8;

/// Dot product with 8 independent accumulators (vectorises).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let ca = a.chunks_exact(LANES);
    let cb = b.chunks_exact(LANES);
    let (ta, tb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..LANES {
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
#[inline]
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

/// The CPU's views of a [`HeadRows`] layout as `gemm` operands.
impl HeadRows {
    /// Rows `r0..` of head `bh` as a row-major operand.
    fn rows<'a>(&self, data: &'a [f32], bh: usize, r0: usize) -> Mat<'a> {
        Mat {
            data: &data[self.at(bh, r0)..],
            rs: self.row_stride,
            cs: 1,
        }
    }

    /// Rows `r0..` of head `bh`, transposed.
    fn transposed<'a>(&self, data: &'a [f32], bh: usize, r0: usize) -> Mat<'a> {
        Mat {
            data: &data[self.at(bh, r0)..],
            rs: 1,
            cs: self.row_stride,
        }
    }

    /// Row `r` of head `bh`.
    fn row<'a>(&self, data: &'a [f32], bh: usize, r: usize, d: usize) -> &'a [f32] {
        &data[self.at(bh, r)..][..d]
    }
}

/// A buffer written by parallel tasks at disjoint spans (see [`HeadRows`]).
#[derive(Clone, Copy)]
struct SharedOut {
    ptr: *mut f32,
    len: usize,
}
// SAFETY: every task writes only the spans of its own (head, row) pairs, which no other
// task addresses, and the buffer outlives the rayon scope the tasks run in.
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    fn new(buf: &mut [f32]) -> Self {
        SharedOut {
            ptr: buf.as_mut_ptr(),
            len: buf.len(),
        }
    }

    /// Writes `values` at `start`.
    ///
    /// # Safety
    /// No other task may read or write `start..start + values.len()` meanwhile.
    unsafe fn write(&self, start: usize, values: &[f32]) {
        assert!(
            start + values.len() <= self.len,
            "span past the output buffer"
        );
        std::ptr::copy_nonoverlapping(values.as_ptr(), self.ptr.add(start), values.len());
    }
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

/// The read-only operands of a backward pass with their layouts.
struct BackwardInputs<'a> {
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    g: &'a [f32],
    lse: &'a [f32],
    delta: &'a [f32],
    layout: AttentionLayout,
}

/// Recomputes `tile` for query rows `i0..i0+bq` and keys `j0..j0+bk` of head `bh`.
fn backward_tile(
    spec: &AttentionSpec,
    x: &BackwardInputs,
    bh: usize,
    (i0, bq): (usize, usize),
    (j0, bk): (usize, usize),
    tile: &mut Tile,
) {
    let (d, l) = (spec.head_dim, &x.layout);
    let q = l.q.rows(x.q, bh, i0);
    let g = l.out.rows(x.g, bh, i0);
    let kt = l.k.transposed(x.k, bh, j0);
    let vt = l.v.transposed(x.v, bh, j0);
    gemm_into((bq, bk, d), q, kt, &mut tile.p, false, spec.scale);
    gemm_into((bq, bk, d), g, vt, &mut tile.ds, false, 1.0);
    let rows = bh * spec.q_len;
    for r in 0..bq {
        let visible = spec.keys_for(i0 + r).saturating_sub(j0).min(bk);
        let (lse, delta) = (x.lse[rows + i0 + r], x.delta[rows + i0 + r]);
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

/// Query rows per head up to which [`forward_into`] attends row by row
/// ([`forward_rows_into`]) instead of in tiles through gemm.
///
/// Why: a decode step has one new query row per head; a tile set up for it (buffers,
/// gemm's packing and call overhead for a `[1, d] x [d, keys]` product) cost more than the
/// dot products themselves (measured: 33 % of generating 1,000 demonstrations in 64-row
/// tile code, 2 threads).
const ROW_BY_ROW_MAX_QUERIES: usize = 4;

/// Causal attention forward with operands at `layout`: writes `out` (at `layout.out`)
/// and the log-sum-exp `lse` `[bh, q_len]`.
fn forward_into(
    (q, k, v): (&[f32], &[f32], &[f32]),
    layout: &AttentionLayout,
    spec: &AttentionSpec,
    out: &mut [f32],
    lse: &mut [f32],
) {
    if spec.q_len <= ROW_BY_ROW_MAX_QUERIES {
        forward_rows_into((q, k, v), layout, spec, out, lse);
        return;
    }
    let &AttentionSpec {
        batch_heads,
        q_len,
        kv_len,
        head_dim: d,
        scale,
        ..
    } = spec;
    let rows = batch_heads * q_len;
    let blocks = q_len.div_ceil(BLOCK);
    // One task per (head, query block), owning its chunk of lse and its rows of out.
    let tasks: Vec<(usize, &mut [f32])> = lse
        .chunks_mut(q_len)
        .enumerate()
        .flat_map(|(bh, l_head)| l_head.chunks_mut(BLOCK).map(move |l| (bh, l)))
        .collect();
    let shared = SharedOut::new(out);
    let run = |task_index: usize, (bh, l): (usize, &mut [f32])| {
        let i0 = (task_index % blocks) * BLOCK;
        let bq = l.len();
        let q_blk = layout.q.rows(q, bh, i0);
        // The output accumulator, rescaled per key block, written out at the end.
        let mut o = vec![0.0f32; bq * d];
        let mut s = vec![0.0f32; bq * BLOCK];
        let mut m = vec![f32::NEG_INFINITY; bq];
        let mut sum = vec![0.0f32; bq];
        let block_keys = spec.keys_for(i0 + bq - 1);
        for j0 in (0..block_keys).step_by(BLOCK) {
            let bk = BLOCK.min(block_keys - j0);
            let kt = layout.k.transposed(k, bh, j0);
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
            let v_blk = layout.v.rows(v, bh, j0);
            gemm_into((bq, d, bk), Mat::rows(&s, bk), v_blk, &mut o, true, 1.0);
        }
        for r in 0..bq {
            let inv = 1.0 / sum[r];
            let row = &mut o[r * d..(r + 1) * d];
            row.iter_mut().for_each(|x| *x *= inv);
            l[r] = m[r] + sum[r].ln();
            // SAFETY: row i0 + r of head bh belongs to this task alone (one task per
            // head and query block; layouts map distinct (head, row) pairs to disjoint
            // spans).
            unsafe { shared.write(layout.out.at(bh, i0 + r), row) };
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
}

/// Attention of `rows` new positions `len..len + rows` of one sequence, their queries
/// read in place from the fused projection rows `qkv` (`[rows, 3 * heads * d]`), over
/// the `len + rows` keys and values cached per head at `[heads, cap, d]`; writes the
/// heads' outputs side by side into `out` (`[rows, heads * d]`) and their log-sum-exps
/// into `lse` (`[heads, rows]`). The kernels (and bits) of the tensor path's attention
/// over a key/value cache.
pub(super) fn decode_attention(
    qkv: &[f32],
    (keys, values, cap): (&[f32], &[f32], usize),
    (rows, len, heads, d): (usize, usize, usize, usize),
    scale: f32,
    (out, lse): (&mut [f32], &mut [f32]),
) {
    let spec = AttentionSpec {
        batch_heads: heads,
        q_len: rows,
        kv_len: len + rows,
        head_dim: d,
        scale,
        query_offset: len,
        kv_stride: cap,
    };
    let cache = HeadRows::dense(cap, d);
    let layout = AttentionLayout {
        q: HeadRows::packed(3, 0, heads, rows, d),
        k: cache,
        v: cache,
        out: HeadRows::packed(1, 0, heads, rows, d),
    };
    forward_into(
        (qkv, keys, values),
        &layout,
        &spec,
        out,
        &mut lse[..heads * rows],
    );
}

/// Causal attention backward with operands at `layout`: writes dq, dk, dv at the q, k
/// and v layouts of `grads` (one buffer for a packed projection, three for dense ones).
fn backward_into(
    x: &BackwardInputs,
    spec: &AttentionSpec,
    grads: (SharedOut, SharedOut, SharedOut),
) {
    let &AttentionSpec {
        batch_heads,
        q_len,
        kv_len,
        head_dim: d,
        scale,
        ..
    } = spec;
    let rows = batch_heads * q_len;
    let l = x.layout;
    let (dq_out, dk_out, dv_out) = grads;
    // One task per head: each (query block, key block) tile is recomputed once and feeds
    // all three gradients, dq_blk += scale dS K_kb, dk_kb += scale dS^T Q_blk and
    // dv_kb += P^T dO_blk, accumulated in the task's own buffers and written out at the
    // end, so tasks never share an output.
    let head_task = |bh: usize| {
        let mut tile = Tile::new();
        let mut dq = vec![0.0f32; q_len * d];
        let mut dk = vec![0.0f32; kv_len * d];
        let mut dv = vec![0.0f32; kv_len * d];
        for i0 in (0..q_len).step_by(BLOCK) {
            let bq = BLOCK.min(q_len - i0);
            let q_blk = l.q.rows(x.q, bh, i0);
            let g_blk = l.out.rows(x.g, bh, i0);
            let block_keys = spec.keys_for(i0 + bq - 1);
            for j0 in (0..block_keys).step_by(BLOCK) {
                let bk = BLOCK.min(block_keys - j0);
                backward_tile(spec, x, bh, (i0, bq), (j0, bk), &mut tile);
                let k_blk = l.k.rows(x.k, bh, j0);
                let dq_dst = &mut dq[i0 * d..(i0 + bq) * d];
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
                let dv_dst = &mut dv[j0 * d..(j0 + bk) * d];
                gemm_into((bk, d, bq), pt, g_blk, dv_dst, true, 1.0);
                let dk_dst = &mut dk[j0 * d..(j0 + bk) * d];
                gemm_into((bk, d, bq), dst, q_blk, dk_dst, true, scale);
            }
        }
        // SAFETY: the rows of head bh belong to this task alone (one task per head;
        // layouts map distinct (head, row) pairs to disjoint spans, and the q, k and v
        // layouts of one buffer to disjoint blocks of it).
        unsafe {
            for (r, row) in dq.chunks_exact(d).enumerate() {
                dq_out.write(l.q.at(bh, r), row);
            }
            for (r, (k_row, v_row)) in dk.chunks_exact(d).zip(dv.chunks_exact(d)).enumerate() {
                dk_out.write(l.k.at(bh, r), k_row);
                dv_out.write(l.v.at(bh, r), v_row);
            }
        }
    };
    if batch_heads > 1 && rows * kv_len * d >= 1 << 16 {
        (0..batch_heads).into_par_iter().for_each(head_task);
    } else {
        (0..batch_heads).for_each(head_task);
    }
}

/// The backward from the forward's output, log-sum-exp and output gradient:
/// computes the row deltas and runs [`backward_into`] (rows = 0 and d = 0 are the
/// caller's).
fn backward_at(
    (q, k, v): (&[f32], &[f32], &[f32]),
    (out, lse, d_out): (&CpuStorage, &CpuStorage, &CpuStorage),
    layout: AttentionLayout,
    spec: &AttentionSpec,
    grads: (SharedOut, SharedOut, SharedOut),
) {
    let g = d_out.as_slice();
    let delta = row_deltas(out.as_slice(), g, &layout.out, spec);
    let x = BackwardInputs {
        q,
        k,
        v,
        g,
        lse: lse.as_slice(),
        delta: &delta,
        layout,
    };
    backward_into(&x, spec, grads);
    pool::recycle(delta);
}

/// delta_i = dO_i . O_i = sum_j p_ij dp_ij per query row, the softmax-backward correction.
fn row_deltas(o: &[f32], g: &[f32], layout: &HeadRows, spec: &AttentionSpec) -> Vec<f32> {
    let d = spec.head_dim;
    let mut delta = pool::buffer(spec.batch_heads * spec.q_len);
    for (i, dl) in delta.iter_mut().enumerate() {
        let (bh, r) = (i / spec.q_len, i % spec.q_len);
        *dl = dot(layout.row(g, bh, r, d), layout.row(o, bh, r, d));
    }
    delta
}

impl CpuStorage {
    /// Output `[bh, q_len, d]` and log-sum-exp `[bh, q_len]` of causal attention.
    pub fn attention_forward(
        q: &CpuStorage,
        k: &CpuStorage,
        v: &CpuStorage,
        spec: &AttentionSpec,
    ) -> (CpuStorage, CpuStorage) {
        let layout = AttentionLayout::dense(spec);
        Self::attention_forward_at(q.as_slice(), k.as_slice(), v.as_slice(), &layout, spec)
    }

    /// Output `[batch, time, heads * d]` and log-sum-exp `[batch * heads, time]` of causal
    /// self-attention over a packed projection `qkv` `[batch, time, 3 * heads * d]`.
    pub fn attention_packed_forward(
        qkv: &CpuStorage,
        heads: usize,
        spec: &AttentionSpec,
    ) -> (CpuStorage, CpuStorage) {
        let layout = AttentionLayout::packed(heads, spec);
        let x = qkv.as_slice();
        Self::attention_forward_at(x, x, x, &layout, spec)
    }

    fn attention_forward_at(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        layout: &AttentionLayout,
        spec: &AttentionSpec,
    ) -> (CpuStorage, CpuStorage) {
        let &AttentionSpec {
            batch_heads,
            q_len,
            head_dim: d,
            ..
        } = spec;
        let rows = batch_heads * q_len;
        // Every output row and lse element is written (rows = 0 or d = 0 aside).
        let mut out = pool::buffer(rows * d);
        let mut lse = pool::buffer(rows);
        if rows == 0 || d == 0 {
            // d = 0: every score is 0, so the softmax is uniform over the visible keys.
            for (r, l) in lse.iter_mut().enumerate() {
                *l = (spec.keys_for(r % q_len.max(1)) as f32).ln();
            }
            return (CpuStorage::from_vec(out), CpuStorage::from_vec(lse));
        }
        forward_into((q, k, v), layout, spec, &mut out, &mut lse);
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
        let d = spec.head_dim;
        let rows = spec.batch_heads * spec.q_len;
        // Rows past kv_len of a cache buffer get no gradient: zeros.
        let mut dq = pool::buffer(rows * d);
        let mut dk = pool::zeroed(spec.batch_heads * spec.kv_stride * d);
        let mut dv = pool::zeroed(spec.batch_heads * spec.kv_stride * d);
        if rows == 0 || d == 0 {
            dq.fill(0.0);
        } else {
            let grads = (
                SharedOut::new(&mut dq),
                SharedOut::new(&mut dk),
                SharedOut::new(&mut dv),
            );
            let layout = AttentionLayout::dense(spec);
            let (q, k, v) = (q.as_slice(), k.as_slice(), v.as_slice());
            backward_at((q, k, v), (out, lse, d_out), layout, spec, grads);
        }
        (
            CpuStorage::from_vec(dq),
            CpuStorage::from_vec(dk),
            CpuStorage::from_vec(dv),
        )
    }

    /// Gradient `[batch, time, 3 * heads * d]` of [`CpuStorage::attention_packed_forward`]
    /// with respect to its packed projection, given the forward's output and log-sum-exp
    /// and the output gradient `[batch, time, heads * d]`.
    pub fn attention_packed_backward(
        qkv: &CpuStorage,
        out: &CpuStorage,
        lse: &CpuStorage,
        d_out: &CpuStorage,
        heads: usize,
        spec: &AttentionSpec,
    ) -> CpuStorage {
        let d = spec.head_dim;
        let rows = spec.batch_heads * spec.q_len;
        // Every element is written: dq, dk and dv rows tile the packed buffer.
        let mut d_qkv = pool::buffer(3 * rows * d);
        if rows == 0 || d == 0 {
            d_qkv.fill(0.0);
            return CpuStorage::from_vec(d_qkv);
        }
        let shared = SharedOut::new(&mut d_qkv);
        let layout = AttentionLayout::packed(heads, spec);
        let x = qkv.as_slice();
        backward_at(
            (x, x, x),
            (out, lse, d_out),
            layout,
            spec,
            (shared, shared, shared),
        );
        CpuStorage::from_vec(d_qkv)
    }
}
