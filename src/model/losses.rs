//! The CycleVAE's loss terms, each a small function of tensors (paper eqs. 7-11).

use crate::error::{Error, Result};
use crate::tensor::Tensor;

/// KL(N(mu, exp(logvar)) || N(0, I)), summed over latent dimensions, averaged over the
/// batch: 0.5 * sum(mu^2 + exp(logvar) - 1 - logvar) / batch.
pub fn kl_to_standard_normal(mu: &Tensor, logvar: &Tensor) -> Result<Tensor> {
    let batch = mu.dim(0)? as f32;
    mu.square()?
        .add(&logvar.exp()?)?
        .sub(logvar)?
        .add_scalar(-1.0)?
        .sum_all()?
        .mul_scalar(0.5 / batch)
}

/// `|| mean_b(a) - mean_b(b) ||^2` between the batch means of two `[batch, d]` sets
/// (the paper's L_mean, first-order alignment).
pub fn mean_matching(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    check_same_width("mean_matching", a, b)?;
    a.mean(0, false)?
        .sub(&b.mean(0, false)?)?
        .square()?
        .sum_all()
}

/// Sample covariance `(x - mean)^T (x - mean) / (batch - 1)` of `[batch, d]` rows.
pub fn covariance(x: &Tensor) -> Result<Tensor> {
    let batch = x.dim(0)?;
    if batch < 2 {
        return Err(Error::shape(
            "covariance",
            format!("needs at least 2 rows, got {:?}", x.shape()),
        ));
    }
    let centred = x.sub(&x.mean(0, true)?)?;
    centred
        .matmul_ex(&centred, true, false)?
        .mul_scalar(1.0 / (batch - 1) as f32)
}

/// The top-`k` eigenvectors (columns, largest eigenvalue first) of a symmetric `[d, d]`.
pub fn top_eigenvectors(cov: &Tensor, k: usize) -> Result<Tensor> {
    let d = cov.dim(0)?;
    if k == 0 || k > d {
        return Err(Error::invalid(
            "top_eigenvectors",
            format!("k = {k} must be in 1..={d}"),
        ));
    }
    let (_, vectors) = cov.eigh()?;
    // eigh sorts ascending: the last k columns, reversed so the largest comes first.
    let cols: Vec<Tensor> = (0..k)
        .map(|i| vectors.narrow(1, d - 1 - i, 1))
        .collect::<Result<_>>()?;
    let refs: Vec<&Tensor> = cols.iter().collect();
    Tensor::cat(&refs, 1)
}

/// `|| Q_a(k) - Q_b(k) ||_F^2` between the top-`k` covariance eigenvectors of two
/// `[batch, d]` sets, each of `a`'s eigenvectors sign-aligned to its counterpart in `b`
/// (an eigenvector is defined up to sign; the loss must not see that choice).
pub fn covariance_eigenvector_matching(a: &Tensor, b: &Tensor, k: usize) -> Result<Tensor> {
    check_same_width("covariance_eigenvector_matching", a, b)?;
    let qa = top_eigenvectors(&covariance(a)?, k)?;
    let qb = top_eigenvectors(&covariance(b)?, k)?;
    eigenvector_distance(&qa, &qb)
}

/// `|| Q_a - Q_b ||_F^2` for eigenvector columns `[d, k]`, after flipping each column of
/// `Q_a` to point the same way as its counterpart: invariant to either side's signs.
pub fn eigenvector_distance(qa: &Tensor, qb: &Tensor) -> Result<Tensor> {
    qa.align_eigenvector_signs(qb)?.sub(qb)?.square()?.sum_all()
}

fn check_same_width(op: &'static str, a: &Tensor, b: &Tensor) -> Result<()> {
    if a.rank() != 2 || b.rank() != 2 || a.shape()[1] != b.shape()[1] {
        return Err(Error::shape(
            op,
            format!(
                "needs [batch, d] sets of equal d, got {:?} and {:?}",
                a.shape(),
                b.shape()
            ),
        ));
    }
    Ok(())
}
