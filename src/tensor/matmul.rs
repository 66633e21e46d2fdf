//! Matrix products: 2-D and batched N-D with broadcast batch axes.

use super::backprop::Op;
use super::shape::{broadcast_shapes, numel};
use super::Tensor;
use crate::backend::MatmulSpec;
use crate::error::{Error, Result};

impl Tensor {
    /// `self @ rhs` over the last two axes; leading (batch) axes broadcast.
    pub fn matmul(&self, rhs: &Tensor) -> Result<Tensor> {
        self.matmul_ex(rhs, false, false)
    }

    /// `op(self) @ op(rhs)` where `op` transposes the last two axes when its flag is set,
    /// without materialising the transpose.
    pub fn matmul_ex(
        &self,
        rhs: &Tensor,
        lhs_transposed: bool,
        rhs_transposed: bool,
    ) -> Result<Tensor> {
        const OP: &str = "matmul";
        self.same_device(OP, rhs)?;
        if self.rank() < 2 || rhs.rank() < 2 {
            return Err(Error::shape(
                OP,
                format!(
                    "operands need at least 2 axes, got {:?} @ {:?}",
                    self.shape(),
                    rhs.shape()
                ),
            ));
        }
        let (ls, rs) = (self.shape(), rhs.shape());
        let (lr, rr) = (ls.len(), rs.len());
        let (m, k) = if lhs_transposed {
            (ls[lr - 1], ls[lr - 2])
        } else {
            (ls[lr - 2], ls[lr - 1])
        };
        let (k2, n) = if rhs_transposed {
            (rs[rr - 1], rs[rr - 2])
        } else {
            (rs[rr - 2], rs[rr - 1])
        };
        if k != k2 {
            return Err(Error::shape(
                OP,
                format!(
                    "inner sizes differ: {:?}{} @ {:?}{} ({k} vs {k2})",
                    ls,
                    if lhs_transposed { "^T" } else { "" },
                    rs,
                    if rhs_transposed { "^T" } else { "" }
                ),
            ));
        }
        let batch_shape = broadcast_shapes(OP, &ls[..lr - 2], &rs[..rr - 2])?;
        let batch = numel(&batch_shape);
        // Each operand either covers the whole batch, is one matrix reused (stride 0), or
        // is materialised to the full batch (a recorded broadcast, so gradients still sum).
        let expand = |t: &Tensor| -> Result<(Tensor, usize)> {
            let tr = t.rank();
            let own_batch = numel(&t.shape()[..tr - 2]);
            let mat = t.shape()[tr - 2] * t.shape()[tr - 1];
            if own_batch == 1 {
                Ok((t.clone(), 0))
            } else if t.shape()[..tr - 2] == batch_shape[..] {
                Ok((t.clone(), mat))
            } else {
                let mut full = batch_shape.clone();
                full.extend_from_slice(&t.shape()[tr - 2..]);
                Ok((t.broadcast_to(&full)?, mat))
            }
        };
        let (lhs, lhs_batch_stride) = expand(self)?;
        let (rhs_e, rhs_batch_stride) = expand(rhs)?;
        let spec = MatmulSpec {
            batch,
            m,
            n,
            k,
            lhs_batch_stride,
            rhs_batch_stride,
            lhs_transposed,
            rhs_transposed,
        };
        let storage = lhs.storage().matmul(rhs_e.storage(), &spec)?;
        let mut shape = batch_shape;
        shape.extend_from_slice(&[m, n]);
        Ok(Tensor::derived(
            storage,
            shape,
            self.device(),
            &[&lhs, &rhs_e],
            || Op::Matmul {
                lhs: lhs.clone(),
                rhs: rhs_e.clone(),
                lhs_transposed,
                rhs_transposed,
            },
        ))
    }

    /// `self + lhs^T @ rhs` for a running gradient sum of a weight used more than once
    /// (`lhs` `[k, m]`, `rhs` `[k, n]`, `self` `[m, n]`): when `self` is the only holder
    /// of its buffer and records no graph, the product is added onto that buffer as it
    /// is computed (no product-sized temporary, no separate add); otherwise product,
    /// then add.
    pub(crate) fn accumulate_transposed_product(
        mut self,
        lhs: &Tensor,
        rhs: &Tensor,
    ) -> Result<Tensor> {
        let (ls, rs) = (lhs.shape(), rhs.shape());
        let fits = ls.len() == 2
            && rs.len() == 2
            && ls[0] == rs[0]
            && self.shape() == [ls[1], rs[1]]
            && self.device().same(lhs.device())
            && self.device().same(rhs.device());
        if fits {
            let dims = (ls[1], rs[1], ls[0]);
            if let Some(acc) = self.storage_mut() {
                acc.add_transposed_product(lhs.storage(), rhs.storage(), dims)?;
                return Ok(self);
            }
        }
        self.accumulate(&lhs.matmul_ex(rhs, true, false)?)
    }

    /// That `self` `[rows, k]`, `weight` `[k, n]` and `bias` `[n]` make a linear layer on
    /// one device.
    fn check_linear(&self, op: &'static str, weight: &Tensor, bias: &Tensor) -> Result<()> {
        self.same_device(op, weight)?;
        self.same_device(op, bias)?;
        let (xs, ws, bs) = (self.shape(), weight.shape(), bias.shape());
        if xs.len() != 2 || ws.len() != 2 || bs.len() != 1 || xs[1] != ws[0] || bs[0] != ws[1] {
            return Err(Error::shape(
                op,
                format!("need [rows, k] @ [k, n] + [n], got {xs:?} @ {ws:?} + {bs:?}"),
            ));
        }
        Ok(())
    }

    /// `self @ weight + bias` for `self` `[rows, k]`, `weight` `[k, n]`, `bias` `[n]`: a
    /// linear layer. The bias is added as the product is stored (on the CPU to each
    /// thread's block while it is still in cache), not in a second pass over the output.
    /// Gradients are those of the product followed by a broadcast add.
    pub fn matmul_bias(&self, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
        self.check_linear("matmul_bias", weight, bias)?;
        let (xs, ws) = (self.shape(), weight.shape());
        let spec = MatmulSpec {
            batch: 1,
            m: xs[0],
            n: ws[1],
            k: xs[1],
            lhs_batch_stride: 0,
            rhs_batch_stride: 0,
            lhs_transposed: false,
            rhs_transposed: false,
        };
        let storage = self
            .storage()
            .matmul_bias(weight.storage(), bias.storage(), &spec)?;
        Ok(Tensor::derived(
            storage,
            vec![spec.m, spec.n],
            self.device(),
            &[self, weight, bias],
            || Op::MatmulBias {
                x: self.clone(),
                weight: weight.clone(),
                bias: bias.clone(),
            },
        ))
    }

    /// `self @ weight[:, start..start + len] + bias[start..start + len]`: a linear layer on
    /// a block of columns of a fused weight (one third of a fused QKV projection).
    ///
    /// Without gradients to record it gives the values of [`narrow`](Tensor::narrow)ing
    /// the weight first, bit for bit, and on the CPU reads the block where it lies in
    /// `weight` instead of copying it (for a decode step at batch 1 those copies were
    /// 16 % of the step). With gradients it narrows, and the gradients are those of the
    /// narrow and of [`matmul_bias`](Tensor::matmul_bias).
    pub fn matmul_bias_columns(
        &self,
        weight: &Tensor,
        bias: &Tensor,
        start: usize,
        len: usize,
    ) -> Result<Tensor> {
        const OP: &str = "matmul_bias_columns";
        self.check_linear(OP, weight, bias)?;
        let (xs, ws) = (self.shape(), weight.shape());
        if start + len > ws[1] {
            return Err(Error::shape(
                OP,
                format!(
                    "columns {start}..{} outside a weight of {ws:?}",
                    start + len
                ),
            ));
        }
        if super::records(&[self, weight, bias]) {
            return self.matmul_bias(&weight.narrow(1, start, len)?, &bias.narrow(0, start, len)?);
        }
        let spec = MatmulSpec {
            batch: 1,
            m: xs[0],
            n: len,
            k: xs[1],
            lhs_batch_stride: 0,
            rhs_batch_stride: 0,
            lhs_transposed: false,
            rhs_transposed: false,
        };
        let storage = self.storage().matmul_bias_columns(
            weight.storage(),
            bias.storage(),
            &spec,
            (start, ws[1]),
        )?;
        // Nothing to record (`records` said so above).
        Ok(Tensor::from_storage(
            storage,
            vec![spec.m, spec.n],
            self.device().clone(),
            None,
        ))
    }
}
