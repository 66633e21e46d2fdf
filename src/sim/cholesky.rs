//! Cholesky factorisation of a small dense symmetric positive definite matrix, and solves
//! with it, for the limit projection's normal matrices.
//!
//! The projection factors `I + rho A^T A` (128 x 128 for a trajectory of 128 frames)
//! about a hundred times per trajectory and solves with each factor hundreds of times.
//! Both are written as axpys over contiguous rows (the factor is kept as `L` and as `L^T`,
//! both row-major), element-wise operations in a fixed order, so the AVX-512 and AVX2
//! copies (chosen at run time) and the portable copy give the same bits.

use crate::backend::cpu::simd::{has_avx2, has_avx512};
use crate::error::{Error, Result};

/// The lower-triangular factor `L` of `M = L L^T`, `n x n`.
#[derive(Clone, Debug)]
pub struct Cholesky {
    n: usize,
    /// `L`, row-major (the strict upper triangle is zero).
    lower: Vec<f64>,
    /// `L^T`, row-major (the strict lower triangle is zero).
    upper: Vec<f64>,
    /// `1 / L[i, i]`: the solves multiply by it, a shorter chain than dividing.
    inverse_diagonal: Vec<f64>,
}

impl Cholesky {
    /// Factors the symmetric `n x n` matrix `m` (row-major; only its lower triangle is
    /// read). Fails, naming `what`, if `m` is not positive definite or has the wrong size.
    pub fn factor(m: &[f64], n: usize, what: &str) -> Result<Cholesky> {
        let mut factor = Cholesky {
            n,
            lower: Vec::new(),
            upper: Vec::new(),
            inverse_diagonal: Vec::new(),
        };
        factor.refactor(m, n, what)?;
        Ok(factor)
    }

    /// [`Self::factor`] into this factor's buffers, which are kept (the limit projection
    /// factors a hundred matrices per trajectory; fresh buffers of this size cost page
    /// faults every time). A matrix of the wrong size leaves this factor as it was; one
    /// that is not positive definite leaves it unusable (size 0) until a later
    /// `refactor` succeeds.
    pub fn refactor(&mut self, m: &[f64], n: usize, what: &str) -> Result<()> {
        if m.len() != n * n {
            return Err(Error::invalid(
                what,
                format!(
                    "a {n} x {n} matrix needs {} entries, not {}",
                    n * n,
                    m.len()
                ),
            ));
        }
        self.n = n;
        // Every entry of the triangles is written below; the strict other halves stay zero.
        self.upper.clear();
        self.upper.resize(n * n, 0.0);
        #[cfg(target_arch = "x86_64")]
        let pivot = if has_avx512() {
            // SAFETY: AVX-512 F was detected on this CPU.
            unsafe { factor_avx512(m, n, &mut self.upper) }
        } else if has_avx2() {
            // SAFETY: AVX2 was detected on this CPU.
            unsafe { factor_avx2(m, n, &mut self.upper) }
        } else {
            factor_body(m, n, &mut self.upper)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let pivot = factor_body(m, n, &mut self.upper);
        if let Some(row) = pivot {
            self.n = 0;
            return Err(Error::invalid(
                what,
                format!("the matrix is not positive definite (pivot {row} is not positive)"),
            ));
        }
        self.lower.clear();
        self.lower.resize(n * n, 0.0);
        for j in 0..n {
            for i in j..n {
                self.lower[i * n + j] = self.upper[j * n + i];
            }
        }
        self.inverse_diagonal.clear();
        self.inverse_diagonal
            .extend((0..n).map(|i| 1.0 / self.upper[i * n + i]));
        Ok(())
    }

    /// Size of the (square) matrix.
    pub fn size(&self) -> usize {
        self.n
    }

    /// Solves `M x = b` in place; fails if `b` does not have [`Self::size`] entries.
    pub fn solve_in_place(&self, b: &mut [f64]) -> Result<()> {
        if b.len() != self.n {
            return Err(Error::invalid(
                "Cholesky solve",
                format!(
                    "the right-hand side has {} entries, the {n} x {n} matrix needs {n}",
                    b.len(),
                    n = self.n
                ),
            ));
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx512() {
            // SAFETY: AVX-512 F was detected on this CPU.
            unsafe { solve_avx512(self, b) };
            return Ok(());
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: AVX2 was detected on this CPU.
            unsafe { solve_avx2(self, b) };
            return Ok(());
        }
        solve_body(self, b);
        Ok(())
    }
}

/// Pivots of the factor, and unknowns of the solves, handled per pass over the rest of
/// the matrix or the right-hand side (eight was slower for the solves of 128 unknowns).
const BLOCK: usize = 4;

/// Writes `L^T` (row-major, so row `k` is column `k` of `L`) of the lower triangle of `m`
/// into `upper`, which must be zero; the first non-positive pivot's row if there is one.
///
/// Right-looking: pivot `k` takes its root and divides the rest of its row (a column of
/// `L`) by it, then every later row `r` subtracts `L[r, k]` times that row from its own
/// part from `r` on: every step is a contiguous pass over a row. The pivots are taken
/// [`BLOCK`] at a time: each of the block's rows is finished and applied to the block's
/// later rows (the panel), then one pass per later row subtracts all of the block's rows
/// from it. Every entry still receives its subtractions one by one in the order of `k`
/// (the `unblocked_factor` of the tests), so the bits are those of one update per pivot,
/// with a quarter of the passes over the matrix.
#[inline(always)]
fn factor_body(m: &[f64], n: usize, upper: &mut [f64]) -> Option<usize> {
    // The upper triangle is the lower one transposed (the matrix is symmetric).
    for j in 0..n {
        for i in j..n {
            upper[j * n + i] = m[i * n + j];
        }
    }
    let mut k0 = 0;
    while k0 + BLOCK <= n {
        let end = k0 + BLOCK;
        for k in k0..end {
            if let Err(row) = finish_row(upper, n, k) {
                return Some(row);
            }
            for r in k + 1..end {
                subtract_pivot_row(upper, n, k, r);
            }
        }
        for r in end..n {
            let (above, below) = upper.split_at_mut(r * n);
            let x = std::array::from_fn(|s| above[(k0 + s) * n + r]);
            let pivot_row = |s: usize| &above[(k0 + s) * n + r..(k0 + s + 1) * n];
            subtract_rows(&mut below[r..n], std::array::from_fn(pivot_row), x);
        }
        k0 = end;
    }
    for k in k0..n {
        if let Err(row) = finish_row(upper, n, k) {
            return Some(row);
        }
        for r in k + 1..n {
            subtract_pivot_row(upper, n, k, r);
        }
    }
    None
}

/// Row `r` of `L^T`, from column `r` on, minus `L[r, k]` times row `k` (`k < r`).
#[inline(always)]
fn subtract_pivot_row(upper: &mut [f64], n: usize, k: usize, r: usize) {
    let (above, below) = upper.split_at_mut(r * n);
    let x = above[k * n + r];
    for (a, p) in below[r..n].iter_mut().zip(&above[k * n + r..(k + 1) * n]) {
        *a -= x * p;
    }
}

/// Takes the root of pivot `k` and divides the rest of row `k` of `L^T` by it; `Err(k)`
/// if the pivot is not positive (NaN included).
#[inline(always)]
fn finish_row(upper: &mut [f64], n: usize, k: usize) -> std::result::Result<(), usize> {
    let pivot = upper[k * n + k];
    if pivot.is_nan() || pivot <= 0.0 {
        return Err(k);
    }
    let root = pivot.sqrt();
    upper[k * n + k] = root;
    for v in &mut upper[k * n + k + 1..(k + 1) * n] {
        *v /= root;
    }
    Ok(())
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn factor_avx2(m: &[f64], n: usize, upper: &mut [f64]) -> Option<usize> {
    factor_body(m, n, upper)
}

/// The same body with eight-lane registers: the passes are element-wise, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn factor_avx512(m: &[f64], n: usize, upper: &mut [f64]) -> Option<usize> {
    factor_body(m, n, upper)
}

/// Forward solve with `L`, then backward with `L^T`. Each unknown, once known, is
/// subtracted from the rest of the right-hand side (a contiguous axpy over a row of `L^T`
/// forward and of `L` backward), so no step waits on a reduction.
///
/// The unknowns are found [`BLOCK`] at a time: the block's own entries first, in
/// order, then one pass subtracts all of the block's rows from the rest. Every entry of
/// `b` still receives its subtractions one by one in the unblocked order (the
/// `unblocked_solve` of the tests), so the bits are those of one axpy per unknown, with a
/// quarter of the passes over `b`.
#[inline(always)]
fn solve_body(factor: &Cholesky, b: &mut [f64]) {
    let (n, lower, upper) = (b.len(), &factor.lower, &factor.upper);
    let inverse_diagonal = &factor.inverse_diagonal;
    // Forward: unknowns i..i + BLOCK, then rows i.. of L^T from i + BLOCK on.
    let mut i = 0;
    while i + BLOCK <= n {
        let mut x = [0.0; BLOCK];
        for r in 0..BLOCK {
            for (s, xs) in x.iter().enumerate().take(r) {
                b[i + r] -= upper[(i + s) * n + i + r] * xs;
            }
            b[i + r] *= inverse_diagonal[i + r];
            x[r] = b[i + r];
        }
        let from = i + BLOCK;
        let row = |s: usize| &upper[(i + s) * n + from..(i + s + 1) * n];
        subtract_rows(&mut b[from..], std::array::from_fn(row), x);
        i = from;
    }
    for i in i..n {
        b[i] *= inverse_diagonal[i];
        let x = b[i];
        for (bj, u) in b[i + 1..]
            .iter_mut()
            .zip(&upper[i * n + i + 1..(i + 1) * n])
        {
            *bj -= u * x;
        }
    }
    // Backward: unknowns top, top - 1, .. (BLOCK of them), then rows top.. of L
    // below the block.
    let mut end = n;
    while end >= BLOCK {
        let top = end - 1;
        let mut x = [0.0; BLOCK];
        for r in 0..BLOCK {
            for (s, xs) in x.iter().enumerate().take(r) {
                b[top - r] -= lower[(top - s) * n + top - r] * xs;
            }
            b[top - r] *= inverse_diagonal[top - r];
            x[r] = b[top - r];
        }
        let below = end - BLOCK;
        let row = |s: usize| &lower[(top - s) * n..(top - s) * n + below];
        subtract_rows(&mut b[..below], std::array::from_fn(row), x);
        end = below;
    }
    for i in (0..end).rev() {
        b[i] *= inverse_diagonal[i];
        let x = b[i];
        for (bj, l) in b[..i].iter_mut().zip(&lower[i * n..i * n + i]) {
            *bj -= l * x;
        }
    }
}

/// `b[j] = ((b[j] - rows[0][j] x[0]) - rows[1][j] x[1]) - ..`: the block's subtractions
/// in order, in one pass (every row at least as long as `b`).
#[inline(always)]
fn subtract_rows(b: &mut [f64], rows: [&[f64]; BLOCK], x: [f64; BLOCK]) {
    let len = b.len();
    // Equal lengths, stated once, so that the loop indexes without bounds checks and
    // vectorises over j.
    let rows = rows.map(|r| &r[..len]);
    for j in 0..len {
        let mut v = b[j];
        for s in 0..BLOCK {
            v -= rows[s][j] * x[s];
        }
        b[j] = v;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn solve_avx2(factor: &Cholesky, b: &mut [f64]) {
    solve_body(factor, b)
}

/// The same body with eight-lane registers: the passes are element-wise, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn solve_avx512(factor: &Cholesky, b: &mut [f64]) {
    solve_body(factor, b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// A symmetric positive definite `n x n` matrix of condition number about 1e3.
    fn spd(n: usize) -> DMatrix<f64> {
        let b = DMatrix::from_fn(n, n, |i, j| (1.7 * i as f64 + 0.3 * j as f64).sin());
        DMatrix::identity(n, n) + b.tr_mul(&b) * (10.0 / n as f64)
    }

    fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
        m.transpose().as_slice().to_vec()
    }

    #[test]
    fn the_factor_and_the_solve_match_nalgebra() {
        // Sizes around the 8-wide blocks and the projection's 128 frames.
        for n in [1, 2, 5, 8, 9, 23, 128, 131] {
            let m = spd(n);
            let ours = Cholesky::factor(&row_major(&m), n, "test matrix").unwrap();
            assert_eq!(ours.size(), n);
            let theirs = m.clone().cholesky().unwrap();
            let l = theirs.l();
            for i in 0..n {
                for j in 0..n {
                    let (got, want) = (ours.lower[i * n + j], l[(i, j)]);
                    assert!(
                        (got - want).abs() <= 1e-13 * want.abs().max(1.0),
                        "n {n}, L[{i}, {j}]"
                    );
                }
            }
            let b = DVector::from_fn(n, |i, _| (0.9 * i as f64).cos() + 0.1);
            let mut x = b.as_slice().to_vec();
            ours.solve_in_place(&mut x).unwrap();
            let want = theirs.solve(&b);
            for (i, (got, want)) in x.iter().zip(want.iter()).enumerate() {
                assert!(
                    (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                    "n {n}, x[{i}]"
                );
            }
            // And the residual of the system itself.
            let residual = &m * DVector::from_column_slice(&x) - &b;
            assert!(residual.amax() <= 1e-11 * b.amax(), "n {n}");
        }
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_is_refused_with_its_pivot() {
        // [[1, 2], [2, 1]] has eigenvalues 3 and -1: the second pivot is 1 - 4 < 0.
        let err = Cholesky::factor(&[1.0, 2.0, 2.0, 1.0], 2, "test matrix").unwrap_err();
        assert!(err.to_string().contains("pivot 1"), "{err}");
        let err = Cholesky::factor(&[1.0, f64::NAN, f64::NAN, 1.0], 2, "test").unwrap_err();
        assert!(err.to_string().contains("pivot 1"), "{err}");
        let err = Cholesky::factor(&[1.0; 3], 2, "test matrix").unwrap_err();
        assert!(err.to_string().contains("needs 4 entries"), "{err}");
        let factor = Cholesky::factor(&[4.0, 0.0, 0.0, 9.0], 2, "test matrix").unwrap();
        let err = factor.solve_in_place(&mut [1.0; 3]).unwrap_err();
        assert!(err.to_string().contains("has 3 entries"), "{err}");
    }

    /// One axpy per unknown, forward then backward: the order of operations the blocked
    /// solve keeps.
    fn unblocked_solve(factor: &Cholesky, b: &mut [f64]) {
        let (n, lower, upper) = (b.len(), &factor.lower, &factor.upper);
        for i in 0..n {
            b[i] *= factor.inverse_diagonal[i];
            for j in i + 1..n {
                b[j] -= upper[i * n + j] * b[i];
            }
        }
        for i in (0..n).rev() {
            b[i] *= factor.inverse_diagonal[i];
            for j in 0..i {
                b[j] -= lower[i * n + j] * b[i];
            }
        }
    }

    /// Right-looking, one pivot at a time: the order of operations the blocked factor
    /// keeps.
    fn unblocked_factor(m: &[f64], n: usize) -> Vec<f64> {
        let mut l = m.to_vec();
        for k in 0..n {
            l[k * n + k] = l[k * n + k].sqrt();
            for i in k + 1..n {
                l[i * n + k] /= l[k * n + k];
            }
            for i in k + 1..n {
                for j in k + 1..=i {
                    l[i * n + j] -= l[i * n + k] * l[j * n + k];
                }
            }
        }
        for i in 0..n {
            l[i * n + i + 1..(i + 1) * n].fill(0.0);
        }
        l
    }

    #[test]
    fn the_blocked_factor_gives_the_bits_of_one_update_per_pivot() {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for n in [1, 2, 3, 4, 5, 6, 7, 8, 9, 13, 127, 128, 130] {
            let m = row_major(&spd(n));
            let c = Cholesky::factor(&m, n, "test matrix").unwrap();
            assert_eq!(bits(&c.lower), bits(&unblocked_factor(&m, n)), "n {n}");
        }
        // A failing pivot inside a block and in the remainder is still the first one.
        for (n, bad) in [(9, 5), (9, 8)] {
            let mut m = row_major(&spd(n));
            m[bad * n + bad] = -1.0;
            let err = Cholesky::factor(&m, n, "test matrix").unwrap_err();
            assert!(err.to_string().contains(&format!("pivot {bad} ")), "{err}");
        }
    }

    #[test]
    fn the_blocked_solve_gives_the_bits_of_one_axpy_per_unknown() {
        // Sizes below, at and around multiples of the block of four (the remainders of
        // both passes), and the projection's 128.
        for n in [1, 2, 3, 4, 5, 6, 7, 8, 9, 13, 127, 128, 130] {
            let c = Cholesky::factor(&row_major(&spd(n)), n, "test matrix").unwrap();
            let b: Vec<f64> = (0..n).map(|i| (0.31 * i as f64).sin() * 1e3).collect();
            let (mut blocked, mut reference) = (b.clone(), b);
            c.solve_in_place(&mut blocked).unwrap();
            unblocked_solve(&c, &mut reference);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&blocked), bits(&reference), "n {n}");
        }
    }

    #[test]
    fn the_avx2_copy_gives_the_portable_bits() {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            for n in [3, 8, 13, 64, 128, 130] {
                let m = row_major(&spd(n));
                let (mut fast, mut portable) = (vec![0.0; n * n], vec![0.0; n * n]);
                // SAFETY: AVX2 was detected.
                assert_eq!(unsafe { factor_avx2(&m, n, &mut fast) }, None);
                assert_eq!(factor_body(&m, n, &mut portable), None);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fast), bits(&portable), "factor, n {n}");
                if has_avx512() {
                    let mut wide = vec![0.0; n * n];
                    // SAFETY: AVX-512 F was detected.
                    assert_eq!(unsafe { factor_avx512(&m, n, &mut wide) }, None);
                    assert_eq!(bits(&wide), bits(&portable), "AVX-512 factor, n {n}");
                }
                let c = Cholesky::factor(&m, n, "test matrix").unwrap();
                let b: Vec<f64> = (0..n).map(|i| (0.31 * i as f64).sin() * 1e3).collect();
                let (mut fast, mut portable, mut wide) = (b.clone(), b.clone(), b);
                // SAFETY: AVX2 was detected.
                unsafe { solve_avx2(&c, &mut fast) };
                solve_body(&c, &mut portable);
                assert_eq!(bits(&fast), bits(&portable), "solve, n {n}");
                if has_avx512() {
                    // SAFETY: AVX-512 F was detected.
                    unsafe { solve_avx512(&c, &mut wide) };
                    assert_eq!(bits(&wide), bits(&portable), "AVX-512 solve, n {n}");
                }
            }
            return;
        }
        println!("no AVX2 on this CPU: only the portable copy runs");
    }
}
