//! Reductions: sum, mean, max and min over one axis or over all elements.

use super::backprop::Op;
use super::shape::split_at_axis;
use super::Tensor;
use crate::backend::{ReduceDims, ReduceOp};
use crate::error::{Error, Result};

impl Tensor {
    /// Reduces `axis` keeping it as size 1 (the recorded primitive).
    fn reduce_keepdim(&self, op: ReduceOp, axis: usize, name: &'static str) -> Result<Tensor> {
        self.check_axis(name, axis)?;
        let (outer, len, inner) = split_at_axis(self.shape(), axis);
        if len == 0 && op != ReduceOp::Sum {
            return Err(Error::shape(
                name,
                format!("cannot reduce empty axis {axis} of {:?}", self.shape()),
            ));
        }
        let storage = self
            .storage()
            .reduce(op, ReduceDims { outer, len, inner })?;
        let mut shape = self.shape().to_vec();
        shape[axis] = 1;
        Ok(Tensor::derived(
            storage,
            shape,
            self.device(),
            &[self],
            || Op::Reduce {
                input: self.clone(),
                op,
                axis,
            },
        ))
    }

    fn reduce_axis(
        &self,
        op: ReduceOp,
        axis: usize,
        keepdim: bool,
        name: &'static str,
    ) -> Result<Tensor> {
        let kept = self.reduce_keepdim(op, axis, name)?;
        if keepdim {
            Ok(kept)
        } else {
            let mut shape = self.shape().to_vec();
            shape.remove(axis);
            kept.reshape(&shape)
        }
    }

    /// Sum over `axis`; `keepdim` keeps it as size 1.
    pub fn sum(&self, axis: usize, keepdim: bool) -> Result<Tensor> {
        self.reduce_axis(ReduceOp::Sum, axis, keepdim, "sum")
    }

    /// Mean over `axis`; `keepdim` keeps it as size 1.
    pub fn mean(&self, axis: usize, keepdim: bool) -> Result<Tensor> {
        let n = self.dim(axis)?;
        self.sum(axis, keepdim)?.mul_scalar(1.0 / n as f32)
    }

    /// Maximum over `axis` (the gradient is shared equally among tied maxima).
    pub fn max(&self, axis: usize, keepdim: bool) -> Result<Tensor> {
        self.reduce_axis(ReduceOp::Max, axis, keepdim, "max")
    }

    /// Minimum over `axis` (the gradient is shared equally among tied minima).
    pub fn min(&self, axis: usize, keepdim: bool) -> Result<Tensor> {
        self.reduce_axis(ReduceOp::Min, axis, keepdim, "min")
    }

    /// Sum of all elements, as a scalar.
    pub fn sum_all(&self) -> Result<Tensor> {
        self.flatten_all()?.sum(0, false)
    }

    /// Mean of all elements, as a scalar.
    pub fn mean_all(&self) -> Result<Tensor> {
        let n = self.numel();
        self.sum_all()?.mul_scalar(1.0 / n as f32)
    }

    /// Largest element, as a scalar.
    pub fn max_all(&self) -> Result<Tensor> {
        self.flatten_all()?.max(0, false)
    }

    /// Smallest element, as a scalar.
    pub fn min_all(&self) -> Result<Tensor> {
        self.flatten_all()?.min(0, false)
    }

    /// Sums broadcast axes away so the result has `shape` (the adjoint of broadcast_to).
    pub(crate) fn sum_to_shape(&self, shape: &[usize]) -> Result<Tensor> {
        if self.shape() == shape {
            return Ok(self.clone());
        }
        let lead = self.rank().checked_sub(shape.len()).ok_or_else(|| {
            Error::shape(
                "sum_to_shape",
                format!("{:?} has fewer axes than {:?}", self.shape(), shape),
            )
        })?;
        let mut t = self.clone();
        for _ in 0..lead {
            t = t.sum(0, false)?;
        }
        for (axis, &d) in shape.iter().enumerate() {
            if d == 1 && t.shape()[axis] != 1 {
                t = t.sum(axis, true)?;
            }
        }
        if t.shape() != shape {
            return Err(Error::shape(
                "sum_to_shape",
                format!("{:?} does not reduce to {:?}", self.shape(), shape),
            ));
        }
        Ok(t)
    }
}
