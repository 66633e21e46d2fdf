// Counter-based sampling: Philox4x32-10 (Salmon et al., SC 2011; Random123), Box-Muller
// normals, and the fused reparameterisation z = mu + exp(0.5 logvar) * eps.
//
// Bit-identical to src/backend/philox.rs: the same integer rounds, and normals built only
// from bit manipulation and single correctly rounded * and + in the same order as the
// Rust code (no library log/sqrt/sin/cos, whose last bits differ between drivers). A
// driver may contract a * b + c into a fused multiply-add (or split an fma()), which
// changes the rounding, so every product that feeds a sum goes through prod(), an xor
// with p.zero (always 0, but unknown to the compiler). Constants are bit patterns so no
// decimal parsing can change them.
//
// One thread per block of four values: block b of stream (seed, offset) is
// philox(counter = (b, 0, offset_lo, offset_hi), key = (seed_lo, seed_hi)).
// 2-D grid: thread = (wg.y * num_workgroups.x + wg.x) * WG + local index.

const WG: u32 = 256u;

// Mirrored by SampleParams in src/backend/gpu/params.rs; its test compares the layouts.
// Output i is stream element 4 first_block + skip + i (skip < 4).
struct SampleParams { len: u32, seed_lo: u32, seed_hi: u32, off_lo: u32, off_hi: u32, zero: u32, first_block: u32, skip: u32 }
@group(0) @binding(0) var<uniform> p: SampleParams;
//#if REPARAM
@group(0) @binding(1) var<storage, read> mu: array<f32>;
@group(0) @binding(2) var<storage, read> logvar: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
//#else
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
//#endif

const M0: u32 = 0xD2511F53u;
const M1: u32 = 0xCD9E8D57u;
const W0: u32 = 0x9E3779B9u;
const W1: u32 = 0xBB67AE85u;

// (hi, lo) of the 64-bit product a * b from 16-bit halves (WGSL has no 64-bit integers).
fn mulhilo(a: u32, b: u32) -> vec2<u32> {
    let a_lo = a & 0xffffu;
    let a_hi = a >> 16u;
    let b_lo = b & 0xffffu;
    let b_hi = b >> 16u;
    let ll = a_lo * b_lo;
    let lh = a_lo * b_hi;
    let hl = a_hi * b_lo;
    let hh = a_hi * b_hi;
    let mid = (ll >> 16u) + (lh & 0xffffu) + (hl & 0xffffu);
    let lo = (ll & 0xffffu) | (mid << 16u);
    let hi = hh + (lh >> 16u) + (hl >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, lo);
}

fn philox(counter: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = counter;
    var k = key;
    for (var round = 0u; round < 10u; round++) {
        if (round > 0u) {
            k = k + vec2<u32>(W0, W1);
        }
        let p0 = mulhilo(M0, c.x);
        let p1 = mulhilo(M1, c.z);
        c = vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
    }
    return c;
}

fn f(bits: u32) -> f32 {
    return bitcast<f32>(bits);
}

// a * b, rounded once and never fused with a following addition.
fn prod(a: f32, b: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(a * b) ^ p.zero);
}

// Uniform in (0, 1): (x >> 9 + 0.5) 2^-23, exact.
fn uniform_open(x: u32) -> f32 {
    return (f32(x >> 9u) + 0.5) * f(0x34000000u);
}

fn ln_fixed(u: f32) -> f32 {
    let bits = bitcast<u32>(u);
    var e = i32((bits >> 23u) & 0xffu) - 127;
    var m_bits = (bits & 0x007fffffu) | 0x3f800000u;
    if (m_bits > 0x3fb504f3u) {
        m_bits = (bits & 0x007fffffu) | 0x3f000000u;
        e = e + 1;
    }
    let t = bitcast<f32>(m_bits) - 1.0;
    var q = f(0x3db31375u);
    q = prod(q, t) + f(0xbe13394fu);
    q = prod(q, t) + f(0x3e191428u);
    q = prod(q, t) + f(0xbe2994dfu);
    q = prod(q, t) + f(0x3e4c5c05u);
    q = prod(q, t) + f(0xbe8002d3u);
    q = prod(q, t) + f(0x3eaaabc8u);
    q = prod(q, t) + f(0xbefffffcu);
    q = prod(q, t) + f(0x3f800000u);
    return prod(f32(e), f(0x3f317218u)) + prod(t, q);
}

fn sqrt_fixed(s: f32) -> f32 {
    let half = 0.5 * s;
    var y = bitcast<f32>(0x5f375a86u - (bitcast<u32>(s) >> 1u));
    for (var i = 0u; i < 3u; i++) {
        y = y * (1.5 - prod(half * y, y));
    }
    return s * y;
}

// (sin, cos) of 2 pi u, u in [0, 1).
fn sincos_turns(u: f32) -> vec2<f32> {
    let q4 = u * 4.0;
    let quadrant = u32(q4);
    let x = (q4 - f32(quadrant)) * f(0x3fc90fdbu);
    let x2 = x * x;
    var s = f(0x2f309231u);
    s = prod(s, x2) + f(0xb2d7322bu);
    s = prod(s, x2) + f(0x3638ef1du);
    s = prod(s, x2) + f(0xb9500d01u);
    s = prod(s, x2) + f(0x3c088888u);
    s = prod(s, x2) + f(0xbe2aaaabu);
    s = prod(s, x2) + f(0x3f800000u);
    let sin_x = x * s;
    var c = f(0xad49cba6u);
    c = prod(c, x2) + f(0x310f76c8u);
    c = prod(c, x2) + f(0xb493f27eu);
    c = prod(c, x2) + f(0x37d00d01u);
    c = prod(c, x2) + f(0xbab60b61u);
    c = prod(c, x2) + f(0x3d2aaaabu);
    c = prod(c, x2) + f(0xbf000000u);
    c = prod(c, x2) + f(0x3f800000u);
    let cos_x = c;
    switch (quadrant & 3u) {
        case 0u: { return vec2<f32>(sin_x, cos_x); }
        case 1u: { return vec2<f32>(cos_x, -sin_x); }
        case 2u: { return vec2<f32>(-sin_x, -cos_x); }
        default: { return vec2<f32>(-cos_x, sin_x); }
    }
}

fn box_muller(x1: u32, x2: u32) -> vec2<f32> {
    let r = sqrt_fixed(-2.0 * ln_fixed(uniform_open(x1)));
    let sc = sincos_turns(uniform_open(x2));
    return vec2<f32>(r * sc.y, r * sc.x);
}

@compute @workgroup_size(WG)
fn normals(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let t = (wg.y * nwg.x + wg.x) * WG + lid;
    // Lanes of this thread's block land at outputs 4 t - skip + i; the first block may
    // start before output 0 (t = 0, lanes below skip) and the last may run past len.
    if (t * 4u >= p.len + p.skip) { return; }
    let block = p.first_block + t;
    let w = philox(vec4<u32>(block, 0u, p.off_lo, p.off_hi), vec2<u32>(p.seed_lo, p.seed_hi));
    let a = box_muller(w.x, w.y);
    let b = box_muller(w.z, w.w);
    let n = array<f32, 4>(a.x, a.y, b.x, b.y);
    for (var i = 0u; i < 4u; i++) {
        if (t * 4u + i < p.skip) { continue; }
        let idx = t * 4u + i - p.skip;
        if (idx < p.len) {
//#if REPARAM
            out[idx] = mu[idx] + exp(0.5 * logvar[idx]) * n[i];
//#else
            out[idx] = n[i];
//#endif
        }
    }
}
