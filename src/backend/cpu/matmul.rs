//! Batched matrix products on the CPU through the `gemm` crate (one-row linear layers
//! through [`super::vecmat`], with the same bits; generation's deep linear layers by
//! depth slices, see [`super::row_independent`]).
//!
//! gemm runs each block single-threaded; threads come from splitting the output into
//! one block per thread here. gemm's own rayon split scales poorly on the short, wide
//! products of an MLP at batch 128 (measured for 128x3968 @ 3968x1024: 90 GFLOP/s on one
//! thread, 93 on two with gemm's split), while two column halves run at full speed each.

use super::{pool, row_independent, vecmat, CpuStorage};
use crate::backend::ops::MatmulSpec;
use gemm::Parallelism;
use rayon::prelude::*;

/// Below this many multiply-adds per product, gemm runs single-threaded (forking
/// costs more than it saves).
const GEMM_PARALLEL_WORK: usize = 48 * 48 * 48;

/// Output blocks are split on multiples of this many rows or columns, so every block
/// but the last fills gemm's register tiles.
const SPLIT_ALIGN: usize = 16;

impl CpuStorage {
    /// `out[b] = op(self[b]) @ op(rhs[b])` as described by `spec`.
    pub fn matmul(&self, rhs: &CpuStorage, spec: &MatmulSpec) -> CpuStorage {
        let &MatmulSpec { batch, m, n, k, .. } = spec;
        // Every element is written (gemm with read_dst = false, or the k = 0 fill).
        let mut out = pool::buffer(batch * m * n);
        if m == 0 || n == 0 {
            return CpuStorage::from_vec(out);
        }
        let (lhs, rhs) = (self.as_slice(), rhs.as_slice());
        let work = m * n * k;
        if batch > 1 && work < GEMM_PARALLEL_WORK {
            // Many small products: one product per task.
            out.par_chunks_mut(m * n).enumerate().for_each(|(b, dst)| {
                product(spec, lhs, rhs, b, dst, 1);
            });
        } else {
            let threads = threads_for(work);
            for (b, dst) in out.chunks_mut(m * n).enumerate() {
                product(spec, lhs, rhs, b, dst, threads);
            }
        }
        CpuStorage::from_vec(out)
    }

    /// `out = self @ rhs + bias` for plain (untransposed) 2-D operands, `bias` of length
    /// n added to every row inside each thread's block of the product, instead of in a
    /// separate op over a second buffer.
    pub fn matmul_bias(
        &self,
        rhs: &CpuStorage,
        bias: &CpuStorage,
        spec: &MatmulSpec,
    ) -> CpuStorage {
        self.matmul_bias_block(rhs.as_slice(), spec.n, bias.as_slice(), spec)
    }

    /// [`matmul_bias`](Self::matmul_bias) against columns `start..start + spec.n` of a
    /// row-major `[spec.k, cols]` weight (and of its bias), read in place: the same call
    /// to gemm as on a copy of the block but for the rhs row stride, so the same bits.
    /// The extents are checked by `Storage::matmul_bias_columns`.
    pub fn matmul_bias_columns(
        &self,
        rhs: &CpuStorage,
        bias: &CpuStorage,
        spec: &MatmulSpec,
        (start, cols): (usize, usize),
    ) -> CpuStorage {
        let bias = &bias.as_slice()[start..start + spec.n];
        // The block's first element; an empty slice when the weight has no rows (k = 0).
        let rhs = rhs.as_slice().get(start..).unwrap_or(&[]);
        self.matmul_bias_block(rhs, cols, bias, spec)
    }

    /// `out = self @ rhs + bias` where `rhs[r * rhs_rs + c]` is element (r, c) of the
    /// `[k, n]` weight block and `bias` holds its n values.
    fn matmul_bias_block(
        &self,
        rhs: &[f32],
        rhs_rs: usize,
        bias: &[f32],
        spec: &MatmulSpec,
    ) -> CpuStorage {
        let &MatmulSpec { m, n, k, .. } = spec;
        debug_assert!(spec.batch == 1 && !spec.lhs_transposed && !spec.rhs_transposed);
        let mut out = pool::buffer(m * n);
        if m == 0 || n == 0 || k == 0 {
            for row in out.chunks_mut(n.max(1)) {
                row.copy_from_slice(bias);
            }
            return CpuStorage::from_vec(out);
        }
        if m == 1 && k <= vecmat::SINGLE_BLOCK_DEPTH {
            // One row (a decode step at batch 1): stream the weight once, with the bits
            // gemm gives the same row in a batch (see vecmat).
            vecmat::vecmat(&self.as_slice()[..k], rhs, rhs_rs, Some(bias), &mut out);
            return CpuStorage::from_vec(out);
        }
        let threads = threads_for(m * n * k);
        if k > vecmat::SINGLE_BLOCK_DEPTH && row_independent::enabled() {
            row_independent::matmul_bias_by_depth_slices(
                self.as_slice(),
                (m, n, k),
                (rhs, rhs_rs),
                bias,
                threads,
                &mut out,
            );
            return CpuStorage::from_vec(out);
        }
        let lhs = Operand {
            data: self.as_slice(),
            rs: k,
            cs: 1,
        };
        let rhs = Operand {
            data: rhs,
            rs: rhs_rs,
            cs: 1,
        };
        if column_major_pays(m, n, k, threads) {
            column_major_then_transpose((m, n, k), &mut out, lhs, rhs, Some(bias), threads);
        } else {
            split_gemm(
                (m, n, k),
                &mut out,
                (n, 1),
                lhs,
                rhs,
                Some(bias),
                threads,
                Split::Longer,
            );
        }
        CpuStorage::from_vec(out)
    }

    /// `self += lhs^T @ rhs` for 2-D operands (`lhs` stored `[k, m]`, `rhs` `[k, n]`,
    /// `self` `[m, n]`): gemm adds the product straight onto the running sum, so a
    /// weight used twice in one graph gets its gradient without a second full-size
    /// buffer and an add over it.
    pub fn add_transposed_product(
        &mut self,
        lhs: &CpuStorage,
        rhs: &CpuStorage,
        (m, n, k): (usize, usize, usize),
    ) {
        debug_assert_eq!(self.len(), m * n);
        if m == 0 || n == 0 || k == 0 {
            return;
        }
        let lhs = Operand {
            data: lhs.as_slice(),
            rs: 1,
            cs: m,
        };
        let rhs = Operand {
            data: rhs.as_slice(),
            rs: n,
            cs: 1,
        };
        let threads = threads_for(m * n * k);
        split_gemm_into(
            (m, n, k),
            self.as_mut_slice(),
            (n, 1),
            lhs,
            rhs,
            Accumulate::Yes,
            threads,
            Split::Longer,
        );
    }
}

/// Threads for one product of `work` multiply-adds: all of rayon's above
/// [`GEMM_PARALLEL_WORK`], else the calling thread alone.
fn threads_for(work: usize) -> usize {
    if work >= GEMM_PARALLEL_WORK {
        rayon::current_num_threads()
    } else {
        1
    }
}

/// Fewest output rows for which [`column_major_then_transpose`] is used: each of two
/// threads then gets at least one 64-row register tile of gemm's AVX-512 kernel.
const COLUMN_MAJOR_MIN_ROWS: usize = 128;
/// Most output rows for it: up to 128 rows per thread, gemm reads the weight in place.
const COLUMN_MAJOR_MAX_ROWS: usize = 256;
/// Smallest weight (elements, 4 MiB) for it: a weight that fits in L2 packs cheaply.
const COLUMN_MAJOR_MIN_WEIGHT: usize = 1 << 20;

/// Whether a short, plain `[m, k] @ [k, n]` product (a batch of rows through a large
/// weight) runs faster as column-major blocks split by rows, transposed afterwards.
///
/// Why: for a row-major output gemm solves the transposed problem, with the weight as
/// the packed operand, and packs every 64-column panel of it per call: for 128x3968 @
/// 3968x1024 that ran at 157 GFLOP/s on 2 threads, against 188 for column-major blocks
/// of 64 rows each, where gemm reads the weight in place (measured on the 2-core AMD
/// EPYC; 128x1024 @ 1024x3968: 141 against 144, 128x1536 @ 1536x1024: 180 against
/// 192; the transpose of the 128-row result costs a fraction of a millisecond).
fn column_major_pays(m: usize, n: usize, k: usize, threads: usize) -> bool {
    threads > 1
        && (COLUMN_MAJOR_MIN_ROWS..=COLUMN_MAJOR_MAX_ROWS).contains(&m)
        && k * n >= COLUMN_MAJOR_MIN_WEIGHT
}

/// `dst = lhs @ rhs (+ bias)` with `dst` row-major `[m, n]`, computed as column-major
/// blocks of rows (one per thread) and transposed into `dst`, the bias added in the
/// transpose.
fn column_major_then_transpose(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    lhs: Operand,
    rhs: Operand,
    bias: Option<&[f32]>,
    threads: usize,
) {
    let mut col_major = pool::buffer(m * n);
    split_gemm(
        (m, n, k),
        &mut col_major,
        (1, m),
        lhs,
        rhs,
        None,
        threads,
        Split::Rows,
    );
    transpose_into(&col_major, n, m, dst, bias);
    pool::recycle(col_major);
}

/// Transposes a row-major `[rows, cols]` block into `dst` (`[cols, rows]`), in cache
/// tiles, with bands of destination rows split across threads when large; `bias`
/// (length `rows`) is added to every destination row when given.
fn transpose_into(src: &[f32], rows: usize, cols: usize, dst: &mut [f32], bias: Option<&[f32]>) {
    const TILE: usize = 32;
    debug_assert!(bias.is_none_or(|b| b.len() == rows));
    let band = |(band_index, dst_band): (usize, &mut [f32])| {
        let c_start = band_index * TILE;
        let c_end = (c_start + TILE).min(cols);
        for r0 in (0..rows).step_by(TILE) {
            for c in c_start..c_end {
                let dst_row = &mut dst_band[(c - c_start) * rows..][..rows];
                match bias {
                    Some(bias) => {
                        for r in r0..(r0 + TILE).min(rows) {
                            dst_row[r] = src[r * cols + c] + bias[r];
                        }
                    }
                    None => {
                        for r in r0..(r0 + TILE).min(rows) {
                            dst_row[r] = src[r * cols + c];
                        }
                    }
                }
            }
        }
    };
    let dst = &mut dst[..rows * cols];
    if rows * cols >= super::PARALLEL_THRESHOLD {
        dst.par_chunks_mut(TILE * rows).enumerate().for_each(band);
    } else {
        dst.chunks_mut(TILE * rows).enumerate().for_each(band);
    }
}

/// One product of the batch into `dst` (`[m, n]`, row-major) on up to `threads` threads.
fn product(spec: &MatmulSpec, lhs: &[f32], rhs: &[f32], b: usize, dst: &mut [f32], threads: usize) {
    let &MatmulSpec { m, n, k, .. } = spec;
    let lhs = &lhs[b * spec.lhs_batch_stride..][..m * k];
    let rhs = &rhs[b * spec.rhs_batch_stride..][..k * n];
    if k == 0 {
        dst.fill(0.0);
        return;
    }
    // Row and column strides of op(lhs) [m, k] and op(rhs) [k, n] in their buffers.
    let (lhs_rs, lhs_cs) = if spec.lhs_transposed { (1, m) } else { (k, 1) };
    let (rhs_rs, rhs_cs) = if spec.rhs_transposed { (1, k) } else { (n, 1) };
    let lhs = Operand {
        data: lhs,
        rs: lhs_rs,
        cs: lhs_cs,
    };
    let rhs_view = Operand {
        data: rhs,
        rs: rhs_rs,
        cs: rhs_cs,
    };
    if spec.rhs_transposed && m > 1 && n > 1 {
        // gemm runs a transposed rhs at half speed into a row-major dst (measured: 49 vs
        // 102 GFLOP/s for 128x1024 @ (3968x1024)^T), so make one side row-major first:
        // either transpose rhs ([n, k], cheap for a weight under a tall activation) and
        // run the plain product, or compute C column-major and transpose the m*n result
        // (cheap for a short batch against a wide weight). Copy whichever is smaller.
        if n * k <= m * n {
            let mut rhs_rows = pool::buffer(k * n);
            transpose_into(rhs, n, k, &mut rhs_rows, None);
            let rows_view = Operand {
                data: &rhs_rows,
                rs: n,
                cs: 1,
            };
            split_gemm(
                (m, n, k),
                dst,
                (n, 1),
                lhs,
                rows_view,
                None,
                threads,
                Split::Longer,
            );
            pool::recycle(rhs_rows);
            return;
        }
        // Rows per thread when there are enough for a register tile each (measured for
        // 128x1024 @ (3968x1024)^T: 178 GFLOP/s against 166 split by columns).
        let split = if (COLUMN_MAJOR_MIN_ROWS..=COLUMN_MAJOR_MAX_ROWS).contains(&m) {
            Split::Rows
        } else {
            Split::Longer
        };
        let mut col_major = pool::buffer(m * n);
        split_gemm(
            (m, n, k),
            &mut col_major,
            (1, m),
            lhs,
            rhs_view,
            None,
            threads,
            split,
        );
        transpose_into(&col_major, n, m, dst, None);
        pool::recycle(col_major);
        return;
    }
    if !spec.lhs_transposed && !spec.rhs_transposed && column_major_pays(m, n, k, threads) {
        column_major_then_transpose((m, n, k), dst, lhs, rhs_view, None, threads);
        return;
    }
    split_gemm(
        (m, n, k),
        dst,
        (n, 1),
        lhs,
        rhs_view,
        None,
        threads,
        Split::Longer,
    );
}

/// Which dimension of the output [`split_gemm`] divides among threads.
#[derive(Clone, Copy)]
pub(super) enum Split {
    Rows,
    /// The longer of rows and columns.
    Longer,
}

/// A matrix operand: its buffer and the strides of its rows and columns in it.
#[derive(Clone, Copy)]
pub(super) struct Operand<'a> {
    pub(super) data: &'a [f32],
    pub(super) rs: usize,
    pub(super) cs: usize,
}

impl Operand<'_> {
    /// The index of element (row, col).
    fn at(&self, row: usize, col: usize) -> usize {
        row * self.rs + col * self.cs
    }
}

/// The output pointer shared by the tasks of one split product.
#[derive(Clone, Copy)]
struct OutPtr(*mut f32);
// SAFETY: tasks write disjoint blocks of the output (see `split_gemm`), and the buffer
// outlives the rayon join that runs them.
unsafe impl Send for OutPtr {}
unsafe impl Sync for OutPtr {}

impl OutPtr {
    /// The pointer (a method, so closures capture the whole `Send` wrapper).
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// `dst = lhs @ rhs (+ bias[col] on every row)` for `[m, k] @ [k, n]`, `dst` addressed by
/// `(rs, cs)` strides, split into one block per thread as `split` says. Each
/// thread adds the bias to its own block right after its product, while the block is
/// still in the last-level cache. (Not by accumulating the product onto a bias-filled
/// block: gemm rounds that differently for one-row products, and a row's value must not
/// depend on how many rows share the product: generation checks batched against
/// one-by-one.)
#[allow(clippy::too_many_arguments)]
pub(super) fn split_gemm(
    shape: (usize, usize, usize),
    dst: &mut [f32],
    dst_strides: (usize, usize),
    lhs: Operand,
    rhs: Operand,
    bias: Option<&[f32]>,
    threads: usize,
    split: Split,
) {
    let write = match bias {
        Some(bias) => Accumulate::NoAddBias(bias),
        None => Accumulate::No,
    };
    split_gemm_into(shape, dst, dst_strides, lhs, rhs, write, threads, split);
}

/// What a split product does with the destination.
#[derive(Clone, Copy)]
enum Accumulate<'a> {
    /// Overwrite it.
    No,
    /// Overwrite it, then add a bias (one value per column) to every row.
    NoAddBias(&'a [f32]),
    /// Add the product onto its contents.
    Yes,
}

/// [`split_gemm`] with the destination written as `write` says.
#[allow(clippy::too_many_arguments)]
fn split_gemm_into(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    (dst_rs, dst_cs): (usize, usize),
    lhs: Operand,
    rhs: Operand,
    write: Accumulate,
    threads: usize,
    split: Split,
) {
    let bias = match write {
        Accumulate::NoAddBias(bias) => Some(bias),
        Accumulate::No | Accumulate::Yes => None,
    };
    let read_dst = matches!(write, Accumulate::Yes);
    // Every index the blocks address lies below these bounds (strides are row-major or
    // column-major layouts of exactly these shapes).
    assert!(dst.len() > (m - 1) * dst_rs + (n - 1) * dst_cs);
    assert!(lhs.data.len() > lhs.at(m - 1, k - 1));
    assert!(rhs.data.len() > rhs.at(k - 1, n - 1));
    assert!(bias.is_none_or(|b| b.len() == n));
    let split_rows = match split {
        Split::Rows => true,
        Split::Longer => m >= n,
    };
    let dim = if split_rows { m } else { n };
    let parts = threads.min(dim.div_ceil(SPLIT_ALIGN)).max(1);
    let block = dim.div_ceil(parts).next_multiple_of(SPLIT_ALIGN);
    let out = OutPtr(dst.as_mut_ptr());
    let run = |start: usize| {
        let len = block.min(dim - start);
        let (rows, cols, row0, col0) = if split_rows {
            (len, n, start, 0)
        } else {
            (m, len, 0, start)
        };
        // SAFETY: block (row0.., col0..) of size rows x cols lies inside the bounds asserted
        // above; blocks of different tasks cover disjoint rows (or columns) of dst, so no
        // element is written twice; lhs and rhs are only read and do not alias dst; dst's
        // old contents are read only when accumulating, and every element is initialised.
        unsafe {
            gemm::gemm(
                rows,
                cols,
                k,
                out.get().add(row0 * dst_rs + col0 * dst_cs),
                dst_cs as isize,
                dst_rs as isize,
                read_dst,
                lhs.data.as_ptr().add(lhs.at(row0, 0)),
                lhs.cs as isize,
                lhs.rs as isize,
                rhs.data.as_ptr().add(rhs.at(0, col0)),
                rhs.cs as isize,
                rhs.rs as isize,
                // dst = alpha * dst + beta * lhs @ rhs
                if read_dst { 1.0 } else { 0.0 },
                1.0,
                false,
                false,
                false,
                Parallelism::None,
            );
        }
        if let Some(bias) = bias {
            let bias = &bias[col0..col0 + cols];
            for r in row0..row0 + rows {
                // SAFETY: row r, columns col0..col0 + cols lie in this task's block (see
                // above), and bias holds n >= col0 + cols values (asserted above).
                unsafe {
                    let row = out.get().add(r * dst_rs + col0 * dst_cs);
                    if dst_cs == 1 {
                        let row = std::slice::from_raw_parts_mut(row, cols);
                        for (y, &b) in row.iter_mut().zip(bias) {
                            *y += b;
                        }
                    } else {
                        for (c, &b) in bias.iter().enumerate() {
                            *row.add(c * dst_cs) += b;
                        }
                    }
                }
            }
        }
    };
    if parts == 1 {
        run(0);
    } else {
        (0..dim)
            .step_by(block)
            .collect::<Vec<_>>()
            .into_par_iter()
            .for_each(run);
    }
}
