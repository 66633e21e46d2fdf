//! Branch-free f32 exp, expm1, tanh, sigmoid and GELU that the compiler vectorises: the
//! op table's definitions of those ops (`backend/op_table.rs`) and the attention kernel's exp.
//!
//! The C library's `expf`/`tanhf` are scalar calls (a GELU over a hidden layer spent most
//! of its time in `__expm1f`). These are written with selects instead of branches and
//! bit operations instead of calls, so a loop over them compiles to SIMD code. Accuracy
//! against f64 references is tested below: exp within 2.5e-7 relative over its whole
//! normal range, the others within a few units in the last place.
//!
//! exp(x) = 2^n exp(r) with n = round(x / ln 2) and |r| <= ln 2 / 2 (Cody & Waite's
//! two-part ln 2 keeps r exact); exp(r) is its Taylor polynomial to degree 7, whose
//! truncation error (ln2/2)^8 / 8! < 6e-9 is well below f32 rounding.

/// log2(e).
const LOG2E: f32 = std::f32::consts::LOG2_E;
/// High part of ln 2 with 9 significant bits, so `n * LN2_HI` is exact for |n| < 2^15.
const LN2_HI: f32 = 0.693_359_4;
/// ln 2 - LN2_HI.
const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5 * 2^23: adding it rounds an f32 of magnitude < 2^22 to an integer.
const ROUND_MAGIC: f32 = 12_582_912.0;
/// ln(f32::MAX): above it exp overflows to infinity.
const EXP_HI: f32 = 88.722_83;
/// ln(f32::MIN_POSITIVE): below it the result would be subnormal and is flushed to 0.
const EXP_LO: f32 = -87.336_54;

/// 1 / k! for k = 2..=7, the Taylor coefficients of exp after 1 + r.
const INV_FACT: [f32; 6] = [
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
];

/// sum_{k>=2}^7 r^k / k!, by Horner's rule.
#[inline(always)]
fn exp_tail(r: f32) -> f32 {
    let mut p = INV_FACT[5];
    p = p * r + INV_FACT[4];
    p = p * r + INV_FACT[3];
    p = p * r + INV_FACT[2];
    p = p * r + INV_FACT[1];
    p = p * r + INV_FACT[0];
    p * r * r
}

/// e^x (NaN stays NaN, overflow gives +inf, results below `f32::MIN_POSITIVE` give 0).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // clamp keeps a NaN (f32::max/min would replace it).
    let xc = x.clamp(EXP_LO, EXP_HI);
    let t = xc * LOG2E + ROUND_MAGIC;
    let n_f = t - ROUND_MAGIC;
    // The integer n sits in the low mantissa bits of t; wrapping keeps NaN inputs harmless.
    let n = (t.to_bits() as i32).wrapping_sub(ROUND_MAGIC.to_bits() as i32);
    let r = (xc - n_f * LN2_HI) - n_f * LN2_LO;
    let p = 1.0 + r + exp_tail(r);
    // n reaches 128 only at the very top of the range: scale by 2^127 and double.
    let (n, extra) = if n > 127 { (127, 2.0) } else { (n, 1.0) };
    let scale = f32::from_bits((n.wrapping_add(127) as u32) << 23);
    let y = p * extra * scale;
    if x > EXP_HI {
        f32::INFINITY
    } else if x < EXP_LO {
        0.0
    } else {
        y
    }
}

/// e^x - 1, accurate also for small |x| (where exp(x) - 1 would cancel).
#[inline(always)]
pub fn expm1(x: f32) -> f32 {
    // |x| <= ln2/2: the series itself (1 + r + tail with r = x, n = 0), no cancellation.
    let small = x + exp_tail(x);
    let large = exp(x) - 1.0;
    if x.abs() < 0.5 * std::f32::consts::LN_2 {
        small
    } else {
        large
    }
}

/// tanh x = -expm1(-2|x|) / (2 + expm1(-2|x|)), with the sign of x.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let e = expm1(-2.0 * x.abs());
    let t = -e / (2.0 + e);
    t.copysign(x)
}

/// The logistic function 1 / (1 + e^-x).
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// sqrt(2/pi) (x + 0.044715 x^3), the argument of the GELU tanh form.
#[inline(always)]
fn gelu_inner(x: f32) -> f32 {
    use crate::backend::ops::{GELU_CUBIC, GELU_SQRT_2_OVER_PI};
    GELU_SQRT_2_OVER_PI * (x + GELU_CUBIC * x * x * x)
}

/// GELU, tanh form: 0.5 x (1 + tanh(u)) written as x sigmoid(2u), the same function
/// (0.5 (1 + tanh u) = 1 / (1 + e^-2u)) without tanh's cancellation near -1.
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    x * sigmoid(2.0 * gelu_inner(x))
}

/// d GELU / dx of the tanh form: with e = exp(-2u) and s = sigmoid(2u) = 1 / (1 + e),
/// s + 2 x s (1 - s) du/dx, where 1 - s = e s avoids cancelling when s is near 1.
#[inline(always)]
pub fn gelu_grad(x: f32) -> f32 {
    use crate::backend::ops::{GELU_CUBIC, GELU_SQRT_2_OVER_PI};
    let e = exp(-2.0 * gelu_inner(x));
    let s = 1.0 / (1.0 + e);
    let du = GELU_SQRT_2_OVER_PI * (1.0 + 3.0 * GELU_CUBIC * x * x);
    // When e overflows (u very negative) s = 0 and e s s would be inf * 0; the true
    // value underflows to 0.
    let slope = if e.is_finite() { e * s * s } else { 0.0 };
    s + 2.0 * x * slope * du
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Evenly spaced points of [lo, hi] plus a few special values.
    fn grid(lo: f32, hi: f32, n: usize) -> Vec<f32> {
        (0..=n)
            .map(|i| lo + (hi - lo) * i as f32 / n as f32)
            .chain([0.0, -0.0, 1e-8, -1e-8, 1e-3, -1e-3])
            .collect()
    }

    fn max_rel_err(f: impl Fn(f32) -> f32, want: impl Fn(f64) -> f64, xs: &[f32]) -> f64 {
        xs.iter()
            .map(|&x| {
                let w = want(x as f64);
                let g = f(x) as f64;
                if w == 0.0 {
                    g.abs()
                } else {
                    ((g - w) / w).abs()
                }
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn exp_matches_f64_over_the_normal_range_and_handles_the_edges() {
        let xs = grid(-87.3, 88.7, 400_000);
        let err = max_rel_err(exp, f64::exp, &xs);
        assert!(err < 2.5e-7, "exp max relative error {err:e}");
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(89.0), f32::INFINITY);
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert_eq!(exp(-88.0), 0.0);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert!(exp(f32::NAN).is_nan());
        // The top of the range (n = 128) is finite and right.
        let top = exp(88.72);
        let want = (88.72f32 as f64).exp();
        assert!(
            top.is_finite() && ((top as f64 - want) / want).abs() < 3e-7,
            "{top} vs {want}"
        );
    }

    #[test]
    fn expm1_tanh_sigmoid_match_f64() {
        let xs = grid(-20.0, 20.0, 200_000);
        let e = max_rel_err(expm1, f64::exp_m1, &xs);
        assert!(e < 3e-7, "expm1 {e:e}");
        let t = max_rel_err(tanh, f64::tanh, &xs);
        assert!(t < 3e-7, "tanh {t:e}");
        let s = max_rel_err(sigmoid, |x| 1.0 / (1.0 + (-x).exp()), &xs);
        assert!(s < 3e-7, "sigmoid {s:e}");
        assert_eq!(tanh(100.0), 1.0);
        assert_eq!(tanh(-100.0), -1.0);
        assert!(tanh(f32::NAN).is_nan());
        assert_eq!(sigmoid(-200.0), 0.0);
        assert_eq!(sigmoid(200.0), 1.0);
    }

    #[test]
    fn gelu_and_its_derivative_match_the_tanh_form_in_f64() {
        let a = (2.0 / std::f64::consts::PI).sqrt();
        let b = 0.044715;
        let gelu64 = |x: f64| 0.5 * x * (1.0 + (a * (x + b * x * x * x)).tanh());
        let grad64 = |x: f64| {
            let t = (a * (x + b * x * x * x)).tanh();
            0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * a * (1.0 + 3.0 * b * x * x)
        };
        // Absolute error relative to max(1, |value|): GELU crosses zero, where a
        // relative measure is meaningless.
        for &x in &grid(-12.0, 12.0, 100_000) {
            let (g, d) = (gelu(x) as f64, gelu_grad(x) as f64);
            let (wg, wd) = (gelu64(x as f64), grad64(x as f64));
            assert!(
                (g - wg).abs() <= 3e-7 * wg.abs().max(1.0),
                "gelu({x}) {g} vs {wg}"
            );
            assert!(
                (d - wd).abs() <= 5e-7 * wd.abs().max(1.0),
                "gelu'({x}) {d} vs {wd}"
            );
        }
        assert_eq!(gelu(-200.0), 0.0);
        assert_eq!(gelu(200.0), 200.0);
        assert_eq!(gelu_grad(-200.0), 0.0);
        assert_eq!(gelu_grad(200.0), 1.0);
        assert!(gelu(f32::NAN).is_nan() && gelu_grad(f32::NAN).is_nan());
    }
}
