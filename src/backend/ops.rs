//! The primitive op set every backend implements, and the layouts that describe them.
//!
//! Tensors are always contiguous row-major in storage (transpose, narrow and broadcast
//! materialise through [`StridedLayout`] copies), so kernels see plain dense arrays plus
//! the small descriptors below. Composite ops (mse, layer-norm backward, KL, ...) are built
//! from these in the tensor layer. The element-wise ops and their lookups are generated
//! from the op table (`op_table.rs`).

use std::ops::Range;

/// Where an op's backward rule holds, for the finite-difference tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Derivative {
    /// Everywhere in the op's domain.
    Smooth,
    /// Everywhere except at this input (a kink or a jump), where the rule takes one side.
    Except(f32),
    /// Everywhere except where the two operands are equal (a binary op's ties).
    ExceptTies,
    /// Nowhere: the op has no backward rule, and backward through it is an error (ops
    /// that only appear inside backward passes, which record no graph).
    Unavailable,
}

/// A computation run with one unary op's scalar definition as a concrete closure.
///
/// [`UnaryOp::with_fn`] matches the op once and hands its definition to `run`, so the
/// computation is compiled once per op with the arithmetic inlined: the CPU loops
/// vectorise each op instead of matching the op per element.
pub trait WithUnaryFn {
    /// What the computation returns.
    type Output;
    /// Runs the computation with `f`, the op's definition.
    fn run<F: Fn(f32) -> f32 + Copy + Send + Sync>(self, f: F) -> Self::Output;
}

/// [`WithUnaryFn`] for binary ops.
pub trait WithBinaryFn {
    /// What the computation returns.
    type Output;
    /// Runs the computation with `f`, the op's definition.
    fn run<F: Fn(f32, f32) -> f32 + Copy + Send + Sync>(self, f: F) -> Self::Output;
}

/// The value of a parameterised op's parameter, or 0.
macro_rules! param_or_zero {
    () => {
        0.0
    };
    ($p:ident) => {
        $p
    };
}

/// Generates [`UnaryOp`] and its table lookups from `op_table::unary_op_table`.
macro_rules! declare_unary_ops {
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
        /// Element-wise ops of one operand, declared in the op table (`backend/op_table.rs`).
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub enum UnaryOp {
            $( $(#[doc = $doc])* $op $(($pty))?, )*
        }

        /// Op codes: table positions, the case labels of the generated WGSL switch.
        #[derive(Clone, Copy)]
        enum UnaryCode {
            $( $op, )*
        }

        impl UnaryOp {
            /// Every op once, in op-code order (parameters at their table values): the
            /// list every op test walks.
            pub const ALL: &'static [UnaryOp] = &[$( UnaryOp::$op $(($example))? ),*];

            /// The op's name: its tensor method and WGSL function suffix.
            pub fn name(self) -> &'static str {
                match self {
                    $( UnaryOp::$op { .. } => stringify!($name), )*
                }
            }

            /// The op's code in the WGSL switch.
            pub fn code(self) -> u32 {
                match self {
                    $( UnaryOp::$op { .. } => UnaryCode::$op as u32, )*
                }
            }

            /// The op's parameter (0 without one), the WGSL function's `c`.
            pub fn param(self) -> f32 {
                match self {
                    $( UnaryOp::$op $(($p))? => param_or_zero!($($p)?), )*
                }
            }

            /// The body of the op's WGSL function `unary_<name>(x, c)`.
            pub fn wgsl(self) -> &'static str {
                match self {
                    $( UnaryOp::$op { .. } => $wgsl, )*
                }
            }

            /// Where the op's backward rule holds.
            pub fn derivative(self) -> Derivative {
                match self {
                    $( UnaryOp::$op { .. } => Derivative::$deriv $(($at))?, )*
                }
            }

            /// Inputs where the op is finite and well conditioned (the tests sample it).
            pub fn domain(self) -> Range<f32> {
                match self {
                    $( UnaryOp::$op { .. } => $domain, )*
                }
            }

            /// (abs, rel) that the WGSL kernel may differ from the CPU by.
            pub fn gpu_tolerance(self) -> (f32, f32) {
                match self {
                    $( UnaryOp::$op { .. } => $tol, )*
                }
            }

            /// Runs `work` with the op's scalar definition (see [`WithUnaryFn`]).
            #[inline]
            pub fn with_fn<W: WithUnaryFn>(self, work: W) -> W::Output {
                match self {
                    // Always inlined: left to the heuristics, a large definition (tanh's
                    // polynomial) can stay a call per element, which does not vectorise;
                    // whether it did changed with unrelated table entries.
                    $( UnaryOp::$op $(($p))? => work.run(
                        #[inline(always)]
                        move |$x: f32| -> f32 { $scalar },
                    ), )*
                }
            }
        }
    };
}

/// Generates [`BinaryOp`] and its table lookups from `op_table::binary_op_table`.
macro_rules! declare_binary_ops {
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
        /// Element-wise ops of two operands (with broadcasting), declared in the op table
        /// (`backend/op_table.rs`).
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub enum BinaryOp {
            $( $(#[doc = $doc])* $op, )*
        }

        impl BinaryOp {
            /// Every op, in op-code order: the list every op test walks.
            pub const ALL: &'static [BinaryOp] = &[$( BinaryOp::$op ),*];

            /// The op's name: its tensor method and WGSL function suffix.
            pub fn name(self) -> &'static str {
                match self {
                    $( BinaryOp::$op => stringify!($name), )*
                }
            }

            /// The op's code in the WGSL switch.
            pub fn code(self) -> u32 {
                self as u32
            }

            /// The body of the op's WGSL function `binary_<name>(a, b)`.
            pub fn wgsl(self) -> &'static str {
                match self {
                    $( BinaryOp::$op => $wgsl, )*
                }
            }

            /// Where the op's backward rule holds.
            pub fn derivative(self) -> Derivative {
                match self {
                    $( BinaryOp::$op => Derivative::$deriv, )*
                }
            }

            /// Inputs (of `a`, of `b`) where the op is finite and well conditioned.
            pub fn domain(self) -> (Range<f32>, Range<f32>) {
                match self {
                    $( BinaryOp::$op => $domain, )*
                }
            }

            /// (abs, rel) that the WGSL kernel may differ from the CPU by.
            pub fn gpu_tolerance(self) -> (f32, f32) {
                match self {
                    $( BinaryOp::$op => $tol, )*
                }
            }

            /// Runs `work` with the op's scalar definition (see [`WithBinaryFn`]).
            #[inline]
            pub fn with_fn<W: WithBinaryFn>(self, work: W) -> W::Output {
                match self {
                    // Always inlined, as for unary ops.
                    $( BinaryOp::$op => work.run(
                        #[inline(always)]
                        move |$a: f32, $b: f32| -> f32 { $scalar },
                    ), )*
                }
            }
        }
    };
}

super::op_table::unary_op_table!(declare_unary_ops);
super::op_table::binary_op_table!(declare_binary_ops);

/// [`WithUnaryFn`] that evaluates the definition at one point.
struct At(f32);

impl WithUnaryFn for At {
    type Output = f32;
    fn run<F: Fn(f32) -> f32 + Copy + Send + Sync>(self, f: F) -> f32 {
        f(self.0)
    }
}

/// [`WithBinaryFn`] that evaluates the definition at one point.
struct At2(f32, f32);

impl WithBinaryFn for At2 {
    type Output = f32;
    fn run<F: Fn(f32, f32) -> f32 + Copy + Send + Sync>(self, f: F) -> f32 {
        f(self.0, self.1)
    }
}

impl UnaryOp {
    /// The op's scalar definition at `x` (what every CPU path computes per element).
    pub fn eval(self, x: f32) -> f32 {
        self.with_fn(At(x))
    }
}

impl BinaryOp {
    /// The op's scalar definition at `(a, b)`.
    pub fn eval(self, a: f32, b: f32) -> f32 {
        self.with_fn(At2(a, b))
    }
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

impl ReduceOp {
    /// Every reduction, in code order.
    pub const ALL: [ReduceOp; 3] = [ReduceOp::Sum, ReduceOp::Max, ReduceOp::Min];

    /// The code the reduce shader switches on: the position in [`ReduceOp::ALL`].
    pub fn code(self) -> u32 {
        self as u32
    }

    /// The op's name.
    pub fn name(self) -> &'static str {
        match self {
            ReduceOp::Sum => "sum",
            ReduceOp::Max => "max",
            ReduceOp::Min => "min",
        }
    }

    /// WGSL of the start value (an f32 expression).
    pub(crate) fn wgsl_init(self) -> &'static str {
        match self {
            ReduceOp::Sum => "0.0",
            // -inf and +inf by their bits (WGSL has no infinite literals).
            ReduceOp::Max => "bitcast<f32>(0xff800000u)",
            ReduceOp::Min => "bitcast<f32>(0x7f800000u)",
        }
    }

    /// WGSL of one fold step of `acc` with `x` (an f32 expression); max and min
    /// propagate NaN as the CPU does.
    pub(crate) fn wgsl_combine(self) -> &'static str {
        match self {
            ReduceOp::Sum => "acc + x",
            ReduceOp::Max => "select(acc, x, x > acc || is_nan(x))",
            ReduceOp::Min => "select(acc, x, x < acc || is_nan(x))",
        }
    }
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

/// A block of rows written into a buffer in place: row `r`, column `c` of the block is
/// `src[src_offset + r * src_stride + c]` and goes to `dst[dst_offset + r * dst_stride +
/// c]`, either replacing the value there or added onto it (`add`: a running sum). A KV-cache append, a column concatenation and an in-place gradient
/// sum are all one of these.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockCopy {
    /// Rows of the block.
    pub rows: usize,
    /// Values per row.
    pub cols: usize,
    /// Index of the block's first source value.
    pub src_offset: usize,
    /// Distance between source rows.
    pub src_stride: usize,
    /// Index of the block's first destination value.
    pub dst_offset: usize,
    /// Distance between destination rows.
    pub dst_stride: usize,
    /// Add onto the destination instead of replacing it.
    pub add: bool,
}

impl BlockCopy {
    /// `len` contiguous values from `src` to the start of `dst`, replacing or adding.
    pub fn whole(len: usize, add: bool) -> BlockCopy {
        BlockCopy {
            rows: 1,
            cols: len,
            src_offset: 0,
            src_stride: len,
            dst_offset: 0,
            dst_stride: len,
            add,
        }
    }

    /// Fails unless every row of the block lies inside buffers of `src_len` and `dst_len`
    /// values and no two destination rows overlap.
    pub fn check(&self, src_len: usize, dst_len: usize) -> crate::error::Result<()> {
        let end = |offset: usize, stride: usize| {
            if self.rows == 0 || self.cols == 0 {
                Some(0)
            } else {
                (self.rows - 1)
                    .checked_mul(stride)?
                    .checked_add(offset)?
                    .checked_add(self.cols)
            }
        };
        let fits = |end: Option<usize>, len: usize| end.is_some_and(|e| e <= len);
        if !fits(end(self.src_offset, self.src_stride), src_len)
            || !fits(end(self.dst_offset, self.dst_stride), dst_len)
            || (self.rows > 1 && self.dst_stride < self.cols)
        {
            return Err(crate::error::Error::invalid(
                "block copy",
                format!("{self:?} does not fit a source of {src_len} and a destination of {dst_len} values"),
            ));
        }
        Ok(())
    }
}

/// sqrt(2 / pi), the GELU tanh-form constant (Hendrycks & Gimpel 2016).
pub const GELU_SQRT_2_OVER_PI: f32 = 0.797_884_6;
/// The cubic coefficient of the GELU tanh form.
pub const GELU_CUBIC: f32 = 0.044_715;
