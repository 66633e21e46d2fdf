//! The primitive op set every backend implements, and the layouts that describe them.
//!
//! Tensors are always contiguous row-major in storage (transpose, narrow and broadcast
//! materialise through [`StridedLayout`] copies), so kernels see plain dense arrays plus
//! the small descriptors below. Composite ops (mse, layer-norm backward, KL, ...) are built
//! from these in the tensor layer.

/// Element-wise ops of one operand.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnaryOp {
    /// -x
    Neg,
    /// e^x
    Exp,
    /// ln x
    Log,
    /// sqrt x
    Sqrt,
    /// tanh x
    Tanh,
    /// 1 / (1 + e^-x)
    Sigmoid,
    /// max(x, 0)
    Relu,
    /// GELU, tanh form: 0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3)))
    Gelu,
    /// d GELU(x) / dx of the tanh form (for backward)
    GeluGrad,
    /// 1 if x > 0 else 0 (derivative of relu)
    Step,
    /// 1 / x
    Recip,
    /// x * x
    Square,
    /// |x|
    Abs,
    /// sign(x): -1, 0 or 1
    Sign,
    /// x^p
    Powf(f32),
    /// x + c
    AddScalar(f32),
    /// x * c
    MulScalar(f32),
}

/// Element-wise ops of two operands (with broadcasting).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinaryOp {
    /// a + b
    Add,
    /// a - b
    Sub,
    /// a * b
    Mul,
    /// a / b
    Div,
    /// max(a, b)
    Maximum,
    /// min(a, b)
    Minimum,
    /// 1 if a == b else 0 (masks for max backward)
    Eq,
    /// a * gelu'(b): GELU's backward, upstream gradient `a` at pre-activation `b`, in one
    /// pass instead of a GeluGrad pass and a multiply
    GeluBackward,
}

/// Reductions over one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    /// Sum of the elements.
    Sum,
    /// Largest element.
    Max,
    /// Smallest element.
    Min,
}

/// Element strides of both operands of a broadcast binary op, in the output's shape.
///
/// A stride of 0 repeats that operand along the axis. Both stride vectors have the
/// output's rank.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BroadcastLayout {
    /// Shape of the result.
    pub out_shape: Vec<usize>,
    /// Strides (elements) of the left operand along each output axis.
    pub lhs_strides: Vec<usize>,
    /// Strides (elements) of the right operand along each output axis.
    pub rhs_strides: Vec<usize>,
}

impl BroadcastLayout {
    /// Number of output elements.
    pub fn len(&self) -> usize {
        self.out_shape.iter().product()
    }

    /// Whether the output is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A strided view of a contiguous buffer, gathered into a new contiguous buffer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StridedLayout {
    /// Shape of the result.
    pub shape: Vec<usize>,
    /// Source strides (elements) per result axis; 0 broadcasts.
    pub strides: Vec<usize>,
    /// Source offset (elements) of the first result element.
    pub offset: usize,
}

/// A reduction of the middle axis of a contiguous `[outer, len, inner]` array to `[outer, inner]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReduceDims {
    /// Product of the axes before the reduced one.
    pub outer: usize,
    /// Length of the reduced axis.
    pub len: usize,
    /// Product of the axes after the reduced one.
    pub inner: usize,
}

/// A batched matrix product `out[b] = op(lhs[b]) @ op(rhs[b])`, out `[batch, m, n]` contiguous.
///
/// Without transposition lhs is `[m, k]` and rhs `[k, n]` per batch; with it they are
/// stored as `[k, m]` and `[n, k]`. A batch stride of 0 reuses one matrix for every batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MatmulSpec {
    /// Number of products.
    pub batch: usize,
    /// Rows of the result.
    pub m: usize,
    /// Columns of the result.
    pub n: usize,
    /// Contraction length.
    pub k: usize,
    /// Elements between consecutive lhs matrices (0 = broadcast).
    pub lhs_batch_stride: usize,
    /// Elements between consecutive rhs matrices (0 = broadcast).
    pub rhs_batch_stride: usize,
    /// lhs is stored `[k, m]` and used transposed.
    pub lhs_transposed: bool,
    /// rhs is stored `[n, k]` and used transposed.
    pub rhs_transposed: bool,
}

impl MatmulSpec {
    /// Floating-point operations of the product (2 m n k per batch).
    pub fn flops(&self) -> f64 {
        2.0 * self.batch as f64 * self.m as f64 * self.n as f64 * self.k as f64
    }
}

/// Scalar reference of a unary op: the definition every backend must match.
#[inline]
pub fn unary_scalar(op: UnaryOp, x: f32) -> f32 {
    match op {
        UnaryOp::Neg => -x,
        UnaryOp::Exp => x.exp(),
        UnaryOp::Log => x.ln(),
        UnaryOp::Sqrt => x.sqrt(),
        UnaryOp::Tanh => x.tanh(),
        UnaryOp::Sigmoid => sigmoid(x),
        UnaryOp::Relu => x.max(0.0),
        UnaryOp::Gelu => gelu(x),
        UnaryOp::GeluGrad => gelu_grad(x),
        UnaryOp::Step => {
            if x > 0.0 {
                1.0
            } else {
                0.0
            }
        }
        UnaryOp::Recip => 1.0 / x,
        UnaryOp::Square => x * x,
        UnaryOp::Abs => x.abs(),
        UnaryOp::Sign => {
            if x > 0.0 {
                1.0
            } else if x < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
        UnaryOp::Powf(p) => x.powf(p),
        UnaryOp::AddScalar(c) => x + c,
        UnaryOp::MulScalar(c) => x * c,
    }
}

/// Scalar reference of a binary op.
#[inline]
pub fn binary_scalar(op: BinaryOp, a: f32, b: f32) -> f32 {
    match op {
        BinaryOp::Add => a + b,
        BinaryOp::Sub => a - b,
        BinaryOp::Mul => a * b,
        BinaryOp::Div => a / b,
        BinaryOp::Maximum => a.max(b),
        BinaryOp::Minimum => a.min(b),
        BinaryOp::GeluBackward => a * gelu_grad(b),
        BinaryOp::Eq => {
            if a == b {
                1.0
            } else {
                0.0
            }
        }
    }
}

/// sqrt(2 / pi), the GELU tanh-form constant (Hendrycks & Gimpel 2016).
pub const GELU_SQRT_2_OVER_PI: f32 = 0.797_884_6;
/// The cubic coefficient of the GELU tanh form.
pub const GELU_CUBIC: f32 = 0.044_715;

#[inline]
fn sigmoid(x: f32) -> f32 {
    // Branch so that exp never overflows: both halves are exact rewrites.
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

#[inline]
fn gelu(x: f32) -> f32 {
    let inner = GELU_SQRT_2_OVER_PI * (x + GELU_CUBIC * x * x * x);
    0.5 * x * (1.0 + inner.tanh())
}

#[inline]
fn gelu_grad(x: f32) -> f32 {
    let inner = GELU_SQRT_2_OVER_PI * (x + GELU_CUBIC * x * x * x);
    let t = inner.tanh();
    let d_inner = GELU_SQRT_2_OVER_PI * (1.0 + 3.0 * GELU_CUBIC * x * x);
    0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * d_inner
}
