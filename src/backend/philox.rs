//! Philox4x32-10 and the Box-Muller normals drawn from it: the scalar definition every
//! backend reproduces bit for bit.
//!
//! Philox4x32-10 is the counter-based generator of Salmon, Moraes, Dror and Shaw,
//! "Parallel random numbers: as easy as 1, 2, 3" (SC 2011), as published in Random123.
//! A stream is keyed by the 64-bit `seed` (key words = its low and high halves); the
//! 64-bit `offset` fills counter words 2 and 3, and the index of a block of four values
//! fills words 0 and 1. So `(seed, offset)` names an independent stream and element `i`
//! of it is a pure function of `(seed, offset, i)`, wherever and in whatever order it is
//! computed.
//!
//! The normals avoid every library transcendental (whose last bits differ between libm
//! and GPU drivers): the logarithm, square root, sine and cosine below are built from
//! integer bit manipulation and single correctly rounded `*` and `+` (as WGSL and Vulkan
//! guarantee them) in a fixed order, with no fused multiply-add: GPU drivers may fuse or
//! split `a * b + c` as they like, so `shaders/sample.wgsl` passes every product that
//! feeds a sum through an integer no-op the compiler cannot see through. The same
//! operations in the same order make CPU and GPU draws identical to the bit.

/// Philox multiplier of counter word 0 (Random123 `PHILOX_M4x32_0`).
pub const PHILOX_M0: u32 = 0xD251_1F53;
/// Philox multiplier of counter word 2 (Random123 `PHILOX_M4x32_1`).
pub const PHILOX_M1: u32 = 0xCD9E_8D57;
/// Weyl increment of key word 0 (golden ratio, Random123 `PHILOX_W32_0`).
pub const PHILOX_W0: u32 = 0x9E37_79B9;
/// Weyl increment of key word 1 (sqrt(3) - 1, Random123 `PHILOX_W32_1`).
pub const PHILOX_W1: u32 = 0xBB67_AE85;

/// High and low words of the 64-bit product `a * b`.
#[inline]
pub fn mulhilo(a: u32, b: u32) -> (u32, u32) {
    let p = a as u64 * b as u64;
    ((p >> 32) as u32, p as u32)
}

/// The same product from 16-bit halves with 32-bit arithmetic only, as WGSL computes it
/// (WGSL has no 64-bit integers); kept here so a test can pin it to [`mulhilo`].
#[inline]
pub fn mulhilo_halves(a: u32, b: u32) -> (u32, u32) {
    let (a_lo, a_hi) = (a & 0xffff, a >> 16);
    let (b_lo, b_hi) = (b & 0xffff, b >> 16);
    let ll = a_lo * b_lo;
    let lh = a_lo * b_hi;
    let hl = a_hi * b_lo;
    let hh = a_hi * b_hi;
    // Middle column: the carry out of bit 32 of (ll >> 16) + low16(lh) + low16(hl).
    let mid = (ll >> 16) + (lh & 0xffff) + (hl & 0xffff);
    let lo = (ll & 0xffff) | (mid << 16);
    let hi = hh + (lh >> 16) + (hl >> 16) + (mid >> 16);
    (hi, lo)
}

/// Philox4x32 with 10 rounds of `counter` under `key`.
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let mut c = counter;
    let mut k = key;
    for round in 0..10 {
        if round > 0 {
            k[0] = k[0].wrapping_add(PHILOX_W0);
            k[1] = k[1].wrapping_add(PHILOX_W1);
        }
        let (hi0, lo0) = mulhilo(PHILOX_M0, c[0]);
        let (hi1, lo1) = mulhilo(PHILOX_M1, c[2]);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
    }
    c
}

/// The four random words of block `block` in stream `(seed, offset)`.
#[inline]
pub fn philox_block(seed: u64, offset: u64, block: u64) -> [u32; 4] {
    philox4x32_10(
        [
            block as u32,
            (block >> 32) as u32,
            offset as u32,
            (offset >> 32) as u32,
        ],
        [seed as u32, (seed >> 32) as u32],
    )
}

/// A uniform in (0, 1) from the top 23 bits of `x`: `(x >> 9 + 0.5) 2^-23`, exact in f32,
/// never 0 (so its logarithm is finite) and never 1.
#[inline]
pub fn uniform_open(x: u32) -> f32 {
    ((x >> 9) as f32 + 0.5) * (1.0 / 8_388_608.0)
}

/// Coefficients (constant term first) of q(t) ~ ln(1 + t) / t on [sqrt(1/2) - 1,
/// sqrt(2) - 1]: a degree-8 Chebyshev interpolant computed for this project (200
/// Chebyshev nodes, converted to monomials and rounded to f32); max error of t q(t)
/// against ln(1 + t) is 5e-8, the f32 rounding floor.
const LN1P_OVER_T: [f32; 9] = [
    1.0,
    -0.49999988,
    0.33334184,
    -0.25002155,
    0.19956978,
    -0.16560696,
    0.14949095,
    -0.1437733,
    0.087439455,
];

/// ln 2 rounded to f32.
const LN_2: f32 = std::f32::consts::LN_2;

/// Natural logarithm of a normal positive `u` by a fixed sequence of exact ops.
#[inline]
pub fn ln_fixed(u: f32) -> f32 {
    let bits = u.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m_bits = (bits & 0x007f_ffff) | 0x3f80_0000;
    // Centre the mantissa on 1: m in [sqrt(1/2), sqrt(2)).
    if m_bits > 0x3fb5_04f3 {
        m_bits = (bits & 0x007f_ffff) | 0x3f00_0000;
        e += 1;
    }
    // Exact by Sterbenz's lemma (m within a factor 2 of 1).
    let t = f32::from_bits(m_bits) - 1.0;
    let mut q = LN1P_OVER_T[8];
    for &c in LN1P_OVER_T[..8].iter().rev() {
        q = q * t + c;
    }
    (e as f32) * LN_2 + t * q
}

/// Square root of a positive normal `s`: a bit-level first guess of 1/sqrt(s), three
/// Newton steps, then `s * (1/sqrt s)`.
#[inline]
pub fn sqrt_fixed(s: f32) -> f32 {
    let half = 0.5 * s;
    let mut y = f32::from_bits(0x5f37_5a86u32.wrapping_sub(s.to_bits() >> 1));
    for _ in 0..3 {
        y *= 1.5 - half * y * y;
    }
    s * y
}

/// Taylor coefficients of sin(x)/x in x^2: 1, -1/3!, 1/5!, ..., -1/13!.
const SIN_COEFFS: [f32; 7] = [
    1.0,
    -0.16666667,
    0.008333333,
    -0.0001984127,
    2.7557319e-06,
    -2.5052108e-08,
    1.6059044e-10,
];
/// Taylor coefficients of cos(x) in x^2: 1, -1/2!, 1/4!, ..., 1/14!.
const COS_COEFFS: [f32; 8] = [
    1.0,
    -0.5,
    0.041666668,
    -0.0013888889,
    2.4801588e-05,
    -2.755732e-07,
    2.0876758e-09,
    -1.1470746e-11,
];

/// (sin, cos) of `2 pi u` for `u` in [0, 1): quadrant from `4u`, then Taylor polynomials
/// on [0, pi/2) (truncation error below 1e-9).
#[inline]
pub fn sincos_turns(u: f32) -> (f32, f32) {
    let q4 = u * 4.0;
    let quadrant = q4 as u32; // floor: q4 >= 0
    let x = (q4 - quadrant as f32) * std::f32::consts::FRAC_PI_2;
    let x2 = x * x;
    let mut s = SIN_COEFFS[6];
    for &c in SIN_COEFFS[..6].iter().rev() {
        s = s * x2 + c;
    }
    let sin = x * s;
    let mut c = COS_COEFFS[7];
    for &k in COS_COEFFS[..7].iter().rev() {
        c = c * x2 + k;
    }
    let cos = c;
    match quadrant & 3 {
        0 => (sin, cos),
        1 => (cos, -sin),
        2 => (-sin, -cos),
        _ => (-cos, sin),
    }
}

/// Two standard normals from two random words by Box-Muller.
#[inline]
pub fn box_muller(x1: u32, x2: u32) -> (f32, f32) {
    let u1 = uniform_open(x1);
    let u2 = uniform_open(x2);
    let r = sqrt_fixed(-2.0 * ln_fixed(u1));
    let (sin, cos) = sincos_turns(u2);
    (r * cos, r * sin)
}

/// The four standard normals of block `block` of stream `(seed, offset)`: element `i` of
/// a draw is `normals_block(seed, offset, i / 4)[i % 4]`.
#[inline]
pub fn normals_block(seed: u64, offset: u64, block: u64) -> [f32; 4] {
    let w = philox_block(seed, offset, block);
    let (a, b) = box_muller(w[0], w[1]);
    let (c, d) = box_muller(w[2], w[3]);
    [a, b, c, d]
}

/// Element `index` of the standard-normal stream `(seed, offset)`.
pub fn normal_at(seed: u64, offset: u64, index: u64) -> f32 {
    normals_block(seed, offset, index / 4)[(index % 4) as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mulhilo_halves_matches_u64_product() {
        let mut x = 0x1234_5678u32;
        let edge = [0u32, 1, 0xffff, 0x1_0000, 0xffff_ffff, 0x8000_0000];
        for &a in &edge {
            for &b in &edge {
                assert_eq!(mulhilo_halves(a, b), mulhilo(a, b), "{a:#x} * {b:#x}");
            }
        }
        for _ in 0..10_000 {
            // xorshift32 for varied operands
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            let y = x.rotate_left(11) ^ 0x9e37_79b9;
            assert_eq!(mulhilo_halves(x, y), mulhilo(x, y), "{x:#x} * {y:#x}");
        }
    }

    #[test]
    fn fixed_math_is_accurate() {
        let mut worst_ln = 0.0f64;
        let mut worst_sqrt = 0.0f64;
        for i in 0..100_000u32 {
            let u = uniform_open(i.wrapping_mul(0x9e37_79b9));
            let l = ln_fixed(u) as f64;
            let exact = (u as f64).ln();
            worst_ln = worst_ln.max((l - exact).abs() / exact.abs().max(1e-3));
            let s = -2.0 * ln_fixed(u);
            let r = sqrt_fixed(s) as f64;
            worst_sqrt = worst_sqrt.max((r - (s as f64).sqrt()).abs() / (s as f64).sqrt());
        }
        assert!(worst_ln < 5e-7, "ln error {worst_ln}");
        assert!(worst_sqrt < 3e-7, "sqrt error {worst_sqrt}");
        for i in 0..4096 {
            let u = i as f32 / 4096.0;
            let (s, c) = sincos_turns(u);
            let th = std::f64::consts::TAU * u as f64;
            assert!((s as f64 - th.sin()).abs() < 3e-7, "sin at {u}");
            assert!((c as f64 - th.cos()).abs() < 3e-7, "cos at {u}");
        }
        assert_eq!(uniform_open(0), 0.5 / 8_388_608.0);
        assert!(uniform_open(u32::MAX) < 1.0);
    }
}
