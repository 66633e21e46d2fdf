//! Element-wise ops: unary maps, broadcast binary arithmetic, scalar forms.

use super::backprop::Op;
use super::shape::broadcast_layout;
use super::Tensor;
use crate::backend::ops::{BinaryOp, UnaryOp};
use crate::backend::Storage;
use crate::error::Result;

impl Tensor {
    pub(crate) fn unary_op(&self, op: UnaryOp) -> Result<Tensor> {
        let storage = self.storage().unary(op)?;
        Ok(Tensor::derived(
            storage,
            self.shape().to_vec(),
            self.device(),
            &[self],
            || Op::Unary(self.clone(), op),
        ))
    }

    pub(crate) fn binary_op(
        &self,
        rhs: &Tensor,
        op: BinaryOp,
        name: &'static str,
    ) -> Result<Tensor> {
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
    /// is the only holder of a host buffer (and records no graph), the sum is written
    /// into that buffer instead of a new one.
    pub(crate) fn accumulate(mut self, rhs: &Tensor) -> Result<Tensor> {
        if self.shape() == rhs.shape() && self.op().is_none() && !self.is_var() {
            if let Some(inner) = std::sync::Arc::get_mut(&mut self.0) {
                if let (Some(Storage::Cpu(acc)), Storage::Cpu(r)) =
                    (std::sync::Arc::get_mut(&mut inner.storage), rhs.storage())
                {
                    acc.add_assign(r);
                    return Ok(self);
                }
            }
        }
        self.add(rhs)
    }

    /// `self + rhs`, broadcast.
    pub fn add(&self, rhs: &Tensor) -> Result<Tensor> {
        self.binary_op(rhs, BinaryOp::Add, "add")
    }

    /// `self - rhs`, broadcast.
    pub fn sub(&self, rhs: &Tensor) -> Result<Tensor> {
        self.binary_op(rhs, BinaryOp::Sub, "sub")
    }

    /// `self * rhs`, broadcast.
    pub fn mul(&self, rhs: &Tensor) -> Result<Tensor> {
        self.binary_op(rhs, BinaryOp::Mul, "mul")
    }

    /// `self / rhs`, broadcast.
    pub fn div(&self, rhs: &Tensor) -> Result<Tensor> {
        self.binary_op(rhs, BinaryOp::Div, "div")
    }

    /// Element-wise maximum, broadcast (ties send the gradient to `self`).
    pub fn maximum(&self, rhs: &Tensor) -> Result<Tensor> {
        self.binary_op(rhs, BinaryOp::Maximum, "maximum")
    }

    /// Element-wise minimum, broadcast (ties send the gradient to `self`).
    pub fn minimum(&self, rhs: &Tensor) -> Result<Tensor> {
        self.binary_op(rhs, BinaryOp::Minimum, "minimum")
    }

    /// 1 where `self == rhs`, else 0 (no gradient).
    pub fn eq_mask(&self, rhs: &Tensor) -> Result<Tensor> {
        self.binary_op(rhs, BinaryOp::Eq, "eq_mask")
    }

    /// `self + c`.
    pub fn add_scalar(&self, c: f32) -> Result<Tensor> {
        self.unary_op(UnaryOp::AddScalar(c))
    }

    /// `self - c`.
    pub fn sub_scalar(&self, c: f32) -> Result<Tensor> {
        self.unary_op(UnaryOp::AddScalar(-c))
    }

    /// `self * c`.
    pub fn mul_scalar(&self, c: f32) -> Result<Tensor> {
        self.unary_op(UnaryOp::MulScalar(c))
    }

    /// `self / c`.
    pub fn div_scalar(&self, c: f32) -> Result<Tensor> {
        self.unary_op(UnaryOp::MulScalar(1.0 / c))
    }

    /// `-self`.
    pub fn neg(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Neg)
    }

    /// `e^self`.
    pub fn exp(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Exp)
    }

    /// Natural logarithm.
    pub fn log(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Log)
    }

    /// Square root.
    pub fn sqrt(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Sqrt)
    }

    /// Hyperbolic tangent.
    pub fn tanh(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Tanh)
    }

    /// Logistic sigmoid.
    pub fn sigmoid(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Sigmoid)
    }

    /// `max(self, 0)`.
    pub fn relu(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Relu)
    }

    /// GELU, tanh approximation.
    pub fn gelu(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Gelu)
    }

    /// `self^p`.
    pub fn powf(&self, p: f32) -> Result<Tensor> {
        self.unary_op(UnaryOp::Powf(p))
    }

    /// `self * self`.
    pub fn square(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Square)
    }

    /// `1 / self`.
    pub fn recip(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Recip)
    }

    /// `|self|`.
    pub fn abs(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Abs)
    }

    /// Sign: -1, 0 or 1 (no gradient).
    pub fn sign(&self) -> Result<Tensor> {
        self.unary_op(UnaryOp::Sign)
    }
}
