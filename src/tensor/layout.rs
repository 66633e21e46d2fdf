//! Shape ops: reshape, transpose, narrow, cat, broadcast_to.
//!
//! Tensors are always contiguous: reshape shares the buffer, while transpose, narrow and
//! broadcast_to materialise a copy (one strided gather). Kernels therefore only ever see
//! dense arrays, and a transposed matmul operand is passed as a flag instead of a copy.

use super::backprop::Op;
use super::shape::{broadcast_strides, check_broadcast_to, contiguous_strides, numel};
use super::Tensor;
use crate::backend::Storage;
use crate::backend::StridedLayout;
use crate::error::{Error, Result};

impl Tensor {
    /// The same values with a new shape of equal element count (shares the buffer).
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        if numel(shape) != self.numel() {
            return Err(Error::shape(
                "reshape",
                format!(
                    "cannot reshape {:?} ({} elements) to {:?} ({} elements)",
                    self.shape(),
                    self.numel(),
                    shape,
                    numel(shape)
                ),
            ));
        }
        Ok(Tensor::derived_shared(
            self.0.storage.clone(),
            shape.to_vec(),
            self.device(),
            &[self],
            || Op::Reshape(self.clone()),
        ))
    }

    /// All elements as one axis.
    pub fn flatten_all(&self) -> Result<Tensor> {
        self.reshape(&[self.numel()])
    }

    /// Inserts an axis of size 1 at `axis` (0..=rank).
    pub fn unsqueeze(&self, axis: usize) -> Result<Tensor> {
        if axis > self.rank() {
            return Err(Error::Axis {
                op: "unsqueeze",
                axis,
                shape: self.shape().to_vec(),
            });
        }
        let mut shape = self.shape().to_vec();
        shape.insert(axis, 1);
        self.reshape(&shape)
    }

    /// Swaps axes `a` and `b` (materialised: the result is a contiguous copy).
    pub fn transpose(&self, a: usize, b: usize) -> Result<Tensor> {
        self.check_axis("transpose", a)?;
        self.check_axis("transpose", b)?;
        if a == b {
            return Ok(self.clone());
        }
        let mut shape = self.shape().to_vec();
        let mut strides = contiguous_strides(self.shape());
        shape.swap(a, b);
        strides.swap(a, b);
        if swap_keeps_element_order(self.shape(), a, b) {
            // The same values in the same order: share the buffer, as a reshape does (for
            // example [b, heads, 1, d] to [b, 1, heads, d] at every decode step).
            return Ok(Tensor::derived_shared(
                self.0.storage.clone(),
                shape,
                self.device(),
                &[self],
                || Op::Transpose(self.clone(), a, b),
            ));
        }
        let storage = self.storage().copy_strided(&StridedLayout {
            shape: shape.clone(),
            strides,
            offset: 0,
        })?;
        Ok(Tensor::derived(
            storage,
            shape,
            self.device(),
            &[self],
            || Op::Transpose(self.clone(), a, b),
        ))
    }

    /// The transpose of the last two axes.
    pub fn t(&self) -> Result<Tensor> {
        if self.rank() < 2 {
            return Err(Error::shape(
                "t",
                format!("needs at least 2 axes, got {:?}", self.shape()),
            ));
        }
        self.transpose(self.rank() - 2, self.rank() - 1)
    }

    /// Elements `start..start + len` of `axis` (a contiguous copy).
    pub fn narrow(&self, axis: usize, start: usize, len: usize) -> Result<Tensor> {
        self.check_axis("narrow", axis)?;
        let dim = self.shape()[axis];
        if start + len > dim {
            return Err(Error::shape(
                "narrow",
                format!(
                    "range {start}..{} is outside axis {axis} of {:?}",
                    start + len,
                    self.shape()
                ),
            ));
        }
        if start == 0 && len == dim {
            return Ok(self.clone());
        }
        let strides = contiguous_strides(self.shape());
        let mut shape = self.shape().to_vec();
        shape[axis] = len;
        let layout = StridedLayout {
            shape: shape.clone(),
            offset: start * strides[axis],
            strides,
        };
        let storage = self.storage().copy_strided(&layout)?;
        Ok(Tensor::derived(
            storage,
            shape,
            self.device(),
            &[self],
            || Op::Narrow {
                input: self.clone(),
                axis,
                start,
            },
        ))
    }

    /// Joins tensors along `axis`; all other axes must match.
    pub fn cat(tensors: &[&Tensor], axis: usize) -> Result<Tensor> {
        let first = tensors
            .first()
            .ok_or_else(|| Error::invalid("cat", "no tensors to concatenate"))?;
        first.check_axis("cat", axis)?;
        let mut total = 0;
        for t in tensors {
            first.same_device("cat", t)?;
            let compatible = t.rank() == first.rank()
                && t.shape()
                    .iter()
                    .zip(first.shape())
                    .enumerate()
                    .all(|(i, (a, b))| i == axis || a == b);
            if !compatible {
                let shapes: Vec<_> = tensors.iter().map(|t| t.shape().to_vec()).collect();
                return Err(Error::shape(
                    "cat",
                    format!("shapes {shapes:?} differ outside axis {axis}"),
                ));
            }
            total += t.shape()[axis];
        }
        let outer = numel(&first.shape()[..axis]);
        let inner = numel(&first.shape()[axis + 1..]);
        let parts: Vec<(&Storage, usize)> = tensors
            .iter()
            .map(|t| (t.storage(), t.shape()[axis] * inner))
            .collect();
        let storage = Storage::cat_columns(&parts, outer)?;
        let mut shape = first.shape().to_vec();
        shape[axis] = total;
        Ok(Tensor::derived(
            storage,
            shape,
            first.device(),
            tensors,
            || Op::Cat {
                inputs: tensors.iter().map(|t| (*t).clone()).collect(),
                axis,
            },
        ))
    }

    /// Repeats the values to `shape` by NumPy broadcasting (a contiguous copy).
    pub fn broadcast_to(&self, shape: &[usize]) -> Result<Tensor> {
        check_broadcast_to("broadcast_to", self.shape(), shape)?;
        if self.shape() == shape {
            return Ok(self.clone());
        }
        let layout = StridedLayout {
            shape: shape.to_vec(),
            strides: broadcast_strides(self.shape(), shape),
            offset: 0,
        };
        let storage = self.storage().copy_strided(&layout)?;
        Ok(Tensor::derived(
            storage,
            shape.to_vec(),
            self.device(),
            &[self],
            || Op::BroadcastTo(self.clone()),
        ))
    }
}

/// Whether swapping axes `a` and `b` of a row-major `shape` leaves every element where it
/// is: true when the axes longer than 1 keep their order (axes of length 1 move freely).
fn swap_keeps_element_order(shape: &[usize], a: usize, b: usize) -> bool {
    let swapped = |i: usize| {
        if i == a {
            b
        } else if i == b {
            a
        } else {
            i
        }
    };
    let long_axes = |order: &mut dyn Iterator<Item = usize>| -> Vec<usize> {
        order.filter(|&i| shape[i] > 1).collect()
    };
    long_axes(&mut (0..shape.len())) == long_axes(&mut (0..shape.len()).map(swapped))
}
