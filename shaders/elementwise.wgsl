// Element-wise kernels: unary ops, broadcast binary ops and fill.
//
// The launcher selects one kernel with a flag (UNARY, BINARY_DENSE, BINARY_BCAST, FILL);
// binding 0 is the parameter block. The grid is 2-D: the flat workgroup id is
// wg.y * num_workgroups.x + wg.x, and ids past the end return at once.
// The launcher prepends the op functions and the switches `unary(op, x, c)` and
// `binary(op, a, b)`, generated from src/backend/op_table.rs (backend/gpu/op_wgsl.rs), with
// GELU_A and GELU_B; the helpers below are what the ops' snippets may call.

const WG: u32 = 256u;

fn nan_f32() -> f32 { return bitcast<f32>(0x7fc00000u); }
fn inf_f32() -> f32 { return bitcast<f32>(0x7f800000u); }
// By bits, so no compiler may assume NaN away.
fn is_nan(x: f32) -> bool { return (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u; }

// tanh clamped to where it is +-1 in f32 (some drivers overflow exp inside tanh).
fn tanh_safe(x: f32) -> f32 {
    if (is_nan(x)) { return x; }
    return tanh(clamp(x, -10.0, 10.0));
}

// x^p with f32::powf's rules (IEEE pow); WGSL pow is undefined for x < 0 and for x = 0
// with p <= 0, so signs, zeros and infinities are handled here and only |x|^p is computed.
fn powf(x: f32, p: f32) -> f32 {
    if (p == 0.0 || x == 1.0) { return 1.0; }
    if (is_nan(x) || is_nan(p)) { return nan_f32(); }
    let is_int = floor(p) == p;
    // Odd integers only exist below 2^24 in f32.
    let is_odd = is_int && abs(p) < 16777216.0 && (p - 2.0 * floor(p * 0.5)) == 1.0;
    let sign_bit = (bitcast<u32>(x) & 0x80000000u) != 0u;
    let ax = abs(x);
    var r: f32;
    if (ax == 0.0) {
        r = select(inf_f32(), 0.0, p > 0.0);
    } else if (ax == inf_f32()) {
        r = select(0.0, inf_f32(), p > 0.0);
    } else {
        // A finite negative base needs an integer exponent.
        if (sign_bit && !is_int) { return nan_f32(); }
        r = exp2(p * log2(ax));
    }
    // (-x)^p = -(x^p) for odd integer p, including the signed zeros and infinities.
    if (sign_bit && is_odd) { return -r; }
    return r;
}

fn flat_index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WG + lid;
}

//#if UNARY
// Mirrored by UnaryParams in src/backend/gpu/params.rs; its test compares the layouts.
struct UnaryParams { len: u32, op: u32, c: f32, pad: u32 }
@group(0) @binding(0) var<uniform> up: UnaryParams;
@group(0) @binding(1) var<storage, read> ux: array<f32>;
@group(0) @binding(2) var<storage, read_write> uout: array<f32>;

@compute @workgroup_size(WG)
fn unary_op(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
            @builtin(local_invocation_index) lid: u32) {
    let i = flat_index(wg, nwg, lid);
    if (i >= up.len) { return; }
    uout[i] = unary(up.op, ux[i], up.c);
}
//#endif

//#if BINARY_DENSE
// Mirrored by DenseParams in src/backend/gpu/params.rs; its test compares the layouts.
struct DenseParams { len: u32, op: u32, pad0: u32, pad1: u32 }
@group(0) @binding(0) var<uniform> dp: DenseParams;
@group(0) @binding(1) var<storage, read> da: array<f32>;
@group(0) @binding(2) var<storage, read> db: array<f32>;
@group(0) @binding(3) var<storage, read_write> dout: array<f32>;

@compute @workgroup_size(WG)
fn binary_dense(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = flat_index(wg, nwg, lid);
    if (i >= dp.len) { return; }
    dout[i] = binary(dp.op, da[i], db[i]);
}
//#endif

//#if BINARY_BCAST
// Up to 16 axes (the launcher merges axes first); element strides, 0 = broadcast.
// Mirrored by BcastParams in src/backend/gpu/params.rs; its test compares the layouts.
struct BcastParams {
    len: u32, op: u32, rank: u32, pad: u32,
    shape: array<vec4<u32>, 4>,
    sa: array<vec4<u32>, 4>,
    sb: array<vec4<u32>, 4>,
}
@group(0) @binding(0) var<uniform> bp: BcastParams;
@group(0) @binding(1) var<storage, read> ba: array<f32>;
@group(0) @binding(2) var<storage, read> bb: array<f32>;
@group(0) @binding(3) var<storage, read_write> bout: array<f32>;

@compute @workgroup_size(WG)
fn binary_bcast(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = flat_index(wg, nwg, lid);
    if (i >= bp.len) { return; }
    var rem = i;
    var ia = 0u;
    var ib = 0u;
    for (var d = i32(bp.rank) - 1; d >= 0; d--) {
        let q = u32(d) / 4u;
        let r = u32(d) % 4u;
        let dim = bp.shape[q][r];
        let idx = rem % dim;
        rem = rem / dim;
        ia += idx * bp.sa[q][r];
        ib += idx * bp.sb[q][r];
    }
    bout[i] = binary(bp.op, ba[ia], bb[ib]);
}
//#endif

//#if FILL
// Mirrored by FillParams in src/backend/gpu/params.rs; its test compares the layouts.
struct FillParams { len: u32, value: f32, pad0: u32, pad1: u32 }
@group(0) @binding(0) var<uniform> fp: FillParams;
@group(0) @binding(1) var<storage, read_write> fout: array<f32>;

@compute @workgroup_size(WG)
fn fill(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = flat_index(wg, nwg, lid);
    if (i >= fp.len) { return; }
    fout[i] = fp.value;
}
//#endif
