//! Products whose every output row has bits that depend on that row alone, for any
//! depth: the mode generation runs in, so a demonstration does not depend on how many
//! are generated with it.
//!
//! Why a mode: for a depth above [`SINGLE_BLOCK_DEPTH`] the `gemm` crate cuts the depth
//! into blocks and sums their partial products, and how it does that differs between
//! one row (its one-row path) and several (the tests below find a row alone and the same
//! row among 33 differing in the last bits at depths 513, 1000 and 1537). Here the depth
//! is cut into slices of at most [`SINGLE_BLOCK_DEPTH`], where each output is one
//! fused multiply-add chain for any number of rows (see `vecmat`), and the slices are
//! summed in order by this code. Training keeps gemm's own blocking: changing it would
//! move the low bits of every trained model for no gain there.

use super::matmul::{split_gemm, Operand, Split};
use super::pool;
use super::vecmat::{self, SINGLE_BLOCK_DEPTH};
use std::cell::Cell;

thread_local! {
    static ROW_INDEPENDENT: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with this thread's CPU linear layers computing every output row with the
/// same arithmetic whatever the number of rows in the product (at every depth, not only
/// up to gemm's single block of 512, where that holds anyway).
pub fn row_independent<T>(f: impl FnOnce() -> T) -> T {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            ROW_INDEPENDENT.with(|g| g.set(self.0));
        }
    }
    let _restore = Restore(ROW_INDEPENDENT.with(|g| g.replace(true)));
    f()
}

/// Whether this thread is inside [`row_independent`].
pub(super) fn enabled() -> bool {
    ROW_INDEPENDENT.with(|g| g.get())
}

/// `out = lhs @ rhs + bias` for a row-major `[m, k]` lhs and the `[k, n]` block of
/// `rhs` at row stride `rhs_rs`, as the sum, in depth order, of the products over
/// consecutive depth slices of at most [`SINGLE_BLOCK_DEPTH`], then the bias.
pub(super) fn matmul_bias_by_depth_slices(
    lhs: &[f32],
    (m, n, k): (usize, usize, usize),
    (rhs, rhs_rs): (&[f32], usize),
    bias: &[f32],
    threads: usize,
    out: &mut [f32],
) {
    debug_assert!(m > 0 && n > 0 && k > 0 && out.len() == m * n && bias.len() == n);
    // Every element of each slice's product is written before it is read.
    let mut part = pool::buffer(m * n);
    for p0 in (0..k).step_by(SINGLE_BLOCK_DEPTH) {
        let depth = SINGLE_BLOCK_DEPTH.min(k - p0);
        let dst = if p0 == 0 { &mut *out } else { &mut part[..] };
        let rhs_slice = &rhs[p0 * rhs_rs..];
        if m == 1 {
            vecmat::vecmat(&lhs[p0..p0 + depth], rhs_slice, rhs_rs, None, dst);
        } else {
            let lhs = Operand {
                data: &lhs[p0..],
                rs: k,
                cs: 1,
            };
            let rhs = Operand {
                data: rhs_slice,
                rs: rhs_rs,
                cs: 1,
            };
            split_gemm(
                (m, n, depth),
                dst,
                (n, 1),
                lhs,
                rhs,
                None,
                threads,
                Split::Longer,
            );
        }
        if p0 > 0 {
            out.iter_mut().zip(&part).for_each(|(y, &p)| *y += p);
        }
    }
    pool::recycle(part);
    for row in out.chunks_exact_mut(n) {
        row.iter_mut().zip(bias).for_each(|(y, &b)| *y += b);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::cpu::CpuStorage;
    use crate::backend::ops::MatmulSpec;
    use crate::rng::Rng;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut r = Rng::new(seed);
        (0..n).map(|_| r.normal() as f32).collect()
    }

    fn spec(m: usize, n: usize, k: usize) -> MatmulSpec {
        MatmulSpec {
            batch: 1,
            m,
            n,
            k,
            lhs_batch_stride: 0,
            rhs_batch_stride: 0,
            lhs_transposed: false,
            rhs_transposed: false,
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// `x @ w[:, start..start + n] + bias[start..]` through the CPU linear layer, `w` being
    /// `[k, cols]`.
    fn linear(
        x: &[f32],
        m: usize,
        w: &[f32],
        cols: usize,
        bias: &[f32],
        start: usize,
        n: usize,
    ) -> Vec<f32> {
        let k = x.len() / m;
        let lhs = CpuStorage::from_vec(x.to_vec());
        let (w, bias) = (
            CpuStorage::from_vec(w.to_vec()),
            CpuStorage::from_vec(bias.to_vec()),
        );
        lhs.matmul_bias_columns(&w, &bias, &spec(m, n, k), (start, cols))
            .as_slice()
            .to_vec()
    }

    #[test]
    fn deep_rows_have_the_same_bits_alone_and_in_any_batch() {
        // Depths past one gemm block (ragged against it), ragged widths, a column block of a
        // wider weight (as for a third of a fused projection), batches of 2 and 33 rows.
        for &(k, n, cols, start) in &[(513, 37, 37, 0), (1000, 64, 200, 70), (1537, 9, 30, 21)] {
            let m = 33;
            let x = random(m * k, k as u64);
            let w = random(k * cols, 3 + n as u64);
            let bias = random(cols, 5);
            let batched = row_independent(|| linear(&x, m, &w, cols, &bias, start, n));
            let pair = row_independent(|| linear(&x[..2 * k], 2, &w, cols, &bias, start, n));
            assert_eq!(bits(&pair), bits(&batched[..2 * n]), "k {k}: two rows");
            for row in [0, 1, 16, 32] {
                let alone =
                    row_independent(|| linear(&x[row * k..][..k], 1, &w, cols, &bias, start, n));
                assert_eq!(
                    bits(&alone),
                    bits(&batched[row * n..][..n]),
                    "k {k}, row {row}"
                );
                // The value is the product: against an f64 sum.
                for (j, &y) in alone.iter().enumerate() {
                    let exact: f64 = (0..k)
                        .map(|p| x[row * k + p] as f64 * w[p * cols + start + j] as f64)
                        .sum::<f64>()
                        + bias[start + j] as f64;
                    assert!(
                        (y as f64 - exact).abs() < 1e-3,
                        "k {k}: {y} against {exact}"
                    );
                }
            }
            // Outside the mode gemm's own blocking runs: a one-row product then differs
            // from its row in the batch somewhere (else this test would prove nothing).
            let gemm_batched = linear(&x, m, &w, cols, &bias, start, n);
            let differs = (0..m).any(|row| {
                let alone = linear(&x[row * k..][..k], 1, &w, cols, &bias, start, n);
                bits(&alone) != bits(&gemm_batched[row * n..][..n])
            });
            assert!(differs, "k {k}: gemm's rows already agree without the mode");
        }
    }

    #[test]
    fn the_mode_leaves_single_block_depths_unchanged_and_ends_with_its_scope() {
        let (m, k, n) = (5, SINGLE_BLOCK_DEPTH, 24);
        let x = random(m * k, 1);
        let w = random(k * n, 2);
        let bias = random(n, 3);
        let plain = linear(&x, m, &w, n, &bias, 0, n);
        let inside = row_independent(|| {
            assert!(enabled());
            linear(&x, m, &w, n, &bias, 0, n)
        });
        assert_eq!(bits(&plain), bits(&inside));
        assert!(!enabled(), "the mode outlived its scope");
        let nested = row_independent(|| {
            row_independent(|| ());
            enabled()
        });
        assert!(nested, "an inner scope ended the outer one");
    }
}
