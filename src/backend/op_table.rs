//! The element-wise op table: one declaration per unary and binary op, the single source
//! of everything an op is.
//!
//! Each entry gives, in this order:
//!
//! - the doc comment (the op's [`UnaryOp`](super::ops::UnaryOp) variant and its tensor
//!   method both carry it), the variant, and after `=>` the op's name: its tensor method
//!   and the suffix of its WGSL function. A parameterised op names its parameter with
//!   the value its test instance uses: `Powf(p: f32 = 2.5)`;
//! - `scalar`: the definition on one f32. The CPU kernels evaluate exactly this, inlined
//!   into their loops (so it is written in vectorisable form: `fast_math` instead of
//!   libm calls where that matters), and every CPU layout path gives the same bits;
//! - `wgsl`: the body of the op's WGSL function `fn unary_<name>(x: f32, c: f32) -> f32`
//!   (`c` is the parameter, 0 without one) or `fn binary_<name>(a: f32, b: f32) -> f32`;
//!   it may call the helpers of `shaders/elementwise.wgsl`. The functions and the
//!   switches on the op codes are generated (`backend/gpu/op_wgsl.rs`), so every op has
//!   its case;
//! - `backward`: the gradient rule in tensor ops, expanded in `tensor/backprop.rs`. A
//!   unary rule sees the upstream gradient `g`, the input `x` and the output `y` and
//!   returns d loss / dx. A binary rule sees `g`, `a`, `b`, `y` and which operands
//!   need a gradient (`need.lhs(..)` and `need.rhs(..)` run their closure only then),
//!   and returns both gradients in the output's shape (the caller sums broadcast axes);
//! - `derivative`: where the rule holds ([`Derivative`](super::ops::Derivative)); the
//!   finite-difference tests keep their samples away from the exceptions;
//! - `domain`: inputs where the op is finite and well conditioned, which the tests
//!   sample (one range, or one per operand);
//! - `gpu_tolerance`: (abs, rel) that the WGSL result may differ from the CPU's by.
//!
//! Paths in the expressions are absolute (`$crate::...`): they expand in other modules.

/// Calls `$callback!` with the declaration of every unary op, in op-code order.
macro_rules! unary_op_table {
    ($callback:ident) => {
        $callback! {
            /// `-x`.
            Neg => neg {
                scalar: |x| -x,
                wgsl: "return -x;",
                backward: |g, _x, _y| g.neg(),
                derivative: Smooth,
                domain: -2.0..2.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// `e^x`.
            Exp => exp {
                scalar: |x| $crate::backend::cpu::fast_math::exp(x),
                wgsl: "return exp(x);",
                backward: |g, _x, y| g.mul(y),
                derivative: Smooth,
                domain: -2.0..2.0,
                gpu_tolerance: (1e-6, 2e-5),
            }
            /// Natural logarithm (NaN below 0, -inf at 0).
            Log => log {
                scalar: |x| x.ln(),
                // WGSL's log is undefined outside (0, inf): f32::ln's edges spelled out.
                wgsl: "
                    if (x < 0.0) { return nan_f32(); }
                    if (x == 0.0) { return -inf_f32(); }
                    return log(x);",
                backward: |g, x, _y| g.div(x),
                derivative: Smooth,
                domain: 0.5..3.0,
                gpu_tolerance: (1e-6, 2e-5),
            }
            /// Square root (NaN below 0).
            Sqrt => sqrt {
                scalar: |x| x.sqrt(),
                wgsl: "
                    if (x < 0.0) { return nan_f32(); }
                    return sqrt(x);",
                backward: |g, _x, y| g.div(y)?.mul_scalar(0.5),
                derivative: Smooth,
                domain: 0.5..3.0,
                // Vulkan allows 2.5 ulp for division and square roots.
                gpu_tolerance: (0.0, 1e-6),
            }
            /// Hyperbolic tangent.
            Tanh => tanh {
                scalar: |x| $crate::backend::cpu::fast_math::tanh(x),
                wgsl: "return tanh_safe(x);",
                backward: |g, _x, y| g.mul(&y.square()?.neg()?.add_scalar(1.0)?),
                derivative: Smooth,
                domain: -2.0..2.0,
                // The shader's tanh is good to a few 1e-7 absolute.
                gpu_tolerance: (5e-6, 2e-5),
            }
            /// The logistic sigmoid `1 / (1 + e^-x)`.
            Sigmoid => sigmoid {
                scalar: |x| $crate::backend::cpu::fast_math::sigmoid(x),
                // Branched so that exp never overflows: both halves are exact rewrites.
                wgsl: "
                    if (x >= 0.0) { return 1.0 / (1.0 + exp(-x)); }
                    let e = exp(x);
                    return e / (1.0 + e);",
                backward: |g, _x, y| g.mul(&y.mul(&y.neg()?.add_scalar(1.0)?)?),
                derivative: Smooth,
                domain: -4.0..4.0,
                gpu_tolerance: (1e-6, 2e-5),
            }
            /// `max(x, 0)`.
            Relu => relu {
                scalar: |x| x.max(0.0),
                wgsl: "return select(0.0, x, x > 0.0);",
                backward: |g, x, _y| g.mul(&x.step()?),
                derivative: Except(0.0),
                domain: -2.0..2.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// GELU, tanh form: `0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3)))`.
            Gelu => gelu {
                scalar: |x| $crate::backend::cpu::fast_math::gelu(x),
                wgsl: "
                    let inner = GELU_A * (x + GELU_B * x * x * x);
                    return 0.5 * x * (1.0 + tanh_safe(inner));",
                backward: |g, x, _y| g.gelu_backward(x),
                derivative: Smooth,
                domain: -3.0..3.0,
                gpu_tolerance: (5e-6, 2e-5),
            }
            /// `d GELU(x) / dx` of the tanh form (no gradient of its own: it only appears
            /// inside backward passes, which record no graph).
            GeluGrad => gelu_grad {
                scalar: |x| $crate::backend::cpu::fast_math::gelu_grad(x),
                wgsl: "
                    let inner = GELU_A * (x + GELU_B * x * x * x);
                    let t = tanh_safe(inner);
                    let d_inner = GELU_A * (1.0 + 3.0 * GELU_B * x * x);
                    return 0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * d_inner;",
                backward: |_g, _x, _y| Err($crate::error::Error::invalid(
                    "backward",
                    "gelu_grad has no second derivative rule",
                )),
                derivative: Unavailable,
                domain: -3.0..3.0,
                // GELU's derivative multiplies tanh's error by up to |x| (1 + 0.13 x^2)
                // where its two terms cancel.
                gpu_tolerance: (5e-6, 2e-5),
            }
            /// 1 where `x > 0`, else 0 (relu's derivative; zero gradient).
            Step => step {
                scalar: |x| if x > 0.0 { 1.0 } else { 0.0 },
                wgsl: "return select(0.0, 1.0, x > 0.0);",
                backward: |g, _x, _y| g.zeros_like(),
                derivative: Except(0.0),
                domain: -2.0..2.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// `1 / x`.
            Recip => recip {
                scalar: |x| 1.0 / x,
                wgsl: "return 1.0 / x;",
                backward: |g, _x, y| g.mul(&y.square()?)?.neg(),
                derivative: Smooth,
                domain: 0.5..2.0,
                gpu_tolerance: (0.0, 1e-6),
            }
            /// `x * x`.
            Square => square {
                scalar: |x| x * x,
                wgsl: "return x * x;",
                backward: |g, x, _y| g.mul(x)?.mul_scalar(2.0),
                derivative: Smooth,
                domain: -2.0..2.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// `|x|`.
            Abs => abs {
                scalar: |x| x.abs(),
                wgsl: "return abs(x);",
                backward: |g, x, _y| g.mul(&x.sign()?),
                derivative: Except(0.0),
                domain: -2.0..2.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// The sign: -1, 0 or 1 (0 for NaN; zero gradient).
            Sign => sign {
                scalar: |x| if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                },
                wgsl: "return select(select(0.0, -1.0, x < 0.0), 1.0, x > 0.0);",
                backward: |g, _x, _y| g.zeros_like(),
                derivative: Except(0.0),
                domain: -2.0..2.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// `x^p`, with `f32::powf`'s rules for negative bases, zeros and infinities.
            Powf(p: f32 = 2.5) => powf {
                scalar: |x| x.powf(p),
                // The shader's powf handles what WGSL's pow leaves undefined.
                wgsl: "return powf(x, c);",
                backward: |g, x, _y| g.mul(&x.powf(p - 1.0)?)?.mul_scalar(p),
                derivative: Smooth,
                domain: 0.5..2.0,
                gpu_tolerance: (1e-6, 2e-5),
            }
            /// `x + c`.
            AddScalar(c: f32 = 1.75) => add_scalar {
                scalar: |x| x + c,
                wgsl: "return x + c;",
                backward: |g, _x, _y| Ok(g.clone()),
                derivative: Smooth,
                domain: -1.0..1.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// `x * c`.
            MulScalar(c: f32 = -0.5) => mul_scalar {
                scalar: |x| x * c,
                wgsl: "return x * c;",
                backward: |g, _x, _y| g.mul_scalar(c),
                derivative: Smooth,
                domain: -1.0..1.0,
                gpu_tolerance: (0.0, 0.0),
            }
            /// Softplus `ln(1 + e^x)`, a smooth relu (derivative: the sigmoid).
            Softplus => softplus {
                // max(x, 0) + ln(1 + e^-|x|): e^-|x| <= 1 never overflows, and ln_1p keeps
                // the digits of a small e^-|x| (x far below 0).
                scalar: |x| x.max(0.0) + (-x.abs()).exp().ln_1p(),
                // WGSL has no log1p: Goldberg's form, log(u) e / (u - 1) with u = 1 + e,
                // is log1p(e) to a few ulps, and e itself where 1 + e rounds to 1.
                wgsl: "
                    let e = exp(-abs(x));
                    let u = 1.0 + e;
                    var l = e;
                    if (u != 1.0) { l = log(u) * e / (u - 1.0); }
                    return max(x, 0.0) + l;",
                backward: |g, x, _y| g.mul(&x.sigmoid()?),
                derivative: Smooth,
                domain: -4.0..4.0,
                gpu_tolerance: (1e-6, 2e-5),
            }
        }
    };
}
pub(crate) use unary_op_table;

/// Calls `$callback!` with the declaration of every binary op, in op-code order.
macro_rules! binary_op_table {
    ($callback:ident) => {
        $callback! {
            /// `a + b`.
            Add => add {
                scalar: |a, b| a + b,
                wgsl: "return a + b;",
                backward: |g, _a, _b, _y, need| Ok((
                    need.lhs(|| Ok(g.clone()))?,
                    need.rhs(|| Ok(g.clone()))?,
                )),
                derivative: Smooth,
                domain: (-1.0..1.0, 0.5..2.0),
                gpu_tolerance: (0.0, 0.0),
            }
            /// `a - b`.
            Sub => sub {
                scalar: |a, b| a - b,
                wgsl: "return a - b;",
                backward: |g, _a, _b, _y, need| Ok((
                    need.lhs(|| Ok(g.clone()))?,
                    need.rhs(|| g.neg())?,
                )),
                derivative: Smooth,
                domain: (-1.0..1.0, 0.5..2.0),
                gpu_tolerance: (0.0, 0.0),
            }
            /// `a * b`.
            Mul => mul {
                scalar: |a, b| a * b,
                wgsl: "return a * b;",
                backward: |g, a, b, _y, need| Ok((
                    need.lhs(|| g.mul(b))?,
                    need.rhs(|| g.mul(a))?,
                )),
                derivative: Smooth,
                domain: (-1.0..1.0, 0.5..2.0),
                gpu_tolerance: (0.0, 0.0),
            }
            /// `a / b`.
            Div => div {
                scalar: |a, b| a / b,
                wgsl: "return a / b;",
                backward: |g, _a, b, y, need| {
                    // d/da = 1 / b and d/db = -a / b^2 = -(g / b) y: one division for both.
                    let g_over_b = g.div(b)?;
                    let db = need.rhs(|| g_over_b.mul(y)?.neg())?;
                    Ok((need.lhs(|| Ok(g_over_b))?, db))
                },
                derivative: Smooth,
                domain: (-1.0..1.0, 0.5..2.0),
                gpu_tolerance: (0.0, 1e-6),
            }
            /// `max(a, b)`; a NaN operand yields the other (as `f32::max`); ties send the
            /// gradient to `a`.
            Maximum => maximum {
                scalar: |a, b| a.max(b),
                wgsl: "
                    if (is_nan(a)) { return b; }
                    if (is_nan(b)) { return a; }
                    return max(a, b);",
                backward: |g, a, _b, y, need| {
                    // Ties go to a: mask_a = (y == a), mask_b = 1 - mask_a.
                    let mask_a = y.eq_mask(a)?;
                    Ok((
                        need.lhs(|| g.mul(&mask_a))?,
                        need.rhs(|| g.mul(&mask_a.neg()?.add_scalar(1.0)?))?,
                    ))
                },
                derivative: ExceptTies,
                domain: (-2.0..2.0, -2.0..2.0),
                gpu_tolerance: (0.0, 0.0),
            }
            /// `min(a, b)`; a NaN operand yields the other (as `f32::min`); ties send the
            /// gradient to `a`.
            Minimum => minimum {
                scalar: |a, b| a.min(b),
                wgsl: "
                    if (is_nan(a)) { return b; }
                    if (is_nan(b)) { return a; }
                    return min(a, b);",
                backward: |g, a, _b, y, need| {
                    let mask_a = y.eq_mask(a)?;
                    Ok((
                        need.lhs(|| g.mul(&mask_a))?,
                        need.rhs(|| g.mul(&mask_a.neg()?.add_scalar(1.0)?))?,
                    ))
                },
                derivative: ExceptTies,
                domain: (-2.0..2.0, -2.0..2.0),
                gpu_tolerance: (0.0, 0.0),
            }
            /// 1 where `a == b`, else 0 (the masks of max and min backward; zero gradient).
            Eq => eq_mask {
                scalar: |a, b| if a == b { 1.0 } else { 0.0 },
                wgsl: "return select(0.0, 1.0, a == b);",
                // g * 0 rather than zeros: a NaN upstream stays visible.
                backward: |g, _a, _b, _y, need| Ok((
                    need.lhs(|| g.mul_scalar(0.0))?,
                    need.rhs(|| g.mul_scalar(0.0))?,
                )),
                derivative: ExceptTies,
                domain: (-2.0..2.0, -2.0..2.0),
                gpu_tolerance: (0.0, 0.0),
            }
            /// `a * gelu'(b)`: GELU's backward, upstream gradient `a` at pre-activation
            /// `b`, in one pass instead of a gelu_grad pass and a multiply.
            GeluBackward => gelu_backward {
                scalar: |a, b| a * $crate::backend::cpu::fast_math::gelu_grad(b),
                wgsl: "return a * unary_gelu_grad(b, 0.0);",
                // Recorded only by GELU's own backward, which runs without a graph; a
                // second derivative through it would need gelu''.
                backward: |_g, _a, _b, _y, _need| Err($crate::error::Error::invalid(
                    "backward",
                    "GELU has no second derivative",
                )),
                derivative: Unavailable,
                domain: (-1.0..1.0, -3.0..3.0),
                // The shader's tanh against the CPU's vectorised form, as for gelu.
                gpu_tolerance: (1.5e-5, 2e-5),
            }
        }
    };
}
pub(crate) use binary_op_table;

#[cfg(test)]
mod tests {
    //! Each definition against the op's mathematics in f64, written independently of the
    //! table. The matches are exhaustive, so a new op does not compile here until its
    //! reference is given.

    use crate::backend::ops::{BinaryOp, UnaryOp, GELU_CUBIC, GELU_SQRT_2_OVER_PI};

    fn unary_reference(op: UnaryOp, x: f64) -> f64 {
        let (a, b) = (GELU_SQRT_2_OVER_PI as f64, GELU_CUBIC as f64);
        let step = |x: f64| if x > 0.0 { 1.0 } else { 0.0 };
        match op {
            UnaryOp::Neg => -x,
            UnaryOp::Exp => x.exp(),
            UnaryOp::Log => x.ln(),
            UnaryOp::Sqrt => x.sqrt(),
            UnaryOp::Tanh => x.tanh(),
            UnaryOp::Sigmoid => 1.0 / (1.0 + (-x).exp()),
            UnaryOp::Relu => x.max(0.0),
            UnaryOp::Gelu => 0.5 * x * (1.0 + (a * (x + b * x * x * x)).tanh()),
            UnaryOp::GeluGrad => {
                let t = (a * (x + b * x * x * x)).tanh();
                0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * a * (1.0 + 3.0 * b * x * x)
            }
            UnaryOp::Step => step(x),
            UnaryOp::Recip => 1.0 / x,
            UnaryOp::Square => x * x,
            UnaryOp::Abs => x.abs(),
            UnaryOp::Sign => step(x) - step(-x),
            UnaryOp::Powf(p) => x.powf(p as f64),
            UnaryOp::AddScalar(c) => x + c as f64,
            UnaryOp::MulScalar(c) => x * c as f64,
            UnaryOp::Softplus => x.exp().ln_1p(),
        }
    }

    fn binary_reference(op: BinaryOp, x: f64, y: f64) -> f64 {
        match op {
            BinaryOp::Add => x + y,
            BinaryOp::Sub => x - y,
            BinaryOp::Mul => x * y,
            BinaryOp::Div => x / y,
            BinaryOp::Maximum => x.max(y),
            BinaryOp::Minimum => x.min(y),
            BinaryOp::Eq => (x == y) as u8 as f64,
            BinaryOp::GeluBackward => x * unary_reference(UnaryOp::GeluGrad, y),
        }
    }

    /// Within a few f32 ulps of the reference, relative to max(1, |reference|) (GELU
    /// and its derivative cross zero, where a relative measure means nothing), or NaN
    /// where the reference is (0 / 0 on a tie).
    fn close(got: f32, want: f64) -> bool {
        if want.is_nan() {
            return got.is_nan();
        }
        (got as f64 - want).abs() <= 2e-6 * want.abs().max(1.0)
    }

    /// 201 points spanning `domain`, its ends included.
    fn grid(domain: std::ops::Range<f32>) -> Vec<f32> {
        (0..=200)
            .map(|i| domain.start + (domain.end - domain.start) * i as f32 / 200.0)
            .collect()
    }

    #[test]
    fn definitions_match_f64_references_over_their_domains() {
        for &op in UnaryOp::ALL {
            // Twice the declared domain where the op is defined everywhere.
            let d = op.domain();
            let wide = if d.start < 0.0 {
                2.0 * d.start..2.0 * d.end
            } else {
                d
            };
            for x in grid(wide) {
                let (got, want) = (op.eval(x), unary_reference(op, x as f64));
                assert!(close(got, want), "{op:?}({x}) = {got}, f64 {want}");
            }
        }
        for &op in BinaryOp::ALL {
            let (xs, ys) = (grid(op.domain().0), grid(op.domain().1));
            // Across both domains, and on ties.
            let pairs = xs.iter().zip(ys.iter().rev()).chain(xs.iter().zip(&xs));
            for (&x, &y) in pairs {
                let (got, want) = (op.eval(x, y), binary_reference(op, x as f64, y as f64));
                assert!(close(got, want), "{op:?}({x}, {y}) = {got}, f64 {want}");
            }
        }
    }
}
