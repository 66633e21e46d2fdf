//! Differentiable batched symmetric eigen-decomposition and eigenvector sign fixing.

use super::backprop::Op;
use super::{no_grad, Tensor};
use crate::backend::EighSpec;
use crate::error::{Error, Result};
use std::sync::Arc;

/// Relative eigenvalue gap below which the eigenvector backward is broadened: the factor
/// 1/(l_j - l_i) becomes d/(d^2 + eps^2) with d = l_j - l_i and eps = this times the
/// largest |l| of the matrix. Far from degeneracy (|d| >> eps) it is the exact 1/d; at a
/// repeated eigenvalue it is 0 instead of infinity, so near-degenerate covariances give
/// large but finite gradients, never NaN.
pub const EIGH_GAP_REL: f32 = 1e-5;

impl Tensor {
    /// Eigen-decomposition of symmetric `[.., n, n]` matrices: eigenvalues ascending
    /// `[.., n]` and orthonormal eigenvectors as columns `[.., n, n]`, so that
    /// `a = V diag(l) V^T`. Only the symmetric part of `a` is used.
    pub fn eigh(&self) -> Result<(Tensor, Tensor)> {
        const OP: &str = "eigh";
        let r = self.rank();
        if r < 2 || self.shape()[r - 1] != self.shape()[r - 2] {
            return Err(Error::shape(
                OP,
                format!("needs square matrices [.., n, n], got {:?}", self.shape()),
            ));
        }
        let n = self.shape()[r - 1];
        let batch = self.numel() / (n * n).max(1);
        let (w, v) = self.storage().eigh(EighSpec { batch, n })?;
        let values_shape = self.shape()[..r - 1].to_vec();
        let dev = self.device();
        let values_plain = Tensor::from_storage(w, values_shape.clone(), dev.clone(), None);
        let vectors_plain = Tensor::from_storage(v, self.shape().to_vec(), dev.clone(), None);
        // Two outputs of one op: each records its own backward term; their sum is the
        // full formula because it is linear in (l_bar, V_bar).
        let values = Tensor::derived_shared(
            Arc::clone(&values_plain.0.storage),
            values_shape,
            dev,
            &[self],
            || Op::EighValues {
                a: self.clone(),
                vectors: vectors_plain.clone(),
            },
        );
        let vectors = Tensor::derived_shared(
            Arc::clone(&vectors_plain.0.storage),
            self.shape().to_vec(),
            dev,
            &[self],
            || Op::EighVectors {
                a: self.clone(),
                values: values_plain.clone(),
            },
        );
        Ok((values, vectors))
    }

    /// Flips each eigenvector column of `[.., n, k]` so that its largest-magnitude
    /// component is positive (ties: the sum of the tied components decides, 0 keeps the
    /// sign). The sign is a constant for autograd; the flip itself is differentiable.
    pub fn canonicalize_eigenvector_signs(&self) -> Result<Tensor> {
        let signs = no_grad(|| -> Result<Tensor> {
            let v = self.detach();
            let rows = column_axis("canonicalize_eigenvector_signs", &v)?;
            let mag = v.abs()?;
            let peak = mag.max(rows, true)?;
            let at_peak = mag.eq_mask(&peak)?;
            nonzero_sign(&v.mul(&at_peak)?.sum(rows, true)?)
        })?;
        self.mul(&signs)
    }

    /// Flips each eigenvector column of `[.., n, k]` so that it has a non-negative dot
    /// product with the same column of `reference` (same shape).
    pub fn align_eigenvector_signs(&self, reference: &Tensor) -> Result<Tensor> {
        const OP: &str = "align_eigenvector_signs";
        if self.shape() != reference.shape() {
            return Err(Error::shape(
                OP,
                format!(
                    "vectors {:?} and reference {:?} differ",
                    self.shape(),
                    reference.shape()
                ),
            ));
        }
        let signs = no_grad(|| -> Result<Tensor> {
            let v = self.detach();
            let rows = column_axis(OP, &v)?;
            nonzero_sign(&v.mul(&reference.detach())?.sum(rows, true)?)
        })?;
        self.mul(&signs)
    }
}

/// The axis running along each column of a `[.., n, k]` tensor.
fn column_axis(op: &'static str, v: &Tensor) -> Result<usize> {
    if v.rank() < 2 {
        return Err(Error::shape(
            op,
            format!(
                "needs eigenvectors as columns [.., n, k], got {:?}",
                v.shape()
            ),
        ));
    }
    Ok(v.rank() - 2)
}

/// sign(x) with 0 mapped to +1.
fn nonzero_sign(x: &Tensor) -> Result<Tensor> {
    let s = x.sign()?;
    // s + (1 - |s|): -1 -> -1, 1 -> 1, 0 -> 1.
    s.add(&s.abs()?.neg()?.add_scalar(1.0)?)
}
