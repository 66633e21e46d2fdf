//! One row times a matrix, `out = x @ w + bias`, for the one-row products of a decode
//! step at batch 1, where every weight element is used once and the product streams the
//! weight from cache.
//!
//! Each output is one fused multiply-add chain over `k` in increasing order from zero,
//! then the bias: the arithmetic of the `gemm` crate's register kernels for a product
//! whose depth is at most [`SINGLE_BLOCK_DEPTH`] (gemm 0.19 cuts the depth into blocks
//! of at least 512, `gemm-common` `cache.rs` `kernel_params`), so a row computed here has
//! the bits of the same row inside a batched product (generation checks one demo alone
//! against the same demo in a batch). The test below pins that against gemm itself.

/// Deepest product whose outputs gemm computes as one chain (see the module comment).
pub(crate) const SINGLE_BLOCK_DEPTH: usize = 512;

/// Columns per block: eight 8-lane accumulators held across the whole depth.
const BLOCK: usize = 64;
/// Lanes of one AVX2 register.
const LANES: usize = 8;

/// `out[j] = sum_p x[p] * w[p * w_rs + j]` (one FMA chain per output), `+ bias[j]`
/// when a bias is given, for `j < out.len()`; `w` holds `x.len()` rows of at least
/// `out.len()` values at stride `w_rs`.
pub(crate) fn vecmat(x: &[f32], w: &[f32], w_rs: usize, bias: Option<&[f32]>, out: &mut [f32]) {
    let (k, n) = (x.len(), out.len());
    // The kernels below read exactly these elements (checked once here, so the loops
    // index without bounds checks in the AVX2 copy).
    if let Some(bias) = bias {
        assert!(
            bias.len() == n,
            "bias of {} values for {n} outputs",
            bias.len()
        );
    }
    assert!(
        k == 0 || n == 0 || (k - 1) * w_rs + n <= w.len(),
        "weight of {} values for [{k}, {n}] at row stride {w_rs}",
        w.len()
    );
    #[cfg(target_arch = "x86_64")]
    if super::simd::has_avx512() {
        // SAFETY: the CPU has AVX-512F, AVX2 and FMA; the extents are asserted above.
        unsafe { avx512::vecmat(x, w, w_rs, bias, out) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if super::simd::has_avx2() && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA; the extents are asserted above.
        unsafe { avx2::vecmat_from(x, w, w_rs, bias, out, 0) };
        return;
    }
    portable(x, w, w_rs, bias, out, 0);
}

/// Outputs `from..` one at a time, with `f32::mul_add` (a fused multiply-add, the AVX2
/// copy's bits).
fn portable(x: &[f32], w: &[f32], w_rs: usize, bias: Option<&[f32]>, out: &mut [f32], from: usize) {
    for j in from..out.len() {
        let mut acc = 0.0f32;
        for (p, &xp) in x.iter().enumerate() {
            acc = xp.mul_add(w[p * w_rs + j], acc);
        }
        out[j] = match bias {
            Some(bias) => acc + bias[j],
            None => acc,
        };
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{portable, BLOCK, LANES};
    use std::arch::x86_64::*;

    /// Columns `from..` in blocks of 64, then of 8, in registers; the last `n % 8`
    /// columns portably.
    ///
    /// # Safety
    /// AVX2 and FMA; `w` holds `(x.len() - 1) * w_rs + out.len()` values, a bias
    /// `out.len()`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn vecmat_from(
        x: &[f32],
        w: &[f32],
        w_rs: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
        from: usize,
    ) {
        let n = out.len();
        let mut j0 = from;
        // SAFETY (both loops): columns j0..j0 + width lie below n, so every row p < k
        // reads w[p * w_rs + j0 .. + width] inside the asserted extent; out and bias hold
        // n values.
        unsafe {
            while j0 + BLOCK <= n {
                columns::<{ BLOCK / LANES }>(x, w, w_rs, bias, out, j0);
                j0 += BLOCK;
            }
            while j0 + LANES <= n {
                columns::<1>(x, w, w_rs, bias, out, j0);
                j0 += LANES;
            }
        }
        portable(x, w, w_rs, bias, out, j0);
    }

    /// Columns `j0..j0 + 8 R`: R accumulators, one chain per lane.
    ///
    /// # Safety
    /// As for `vecmat`, with `j0 + 8 R <= out.len()`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn columns<const R: usize>(
        x: &[f32],
        w: &[f32],
        w_rs: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
        j0: usize,
    ) {
        let mut acc = [_mm256_setzero_ps(); R];
        let wp = w.as_ptr();
        // SAFETY: the caller's extent covers rows p < x.len(), columns j0..j0 + 8 R.
        unsafe {
            for (p, &xp) in x.iter().enumerate() {
                let xv = _mm256_set1_ps(xp);
                let row = wp.add(p * w_rs + j0);
                for (r, a) in acc.iter_mut().enumerate() {
                    *a = _mm256_fmadd_ps(xv, _mm256_loadu_ps(row.add(r * LANES)), *a);
                }
            }
            for (r, a) in acc.iter().enumerate() {
                let at = j0 + r * LANES;
                let y = match bias {
                    Some(bias) => _mm256_add_ps(*a, _mm256_loadu_ps(bias.as_ptr().add(at))),
                    None => *a,
                };
                _mm256_storeu_ps(out.as_mut_ptr().add(at), y);
            }
        }
    }
}

/// The AVX-512 copy: the same chains on 16-lane registers (a lane is a column, so the
/// register width changes no output's arithmetic), half the instructions of AVX2's.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// Lanes of one AVX-512 register.
    const WIDE: usize = 16;
    /// Columns per block: eight 16-lane accumulators held across the whole depth.
    const WIDE_BLOCK: usize = 128;

    /// Blocks of 128 columns, then one each of 64, 32 and 16 as they fit, in registers;
    /// the last `n % 16` columns in one masked register.
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA; `w` holds `(x.len() - 1) * w_rs + out.len()` values, a
    /// bias `out.len()`.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn vecmat(
        x: &[f32],
        w: &[f32],
        w_rs: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
    ) {
        let n = out.len();
        let mut j0 = 0;
        // SAFETY: as in the AVX2 copy, columns j0..j0 + width lie below n.
        unsafe {
            while j0 + WIDE_BLOCK <= n {
                columns::<{ WIDE_BLOCK / WIDE }>(x, w, w_rs, bias, out, j0);
                j0 += WIDE_BLOCK;
            }
            // Narrower blocks keep several independent chains per depth step (a single
            // accumulator waits on the FMA's latency at every row): a column range of
            // a product split between threads is often 64 or 32 wide.
            if j0 + 4 * WIDE <= n {
                columns::<4>(x, w, w_rs, bias, out, j0);
                j0 += 4 * WIDE;
            }
            if j0 + 2 * WIDE <= n {
                columns::<2>(x, w, w_rs, bias, out, j0);
                j0 += 2 * WIDE;
            }
            if j0 + WIDE <= n {
                columns::<1>(x, w, w_rs, bias, out, j0);
                j0 += WIDE;
            }
            if j0 < n {
                tail_columns(x, w, w_rs, bias, out, j0);
            }
        }
    }

    /// The last `out.len() - j0 < 16` columns in one masked register: lanes past the
    /// end are neither loaded nor stored (a masked load does not fault), and every
    /// column's chain is the full-register one. Before it, the tail went through the
    /// AVX2 copy and then `f32::mul_add` per value, a libm call without FMA enabled
    /// there (a 62-column head spent 3 % of a batch-1 rollout in it).
    ///
    /// # Safety
    /// As for `vecmat`, with `out.len() - 16 < j0 < out.len()`.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline]
    unsafe fn tail_columns(
        x: &[f32],
        w: &[f32],
        w_rs: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
        j0: usize,
    ) {
        let lanes = out.len() - j0;
        let mask: __mmask16 = ((1u32 << lanes) - 1) as __mmask16;
        let mut acc = _mm512_setzero_ps();
        let wp = w.as_ptr();
        // SAFETY: the caller's extent covers rows p < x.len(), columns j0..out.len();
        // the mask keeps every access inside those columns.
        unsafe {
            for (p, &xp) in x.iter().enumerate() {
                let row = _mm512_maskz_loadu_ps(mask, wp.add(p * w_rs + j0));
                acc = _mm512_fmadd_ps(_mm512_set1_ps(xp), row, acc);
            }
            let y = match bias {
                Some(bias) => {
                    _mm512_add_ps(acc, _mm512_maskz_loadu_ps(mask, bias.as_ptr().add(j0)))
                }
                None => acc,
            };
            _mm512_mask_storeu_ps(out.as_mut_ptr().add(j0), mask, y);
        }
    }

    /// Columns `j0..j0 + 16 R`: R accumulators, one chain per lane.
    ///
    /// # Safety
    /// As for `vecmat`, with `j0 + 16 R <= out.len()`.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline]
    unsafe fn columns<const R: usize>(
        x: &[f32],
        w: &[f32],
        w_rs: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
        j0: usize,
    ) {
        let mut acc = [_mm512_setzero_ps(); R];
        let wp = w.as_ptr();
        // SAFETY: the caller's extent covers rows p < x.len(), columns j0..j0 + 16 R.
        unsafe {
            for (p, &xp) in x.iter().enumerate() {
                let xv = _mm512_set1_ps(xp);
                let row = wp.add(p * w_rs + j0);
                for (r, a) in acc.iter_mut().enumerate() {
                    *a = _mm512_fmadd_ps(xv, _mm512_loadu_ps(row.add(r * WIDE)), *a);
                }
            }
            for (r, a) in acc.iter().enumerate() {
                let at = j0 + r * WIDE;
                let y = match bias {
                    Some(bias) => _mm512_add_ps(*a, _mm512_loadu_ps(bias.as_ptr().add(at))),
                    None => *a,
                };
                _mm512_storeu_ps(out.as_mut_ptr().add(at), y);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut r = Rng::new(seed);
        (0..n).map(|_| r.normal() as f32).collect()
    }

    /// Rows of `a` `[m, k]` times `w` (`[k, n]` at row stride `w_rs`) by the gemm crate,
    /// then the bias, as the CPU matmul computes a batched linear layer.
    fn gemm_rows(a: &[f32], m: usize, w: &[f32], w_rs: usize, n: usize, bias: &[f32]) -> Vec<f32> {
        let k = a.len() / m;
        let mut c = vec![0.0f32; m * n];
        assert!(k == 0 || (k - 1) * w_rs + n <= w.len());
        // SAFETY: a, w and c hold the [m, k], [k, n] (row stride w_rs) and [m, n] views;
        // c is overwritten (alpha 0, read_dst false).
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                1,
                k as isize,
                w.as_ptr(),
                1,
                w_rs as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        for row in c.chunks_mut(n) {
            for (y, b) in row.iter_mut().zip(bias) {
                *y += b;
            }
        }
        c
    }

    #[test]
    fn one_row_has_the_bits_of_the_same_row_in_a_batched_gemm_product() {
        // Depths up to the single-block limit, widths ragged against 8 and 64, and a row
        // stride wider than the block (a third of a fused QKV weight).
        for &(k, n, w_rs) in &[
            (1, 1, 1),
            (31, 128, 128),
            (128, 128, 384),
            (128, 512, 512),
            (512, 128, 128),
            (129, 71, 200),
            (SINGLE_BLOCK_DEPTH, 8 * 9 + 5, 100),
            (7, 3, 3),
            // Ragged against AVX-512's 16 and 128: a block, one register, 8 and 3 more.
            (40, 128 + 16 + 8 + 3, 160),
        ] {
            let m = 5;
            let a = random(m * k, k as u64);
            let w = random((k - 1) * w_rs + n, 7 + n as u64);
            let bias = random(n, 11);
            let batched = gemm_rows(&a, m, &w, w_rs, n, &bias);
            for row in 0..m {
                let mut out = vec![f32::NAN; n];
                vecmat(&a[row * k..][..k], &w, w_rs, Some(&bias), &mut out);
                let mut alone = vec![f32::NAN; n];
                portable(&a[row * k..][..k], &w, w_rs, Some(&bias), &mut alone, 0);
                // Without a bias: the bare chains, to which the bias is added last.
                let mut bare = vec![f32::NAN; n];
                vecmat(&a[row * k..][..k], &w, w_rs, None, &mut bare);
                let mut bare_portable = vec![f32::NAN; n];
                portable(&a[row * k..][..k], &w, w_rs, None, &mut bare_portable, 0);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let want = &batched[row * n..][..n];
                assert_eq!(bits(&out), bits(want), "k {k}, n {n}, row {row}: vs gemm");
                assert_eq!(
                    bits(&alone),
                    bits(want),
                    "k {k}, n {n}, row {row}: portable"
                );
                assert_eq!(bits(&bare), bits(&bare_portable), "k {k}, n {n}: bare");
                // The AVX2 copy as well where the dispatch above took AVX-512.
                #[cfg(target_arch = "x86_64")]
                if crate::backend::cpu::simd::has_avx2()
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    let mut narrow = vec![f32::NAN; n];
                    // SAFETY: AVX2 and FMA checked; the extents are those vecmat asserts.
                    unsafe {
                        avx2::vecmat_from(&a[row * k..][..k], &w, w_rs, Some(&bias), &mut narrow, 0)
                    };
                    assert_eq!(bits(&narrow), bits(want), "k {k}, n {n}, row {row}: AVX2");
                }
                let biased: Vec<f32> = bare.iter().zip(&bias).map(|(y, b)| y + b).collect();
                assert_eq!(
                    bits(&biased),
                    bits(want),
                    "k {k}, n {n}, row {row}: bare + bias"
                );
                // And the values are the product: against an f64 sum.
                for (j, &y) in out.iter().enumerate() {
                    let exact: f64 = (0..k)
                        .map(|p| a[row * k + p] as f64 * w[p * w_rs + j] as f64)
                        .sum::<f64>()
                        + bias[j] as f64;
                    assert!((y as f64 - exact).abs() < 1e-4 * (1.0 + (k as f64).sqrt() * 3.0));
                }
            }
        }
    }

    #[test]
    fn an_empty_depth_gives_the_bias_and_bad_extents_are_refused() {
        let mut out = vec![f32::NAN; 3];
        vecmat(&[], &[], 3, Some(&[1.0, 2.0, 3.0]), &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
        let short = std::panic::catch_unwind(|| {
            let mut out = vec![0.0; 4];
            vecmat(&[1.0, 1.0], &[0.0; 7], 4, Some(&[0.0; 4]), &mut out);
        });
        assert!(
            short.is_err(),
            "a weight too short for [2, 4] must not be read"
        );
    }
}
