//! Cholesky factorisation of a small dense symmetric positive definite matrix, and solves
//! with it, for the limit projection's normal matrices.
//!
//! The projection factors `I + rho A^T A` (128 x 128 for a trajectory of 128 frames)
//! about a hundred times per trajectory and solves with each factor hundreds of times.
//! Both are written as axpys over contiguous rows (the factor is kept as `L` and as `L^T`,
//! both row-major), element-wise operations in a fixed order, so the AVX2 copy (chosen at
//! run time) and the portable copy give the same bits.

use crate::backend::cpu::simd::has_avx2;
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
        let mut lower = vec![0.0; n * n];
        #[cfg(target_arch = "x86_64")]
        let pivot = if has_avx2() {
            // SAFETY: AVX2 was detected on this CPU.
            unsafe { factor_avx2(m, n, &mut lower) }
        } else {
            factor_body(m, n, &mut lower)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let pivot = factor_body(m, n, &mut lower);
        if let Some(row) = pivot {
            return Err(Error::invalid(
                what,
                format!("the matrix is not positive definite (pivot {row} is not positive)"),
            ));
        }
        let mut upper = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                upper[j * n + i] = lower[i * n + j];
            }
        }
        let inverse_diagonal = (0..n).map(|i| 1.0 / lower[i * n + i]).collect();
        Ok(Cholesky {
            n,
            lower,
            upper,
            inverse_diagonal,
        })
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
        if has_avx2() {
            // SAFETY: AVX2 was detected on this CPU.
            unsafe { solve_avx2(self, b) };
            return Ok(());
        }
        solve_body(self, b);
        Ok(())
    }
}

/// Writes `L` of the lower triangle of `m` into `lower`; the first non-positive pivot's
/// row if there is one.
///
/// Right-looking: pivot `k` scales column `k`, then every later row `i` subtracts
/// `L[i, k]` times that column from its trailing part. The column is copied out first so
/// that each update is a contiguous axpy over a row, with no dependent reduction.
#[inline(always)]
fn factor_body(m: &[f64], n: usize, lower: &mut [f64]) -> Option<usize> {
    for i in 0..n {
        lower[i * n..i * n + i + 1].copy_from_slice(&m[i * n..i * n + i + 1]);
    }
    let mut column = vec![0.0; n];
    for k in 0..n {
        let pivot = lower[k * n + k];
        // NaN is refused too.
        if pivot.is_nan() || pivot <= 0.0 {
            return Some(k);
        }
        let root = pivot.sqrt();
        lower[k * n + k] = root;
        for i in k + 1..n {
            lower[i * n + k] /= root;
            column[i] = lower[i * n + k];
        }
        for i in k + 1..n {
            let l_ik = column[i];
            for (a, c) in lower[i * n + k + 1..i * n + i + 1]
                .iter_mut()
                .zip(&column[k + 1..i + 1])
            {
                *a -= l_ik * c;
            }
        }
    }
    None
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn factor_avx2(m: &[f64], n: usize, lower: &mut [f64]) -> Option<usize> {
    factor_body(m, n, lower)
}

/// Forward solve with `L`, then backward with `L^T`. Each unknown, once known, is
/// subtracted from the rest of the right-hand side (a contiguous axpy over a row of `L^T`
/// forward and of `L` backward), so no step waits on a reduction.
#[inline(always)]
fn solve_body(factor: &Cholesky, b: &mut [f64]) {
    let (n, lower, upper) = (b.len(), &factor.lower, &factor.upper);
    let inverse_diagonal = &factor.inverse_diagonal;
    for i in 0..n {
        b[i] *= inverse_diagonal[i];
        let x = b[i];
        for (bj, u) in b[i + 1..]
            .iter_mut()
            .zip(&upper[i * n + i + 1..(i + 1) * n])
        {
            *bj -= u * x;
        }
    }
    for i in (0..n).rev() {
        b[i] *= inverse_diagonal[i];
        let x = b[i];
        for (bj, l) in b[..i].iter_mut().zip(&lower[i * n..i * n + i]) {
            *bj -= l * x;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn solve_avx2(factor: &Cholesky, b: &mut [f64]) {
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
                let c = Cholesky::factor(&m, n, "test matrix").unwrap();
                let b: Vec<f64> = (0..n).map(|i| (0.31 * i as f64).sin() * 1e3).collect();
                let (mut fast, mut portable) = (b.clone(), b);
                // SAFETY: AVX2 was detected.
                unsafe { solve_avx2(&c, &mut fast) };
                solve_body(&c, &mut portable);
                assert_eq!(bits(&fast), bits(&portable), "solve, n {n}");
            }
            return;
        }
        println!("no AVX2 on this CPU: only the portable copy runs");
    }
}
