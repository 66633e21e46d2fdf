//! Element-wise ops: unary maps, broadcast binary arithmetic, scalar forms.
//!
//! One method per op of the op table (`backend/op_table.rs`), generated with the op's
//! doc comment, plus the scalar conveniences written by hand.

use super::backprop::Op;
use super::shape::broadcast_layout;
use super::Tensor;
use crate::backend::{BinaryOp, UnaryOp};
use crate::error::Result;

/// A tensor method per unary op of the table.
macro_rules! unary_methods {
    ($(
        $(#[doc = $doc:literal])*
        $op:ident $(($p:ident: $pty:ty = $example:literal))? => $name:ident {
            scalar: |$x:ident| $scalar:expr,
            wgsl: $wgsl:literal,
            backward: |$g:ident, $bx:ident, $by:ident| $backward:expr,
            derivative: $deriv:ident $(($at:literal))?,
            domain: $domain:expr,
            gpu_tolerance: $tol:expr,
        }
    )*) => {
        impl Tensor {
            $(
                $(#[doc = $doc])*
                pub fn $name(&self $(, $p: $pty)?) -> Result<Tensor> {
                    self.unary(UnaryOp::$op $(($p))?)
                }
            )*
        }
    };
}

/// A tensor method per binary op of the table.
macro_rules! binary_methods {
    ($(
        $(#[doc = $doc:literal])*
        $op:ident => $name:ident {
            scalar: |$a:ident, $b:ident| $scalar:expr,
            wgsl: $wgsl:literal,
            backward: |$g:ident, $ba:ident, $bb:ident, $by:ident, $need:ident| $backward:expr,
            derivative: $deriv:ident,
            domain: $domain:expr,
            gpu_tolerance: $tol:expr,
        }
    )*) => {
        impl Tensor {
            $(
                $(#[doc = $doc])*
                ///
                /// Element-wise with broadcasting: `self` is `a`, `rhs` is `b`.
                pub fn $name(&self, rhs: &Tensor) -> Result<Tensor> {
                    self.binary(rhs, BinaryOp::$op)
                }
            )*
        }
    };
}

crate::backend::op_table::unary_op_table!(unary_methods);
crate::backend::op_table::binary_op_table!(binary_methods);

impl Tensor {
    /// `op` applied to every element (the named methods call this).
    pub fn unary(&self, op: UnaryOp) -> Result<Tensor> {
        let storage = self.storage().unary(op)?;
        Ok(Tensor::derived(
            storage,
            self.shape().to_vec(),
            self.device(),
            &[self],
            || Op::Unary(self.clone(), op),
        ))
    }

    /// `op` applied to `self` and `rhs` broadcast together (the named methods call this).
    pub fn binary(&self, rhs: &Tensor, op: BinaryOp) -> Result<Tensor> {
        let name = op.name();
        self.same_device(name, rhs)?;
        let layout = broadcast_layout(name, self.shape(), rhs.shape())?;
        let storage = self.storage().binary(rhs.storage(), op, &layout)?;
        Ok(Tensor::derived(
            storage,
            layout.out_shape,
            self.device(),
            &[self, rhs],
            || Op::Binary(self.clone(), rhs.clone(), op),
        ))
    }

    /// `self + rhs` for a running gradient sum: when `rhs` has the same shape and `self`
    /// is the only holder of its buffer (and records no graph), the sum is written into
    /// that buffer instead of a new one.
    pub(crate) fn accumulate(mut self, rhs: &Tensor) -> Result<Tensor> {
        if self.shape() == rhs.shape() && self.device().same(rhs.device()) {
            if let Some(acc) = self.storage_mut() {
                acc.add_assign(rhs.storage())?;
                return Ok(self);
            }
        }
        self.add(rhs)
    }

    /// `self - c`.
    pub fn sub_scalar(&self, c: f32) -> Result<Tensor> {
        self.add_scalar(-c)
    }

    /// `self / c`.
    pub fn div_scalar(&self, c: f32) -> Result<Tensor> {
        self.mul_scalar(1.0 / c)
    }
}
