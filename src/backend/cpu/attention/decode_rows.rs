//! The row-by-row forward of causal attention for few query rows per head (a decode
//! step has one new row per head): each row's scores are dot products straight over its
//! visible keys, one softmax pass, then the weighted sum of the value rows; no tiles, no
//! gemm, one score buffer per task.
//!
//! Rows of [`GROUP`] heads that see the same number of keys go through one kernel
//! together where the CPU has AVX-512: a row's weighted sum is one chain of additions per
//! output register, bound by the addition's latency, and the group's chains are
//! interleaved so each hides the others' (generating 1,000 demonstrations on a Zen 5
//! EPYC: the weighted sums went from about 8 % to 4 % of the samples; the scores, which
//! wait on the cache's loads, are most of the rest). Every row's operations and their
//! order are a single row's, so the bits are the same.

use super::super::fast_math;
use super::super::rows::sum_contiguous;
use super::super::simd::{has_avx2, has_avx512};
use super::{dot, row_max, SharedOut, LANES};
use crate::backend::fused::{AttentionLayout, AttentionSpec, HeadRows};
use rayon::prelude::*;
use std::cell::RefCell;

/// Heads whose rows the grouped kernel computes together.
const GROUP: usize = 4;

/// [`super::forward_into`] for few query rows per head. Per task, heads go in groups of
/// [`GROUP`] (the rest one by one), and each group computes its heads' row `i` together,
/// for `i` in order.
pub(super) fn forward_rows_into(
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
    let grouped = grouped_kernel_applies(d);
    let run_task = |scratch: &mut TaskScratch, (task, l_heads): (usize, &mut [f32])| {
        let heads = l_heads.len() / q_len;
        let first = task * HEADS_PER_TASK;
        let TaskScratch {
            scores,
            row_out,
            calls,
        } = scratch;
        scores.clear();
        scores.resize(GROUP * kv_len, 0.0);
        row_out.clear();
        row_out.resize(GROUP * d, 0.0);
        // (first head, heads, row) of every kernel call, in order: each row's hint names
        // the row computed after it.
        calls.clear();
        let mut h = 0;
        while h < heads {
            let n = if grouped && heads - h >= GROUP {
                GROUP
            } else {
                1
            };
            calls.extend((0..q_len).map(|i| (first + h, n, i)));
            h += n;
        }
        for (c, &(bh0, n, i)) in calls.iter().enumerate() {
            // The row after this call's last one, when it is another head's: its keys are
            // elsewhere in the cache, and the row kernel asks for them early.
            let after = match calls.get(c + 1) {
                Some(&(next_bh, _, next_i)) if next_bh != bh0 + n - 1 => {
                    Some((next_bh, spec.keys_for(next_i)))
                }
                _ => None,
            };
            let row = |r: usize| RowQuery {
                q: layout.q.row(q, bh0 + r, i, d),
                keys: spec.keys_for(i),
                bh: bh0 + r,
                next_head: if r + 1 < n {
                    Some((bh0 + r + 1, spec.keys_for(i)))
                } else {
                    after
                },
            };
            if n == GROUP {
                let rows = [row(0), row(1), row(2), row(3)];
                let lses = attend_group(&rows, (k, v), layout, spec, scores, row_out);
                for (r, l) in lses.into_iter().enumerate() {
                    l_heads[(bh0 - first + r) * q_len + i] = l;
                }
            } else {
                l_heads[(bh0 - first) * q_len + i] =
                    attend_row(row(0), (k, v), layout, spec, scores, row_out);
            }
            for r in 0..n {
                // SAFETY: row i of head bh0 + r belongs to this task alone (tasks own
                // disjoint heads; layouts map distinct (head, row) pairs to disjoint spans).
                unsafe { shared.write(layout.out.at(bh0 + r, i), &row_out[r * d..][..d]) };
            }
        }
    };
    let run = |(task, l_heads): (usize, &mut [f32])| {
        with_scratch(|scratch| run_task(scratch, (task, l_heads)))
    };
    let per_task = HEADS_PER_TASK * q_len;
    if spec.batch_heads > HEADS_PER_TASK && spec.batch_heads * q_len * kv_len * d >= 1 << 16 {
        lse.par_chunks_mut(per_task).enumerate().for_each(run);
    } else {
        lse.chunks_mut(per_task).enumerate().for_each(run);
    }
}

/// One task's score, output-row and call buffers. A decode step calls the row kernels
/// once per block (a batch-1 rollout about 2,000 times), and allocating the three per
/// call was about 1 % of the rollout, so each thread keeps one set.
#[derive(Default)]
struct TaskScratch {
    scores: Vec<f32>,
    row_out: Vec<f32>,
    calls: Vec<(usize, usize, usize)>,
}

thread_local! {
    static SCRATCH: RefCell<TaskScratch> = RefCell::new(TaskScratch::default());
}

/// Runs `f` with this thread's [`TaskScratch`] (a fresh one if it is in use: a task
/// never runs inside another on one thread, as the kernels call no rayon, but a fresh
/// set is correct either way).
fn with_scratch<R>(f: impl FnOnce(&mut TaskScratch) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut scratch) => f(&mut scratch),
        Err(_) => f(&mut TaskScratch::default()),
    })
}

/// Attention of `rows` (the same row of [`GROUP`] heads, so the same keys) into `outs`
/// (row `r` at `r * head_dim`); returns their log-sum-exps. Only called where
/// [`grouped_kernel_applies`]; the same bits as [`attend_row`] on each row.
fn attend_group(
    rows: &[RowQuery; GROUP],
    kv: (&[f32], &[f32]),
    layout: &AttentionLayout,
    spec: &AttentionSpec,
    scores: &mut [f32],
    outs: &mut [f32],
) -> [f32; GROUP] {
    #[cfg(target_arch = "x86_64")]
    if grouped_kernel_applies(spec.head_dim) {
        // SAFETY: the CPU has AVX-512 and AVX2 and the head size is a multiple of 16
        // (grouped_kernel_applies); the rows share one key count (asserted inside).
        return unsafe { avx512::attend_rows(rows, kv, layout, spec, scores, outs) };
    }
    let d = spec.head_dim;
    std::array::from_fn(|r| attend_row(rows[r], kv, layout, spec, scores, &mut outs[r * d..][..d]))
}

/// Whether [`avx512::attend_rows`] runs here for heads of `d` values: AVX-512 and whole
/// 16-lane registers of columns.
fn grouped_kernel_applies(d: usize) -> bool {
    cfg!(target_arch = "x86_64") && d.is_multiple_of(16) && d > 0 && has_avx512()
}

/// Row `j < keys` of head `bh` at `rows` in `data`, as a closure: the bounds are
/// checked once here, for the last row, instead of at every row (with the head's
/// index arithmetic, which divides by the head count).
#[inline(always)]
fn head_rows<'a>(
    data: &'a [f32],
    rows: &HeadRows,
    bh: usize,
    keys: usize,
    d: usize,
) -> impl Fn(usize) -> &'a [f32] + Copy {
    let first = rows.at(bh, 0);
    let stride = rows.row_stride;
    if keys > 0 {
        assert!(
            rows.at(bh, keys - 1) + d <= data.len(),
            "attention rows past their buffer"
        );
    }
    move |j: usize| {
        // One predictable comparison per row keeps the closure sound for any j.
        assert!(j < keys, "row {j} of a head's first {keys}");
        // SAFETY: j < keys (asserted), and row keys - 1 ends inside `data` (asserted
        // above); rows are `d` long and `stride` apart, so every earlier row does too.
        unsafe { std::slice::from_raw_parts(data.as_ptr().add(first + j * stride), d) }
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
    use super::{
        fast_math, head_rows, row_max, sum_contiguous, AttentionLayout, AttentionSpec, RowQuery,
    };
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

    /// The unnormalised softmax weights `exp(score - max)` of `row` over its keys, in
    /// `s` (`row.keys` values), and their max and sum: the first half of
    /// [`attend_row`], shared with the grouped kernel.
    ///
    /// # Safety
    /// AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn row_weights(
        row: RowQuery,
        (k, v): (&[f32], &[f32]),
        layout: &AttentionLayout,
        spec: &AttentionSpec,
        s: &mut [f32],
    ) -> (f32, f32) {
        let d = spec.head_dim;
        let key = head_rows(k, &layout.k, row.bh, row.keys, d);
        let value = head_rows(v, &layout.v, row.bh, row.keys, d);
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
        (max, sum)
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
        let value = |j: usize| layout.v.row(v, row.bh, j, d);
        let s = &mut scores_buf[..row.keys];
        let (max, sum) = row_weights(row, (k, v), layout, spec, s);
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

/// The grouped row kernel: [`GROUP`] rows' weights as [`avx2::row_weights`] computes
/// them, then their weighted sums of value rows interleaved in 16-lane registers.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{avx2, head_rows, AttentionLayout, AttentionSpec, RowQuery, GROUP};
    use std::arch::x86_64::*;

    /// Lanes of one AVX-512 register of f32.
    const WIDE: usize = 16;

    /// Attention of `rows`, which see the same number of keys, into `outs` (row `r` at
    /// `r * head_dim`); returns their log-sum-exps. `scores` holds `GROUP * keys` values.
    /// Each output element is ((0 + p0 x0) + p1 x1) + ... in key order with the product
    /// rounded before the addition, then times `1 / sum`: the operations of
    /// [`super::attend_row_body`] on one row, so the same bits.
    ///
    /// # Safety
    /// AVX-512F and AVX2; `head_dim` is a multiple of 16.
    #[target_feature(enable = "avx512f,avx2")]
    pub(super) unsafe fn attend_rows(
        rows: &[RowQuery; GROUP],
        (k, v): (&[f32], &[f32]),
        layout: &AttentionLayout,
        spec: &AttentionSpec,
        scores: &mut [f32],
        outs: &mut [f32],
    ) -> [f32; GROUP] {
        let d = spec.head_dim;
        let keys = rows[0].keys;
        assert!(
            rows.iter().all(|r| r.keys == keys) && d.is_multiple_of(WIDE),
            "a group's rows see one number of keys, and heads fill whole registers"
        );
        let mut stats = [(0.0f32, 0.0f32); GROUP];
        let weights = &mut scores[..GROUP * keys];
        for ((row, s), st) in rows
            .iter()
            .zip(weights.chunks_exact_mut(keys.max(1)))
            .zip(&mut stats)
        {
            *st = avx2::row_weights(*row, (k, v), layout, spec, s);
        }
        let weights = &scores[..GROUP * keys];
        let value: [_; GROUP] =
            std::array::from_fn(|r| head_rows(v, &layout.v, rows[r].bh, keys, d));
        let out = &mut outs[..GROUP * d];
        let mut c = 0;
        while c < d {
            if d - c >= 2 * WIDE {
                let mut acc = [[_mm512_setzero_ps(); 2]; GROUP];
                for j in 0..keys {
                    for (r, a) in acc.iter_mut().enumerate() {
                        let p = _mm512_set1_ps(weights[r * keys + j]);
                        // SAFETY: c + 32 <= d, the length of a value row.
                        let x = value[r](j).as_ptr().add(c);
                        a[0] = _mm512_add_ps(a[0], _mm512_mul_ps(p, _mm512_loadu_ps(x)));
                        a[1] = _mm512_add_ps(a[1], _mm512_mul_ps(p, _mm512_loadu_ps(x.add(WIDE))));
                    }
                }
                for (r, a) in acc.iter().enumerate() {
                    // SAFETY: r * d + c + 32 <= GROUP * d = out.len().
                    let o = out.as_mut_ptr().add(r * d + c);
                    _mm512_storeu_ps(o, a[0]);
                    _mm512_storeu_ps(o.add(WIDE), a[1]);
                }
                c += 2 * WIDE;
            } else {
                let mut acc = [_mm512_setzero_ps(); GROUP];
                for j in 0..keys {
                    for (r, a) in acc.iter_mut().enumerate() {
                        let p = _mm512_set1_ps(weights[r * keys + j]);
                        // SAFETY: c + 16 <= d, the length of a value row.
                        let x = value[r](j).as_ptr().add(c);
                        *a = _mm512_add_ps(*a, _mm512_mul_ps(p, _mm512_loadu_ps(x)));
                    }
                }
                for (r, a) in acc.iter().enumerate() {
                    // SAFETY: r * d + c + 16 <= out.len().
                    _mm512_storeu_ps(out.as_mut_ptr().add(r * d + c), *a);
                }
                c += WIDE;
            }
        }
        let mut lses = [0.0f32; GROUP];
        for ((o, &(max, sum)), l) in out.chunks_exact_mut(d).zip(&stats).zip(&mut lses) {
            let inv = 1.0 / sum;
            o.iter_mut().for_each(|x| *x *= inv);
            *l = max + sum.ln();
        }
        lses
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

    #[test]
    fn grouped_heads_give_the_bits_of_the_portable_row_kernel() {
        if !grouped_kernel_applies(16) {
            println!("no AVX-512 on this CPU: heads go one by one, as the other test checks");
        }
        // Nine heads: two groups of four and one alone; head sizes of one, two and three
        // 16-lane registers and one the grouped kernel does not take; several query rows
        // per head with a cache longer than the keys seen, so rows see different key
        // counts and the value buffers have spare rows.
        for d in [16usize, 32, 48, 8] {
            for (q_len, kv_len) in [(1usize, 1usize), (1, 5), (1, 64), (3, 7), (4, 130)] {
                let kv_stride = kv_len + 3;
                let spec = AttentionSpec {
                    batch_heads: 9,
                    q_len,
                    kv_len,
                    head_dim: d,
                    scale: 1.0 / (d as f32).sqrt(),
                    query_offset: kv_len - q_len,
                    kv_stride,
                };
                let layout = AttentionLayout::dense(&spec);
                let q = values(9 * q_len * d, 7 + d as u32);
                let k = values(9 * kv_stride * d, 8 + kv_len as u32);
                let v = values(9 * kv_stride * d, 9 + q_len as u32);
                let mut out = vec![f32::NAN; 9 * q_len * d];
                let mut lse = vec![f32::NAN; 9 * q_len];
                forward_rows_into((&q, &k, &v), &layout, &spec, &mut out, &mut lse);
                for bh in 0..9 {
                    for i in 0..q_len {
                        let row = RowQuery {
                            q: layout.q.row(&q, bh, i, d),
                            keys: spec.keys_for(i),
                            bh,
                            next_head: None,
                        };
                        let (mut s, mut o) = (vec![0.0; kv_len], vec![0.0; d]);
                        let l = attend_row_body(row, (&k, &v), &layout, &spec, &mut s, &mut o);
                        let at = format!("d {d} q_len {q_len} kv_len {kv_len} head {bh} row {i}");
                        assert_eq!(l.to_bits(), lse[bh * q_len + i].to_bits(), "lse, {at}");
                        let got = &out[layout.out.at(bh, i)..][..d];
                        for (c, (a, b)) in o.iter().zip(got).enumerate() {
                            assert_eq!(a.to_bits(), b.to_bits(), "{at} column {c}");
                        }
                    }
                }
            }
        }
    }
}
