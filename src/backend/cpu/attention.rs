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
use super::simd::{apply_serial, has_avx2};
use super::{fast_math, pool, CpuStorage};
use crate::backend::fused::{AttentionLayout, AttentionSpec, HeadRows};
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

/// Causal attention forward with operands at `layout`: writes `out` (at `layout.out`)
/// and the log-sum-exp `lse` `[bh, q_len]`.
/// Query rows per head up to which [`forward_into`] attends row by row
/// ([`forward_rows_into`]) instead of in tiles through gemm.
///
/// Why: a decode step has one new query row per head; a tile set up for it (buffers,
/// gemm's packing and call overhead for a `[1, d] x [d, keys]` product) cost more than the
/// dot products themselves (measured: 33 % of generating 1,000 demonstrations in 64-row
/// tile code, 2 threads).
const ROW_BY_ROW_MAX_QUERIES: usize = 4;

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

/// Causal attention backward with operands at `layout`: writes dq, dk, dv at the q, k
/// and v layouts of `grads` (one buffer for a packed projection, three for dense ones).
/// [`forward_into`] for few query rows per head: each row's scores are dot products
/// straight over its visible keys, one softmax pass, then the weighted sum of the value
/// rows; no tiles, no gemm, one score buffer per task.
fn forward_rows_into(
    (q, k, v): (&[f32], &[f32], &[f32]),
    layout: &AttentionLayout,
    spec: &AttentionSpec,
    out: &mut [f32],
    lse: &mut [f32],
) {
    let &AttentionSpec {
        q_len,
        kv_len,
        head_dim: d,
        ..
    } = spec;
    // Heads per task: enough work per task to pay rayon's hand-off.
    const HEADS_PER_TASK: usize = 16;
    let shared = SharedOut::new(out);
    let run = |(task, l_heads): (usize, &mut [f32])| {
        let mut scores = vec![0.0f32; kv_len];
        let mut row_out = vec![0.0f32; d];
        for (h, l_head) in l_heads.chunks_mut(q_len).enumerate() {
            let bh = task * HEADS_PER_TASK + h;
            for (i, l) in l_head.iter_mut().enumerate() {
                // After a head's last row comes the next head's first, whose keys are
                // elsewhere in the cache: the row kernel asks for them early.
                let last_of_head = i + 1 == q_len;
                let row = RowQuery {
                    q: layout.q.row(q, bh, i, d),
                    keys: spec.keys_for(i),
                    bh,
                    next_head: (last_of_head && bh + 1 < spec.batch_heads)
                        .then(|| (bh + 1, spec.keys_for(0))),
                };
                *l = attend_row(row, (k, v), layout, spec, &mut scores, &mut row_out);
                // SAFETY: row i of head bh belongs to this task alone (tasks own disjoint
                // heads; layouts map distinct (head, row) pairs to disjoint spans).
                unsafe { shared.write(layout.out.at(bh, i), &row_out) };
            }
        }
    };
    let per_task = HEADS_PER_TASK * q_len;
    if spec.batch_heads > HEADS_PER_TASK && spec.batch_heads * q_len * kv_len * d >= 1 << 16 {
        lse.par_chunks_mut(per_task).enumerate().for_each(run);
    } else {
        lse.chunks_mut(per_task).enumerate().for_each(run);
    }
}

/// One query row of [`forward_rows_into`]: its values, head and number of visible keys.
#[derive(Clone, Copy)]
struct RowQuery<'a> {
    q: &'a [f32],
    keys: usize,
    bh: usize,
    /// The head and visible keys of the row computed next when that is another head's
    /// (a hint for prefetching only).
    next_head: Option<(usize, usize)>,
}

/// Attention of one query row over its visible keys into `row_out` (`head_dim` values);
/// returns the row's log-sum-exp. `scores` holds at least `row.keys` values. Runs the
/// AVX2 copy where the CPU has it: the same operations in the same order on 8-lane
/// registers, so the same bits as the portable body.
fn attend_row(
    row: RowQuery,
    kv: (&[f32], &[f32]),
    layout: &AttentionLayout,
    spec: &AttentionSpec,
    scores: &mut [f32],
    row_out: &mut [f32],
) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2, the only feature the copy uses.
        return unsafe { avx2::attend_row(row, kv, layout, spec, scores, row_out) };
    }
    attend_row_body(row, kv, layout, spec, scores, row_out)
}

#[inline(always)]
fn attend_row_body(
    row: RowQuery,
    (k, v): (&[f32], &[f32]),
    layout: &AttentionLayout,
    spec: &AttentionSpec,
    scores: &mut [f32],
    row_out: &mut [f32],
) -> f32 {
    let d = spec.head_dim;
    let s = &mut scores[..row.keys];
    for (j, sj) in s.iter_mut().enumerate() {
        *sj = spec.scale * dot(row.q, layout.k.row(k, row.bh, j, d));
    }
    let max = row_max(s);
    for x in s.iter_mut() {
        *x = fast_math::exp(*x - max);
    }
    let sum = sum_contiguous(s);
    row_out.fill(0.0);
    for (j, &p) in s.iter().enumerate() {
        let v_row = layout.v.row(v, row.bh, j, d);
        row_out
            .iter_mut()
            .zip(v_row)
            .for_each(|(o, &x)| *o += p * x);
    }
    let inv = 1.0 / sum;
    row_out.iter_mut().for_each(|x| *x *= inv);
    max + sum.ln()
}

/// The AVX2 copy of [`attend_row_body`] in explicit 8-lane intrinsics (the compiler's
/// own vectorisation of the 8-accumulator dot product shuffled lanes through 4-wide
/// registers and ran slower than the scalar-looking code promised).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::LANES;
    use super::{fast_math, row_max, sum_contiguous, AttentionLayout, AttentionSpec, RowQuery};
    use std::arch::x86_64::*;

    /// The lanes of `acc` summed as [`super::dot`] sums its accumulators.
    #[target_feature(enable = "avx2")]
    unsafe fn lane_sum(acc: __m256) -> f32 {
        let mut l = [0.0f32; LANES];
        _mm256_storeu_ps(l.as_mut_ptr(), acc);
        ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]))
    }

    /// `scale * dot(q, key)` for `N` keys at once, each exactly as [`super::dot`] computes
    /// it: `N` independent accumulator chains hide the latency of the additions.
    #[target_feature(enable = "avx2")]
    unsafe fn scores<const N: usize>(q: &[f32], keys: [&[f32]; N], scale: f32) -> [f32; N] {
        let d = q.len();
        let full = d / LANES * LANES;
        let mut acc = [_mm256_setzero_ps(); N];
        let mut c = 0;
        while c < full {
            // SAFETY: c + 8 <= full <= d, the length of q and of every key row.
            let x = _mm256_loadu_ps(q.as_ptr().add(c));
            for (a, key) in acc.iter_mut().zip(&keys) {
                *a = _mm256_add_ps(*a, _mm256_mul_ps(x, _mm256_loadu_ps(key.as_ptr().add(c))));
            }
            c += LANES;
        }
        let mut out = [0.0f32; N];
        for ((o, a), key) in out.iter_mut().zip(acc).zip(&keys) {
            let mut s = lane_sum(a);
            for i in full..d {
                s += q[i] * key[i];
            }
            *o = scale * s;
        }
        out
    }

    /// [`scores`] for four keys of a head dimension that is a multiple of 8, written to
    /// `out`: the four lane sums are formed together in registers by pairwise horizontal
    /// adds, which add the lanes in `lane_sum`'s order, `((0+1)+(2+3))+((4+5)+(6+7))`.
    ///
    /// # Safety
    /// AVX2; `q.len()` is a multiple of 8, every key holds at least `q.len()` values and
    /// `out` four.
    #[target_feature(enable = "avx2")]
    unsafe fn scores4_into(q: &[f32], keys: [&[f32]; 4], scale: f32, out: &mut [f32]) {
        let d = q.len();
        let mut acc = [_mm256_setzero_ps(); 4];
        let mut c = 0;
        while c < d {
            // SAFETY: c + 8 <= d (d is a multiple of 8), the length of q and every key.
            let x = _mm256_loadu_ps(q.as_ptr().add(c));
            for (a, key) in acc.iter_mut().zip(&keys) {
                *a = _mm256_add_ps(*a, _mm256_mul_ps(x, _mm256_loadu_ps(key.as_ptr().add(c))));
            }
            c += LANES;
        }
        // hadd(a, b) = [a0+a1, a2+a3, b0+b1, b2+b3 | a4+a5, a6+a7, b4+b5, b6+b7].
        let pairs01 = _mm256_hadd_ps(acc[0], acc[1]);
        let pairs23 = _mm256_hadd_ps(acc[2], acc[3]);
        // [k0 (0+1)+(2+3), k1 .., k2 .., k3 .. | k0 (4+5)+(6+7), k1 .., k2 .., k3 ..]
        let quads = _mm256_hadd_ps(pairs01, pairs23);
        let sums = _mm_add_ps(
            _mm256_castps256_ps128(quads),
            _mm256_extractf128_ps::<1>(quads),
        );
        let scaled = _mm_mul_ps(_mm_set1_ps(scale), sums);
        assert!(out.len() == 4, "a quad has four scores");
        // SAFETY: out holds the quad's four scores (asserted).
        _mm_storeu_ps(out.as_mut_ptr(), scaled);
    }

    /// Key rows the score loop asks the cache for ahead of their use: 16 rows of 32
    /// values are 2 KiB (batch-1,000 generation on a Zen 5 EPYC: 8 was slower, 32 slower
    /// still).
    const PREFETCH_AHEAD: usize = 16;

    /// Asks for every cache line of `row` into L1 (a hint: no fault, no effect on values).
    #[inline(always)]
    fn prefetch_row(row: &[f32]) {
        const LINE_FLOATS: usize = 16;
        for c in (0..row.len()).step_by(LINE_FLOATS) {
            // SAFETY: c < row.len(), so the address lies inside the row; a prefetch reads
            // nothing into the program's values in any case.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(row.as_ptr().add(c).cast()) };
        }
    }

    /// [`super::attend_row_body`] with the dot products and the value accumulation in
    /// 8-lane registers.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn attend_row(
        row: RowQuery,
        (k, v): (&[f32], &[f32]),
        layout: &AttentionLayout,
        spec: &AttentionSpec,
        scores_buf: &mut [f32],
        row_out: &mut [f32],
    ) -> f32 {
        let d = spec.head_dim;
        let key = |j: usize| layout.k.row(k, row.bh, j, d);
        let value = |j: usize| layout.v.row(v, row.bh, j, d);
        let s = &mut scores_buf[..row.keys];
        for r in 0..PREFETCH_AHEAD.min(row.keys) {
            prefetch_row(key(r));
        }
        let mut quads = s.chunks_exact_mut(4);
        for (n, quad) in (&mut quads).enumerate() {
            let j = 4 * n;
            // A decode step reads each (demo, head)'s keys and values once, a few KiB
            // each, from a cache too large for L2: the hardware prefetcher barely ramps
            // up on so short a stream, so ask for the keys PREFETCH_AHEAD rows ahead and
            // for this quad's values, which the weighted sum below then finds in L1.
            for r in j..(j + 4).min(row.keys) {
                prefetch_row(value(r));
                if r + PREFETCH_AHEAD < row.keys {
                    prefetch_row(key(r + PREFETCH_AHEAD));
                }
            }
            let keys = [key(j), key(j + 1), key(j + 2), key(j + 3)];
            if d.is_multiple_of(LANES) {
                scores4_into(row.q, keys, spec.scale, quad);
            } else {
                quad.copy_from_slice(&scores(row.q, keys, spec.scale));
            }
        }
        let done = row.keys / 4 * 4;
        for (i, sj) in quads.into_remainder().iter_mut().enumerate() {
            *sj = scores(row.q, [key(done + i)], spec.scale)[0];
        }
        if let Some((bh, keys)) = row.next_head {
            for r in 0..PREFETCH_AHEAD.min(keys) {
                prefetch_row(layout.k.row(k, bh, r, d));
            }
        }
        let max = row_max(s);
        for x in s.iter_mut() {
            *x = fast_math::exp(*x - max);
        }
        let sum = sum_contiguous(s);
        let out = &mut row_out[..d];
        // Each output element is ((0 + p0 x0) + p1 x1) + ... in key order, as in the
        // portable body, with up to four registers of columns held across all keys.
        let mut c = 0;
        while c + 4 * LANES <= d {
            let mut acc = [_mm256_setzero_ps(); 4];
            for (j, &p) in s.iter().enumerate() {
                let pv = _mm256_set1_ps(p);
                let x = value(j).as_ptr().add(c);
                for (r, a) in acc.iter_mut().enumerate() {
                    // SAFETY: c + 32 <= d, the length of the value row.
                    *a = _mm256_add_ps(*a, _mm256_mul_ps(pv, _mm256_loadu_ps(x.add(r * LANES))));
                }
            }
            for (r, a) in acc.into_iter().enumerate() {
                // SAFETY: c + 32 <= d = out.len().
                _mm256_storeu_ps(out.as_mut_ptr().add(c + r * LANES), a);
            }
            c += 4 * LANES;
        }
        while c + LANES <= d {
            let mut a = _mm256_setzero_ps();
            for (j, &p) in s.iter().enumerate() {
                // SAFETY: c + 8 <= d, the length of the value row.
                let x = _mm256_loadu_ps(value(j).as_ptr().add(c));
                a = _mm256_add_ps(a, _mm256_mul_ps(_mm256_set1_ps(p), x));
            }
            // SAFETY: c + 8 <= d = out.len().
            _mm256_storeu_ps(out.as_mut_ptr().add(c), a);
            c += LANES;
        }
        for (i, o) in out.iter_mut().enumerate().skip(c) {
            let mut a = 0.0f32;
            for (j, &p) in s.iter().enumerate() {
                a += p * value(j)[i];
            }
            *o = a;
        }
        let inv = 1.0 / sum;
        out.iter_mut().for_each(|x| *x *= inv);
        max + sum.ln()
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Values in [-1, 1) from a fixed linear congruential sequence.
    fn values(n: usize, seed: u32) -> Vec<f32> {
        let mut x = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..n)
            .map(|_| {
                x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (x >> 8) as f32 / (1u32 << 23) as f32 - 1.0
            })
            .collect()
    }

    #[test]
    fn the_avx2_row_kernel_gives_the_portable_bits() {
        if !has_avx2() {
            println!("no AVX2 on this CPU: only the portable row kernel runs here");
            return;
        }
        // Head sizes around the 8-lane and 32-column register blocks, key counts around
        // the 4-key score groups.
        for d in [1usize, 5, 8, 31, 32, 33, 64, 100] {
            for keys in [1usize, 3, 4, 5, 17, 128] {
                let spec = AttentionSpec {
                    batch_heads: 1,
                    q_len: 1,
                    kv_len: keys,
                    head_dim: d,
                    scale: 1.0 / (d as f32).sqrt(),
                    query_offset: keys - 1,
                    kv_stride: keys,
                };
                let layout = AttentionLayout::dense(&spec);
                let (q, k, v) = (
                    values(d, 1),
                    values(keys * d, 2 + d as u32),
                    values(keys * d, 3 + keys as u32),
                );
                let row = RowQuery {
                    q: &q,
                    keys,
                    bh: 0,
                    next_head: None,
                };
                let (mut s1, mut o1) = (vec![0.0; keys], vec![0.0; d]);
                let (mut s2, mut o2) = (vec![0.0; keys], vec![0.0; d]);
                let l1 = attend_row_body(row, (&k, &v), &layout, &spec, &mut s1, &mut o1);
                // SAFETY: the CPU has AVX2 (checked above).
                let l2 =
                    unsafe { avx2::attend_row(row, (&k, &v), &layout, &spec, &mut s2, &mut o2) };
                assert_eq!(l1.to_bits(), l2.to_bits(), "lse, d {d} keys {keys}");
                for (c, (a, b)) in o1.iter().zip(&o2).enumerate() {
                    assert_eq!(a.to_bits(), b.to_bits(), "d {d} keys {keys} column {c}");
                }
            }
        }
    }
}
