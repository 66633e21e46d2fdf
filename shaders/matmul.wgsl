// Batched matrix product c[b] = op(a[b]) @ op(b[b]), tiled in workgroup memory with a
// register tile per thread.
//
// Specialised by the launcher (src/backend/gpu/matmul.rs):
//   BM, BN, BK   output tile rows and columns per workgroup, contraction step;
//   TM, TN       outputs per thread (rows, columns), so the workgroup is (BN/TN, BM/TM);
//   TRANS_A      a is stored [k, m] (else [m, k]); TRANS_B: b is stored [n, k] (else [k, n]);
//   VEC_A/VEC_B  the operand is bound as vec4 (its contiguous extent and batch stride are
//                multiples of 4, so a vec4 is either wholly inside or wholly outside);
//   BIAS         adds bias[col] to each product (a linear layer, `matmul_bias`);
//   ACCUMULATE   adds the product onto what c already holds (a gradient sum, `c += a^T b`).
// A thread owns rows lid.y + i * (BM / TM) and columns lid.x + j * (BN / TN): reads of the
// b tile are consecutive across a warp (no bank conflicts), reads of the a tile broadcast,
// and the final stores are coalesced. Out-of-range tile elements load as 0, so ragged
// shapes need no special case. Grid: (ceil(n / BN), ceil(m / BM), batches of this launch).

const NTX: u32 = BN / TN;
const NTY: u32 = BM / TM;
const NT: u32 = NTX * NTY;

// Mirrored by MatmulParams in src/backend/gpu/params.rs; its test compares the layouts.
struct MatmulParams {
    m: u32, n: u32, k: u32, batch_base: u32,
    a_stride: u32, b_stride: u32, pad0: u32, pad1: u32,
}
@group(0) @binding(0) var<uniform> p: MatmulParams;
//#if VEC_A
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
//#else
@group(0) @binding(1) var<storage, read> a: array<f32>;
//#endif
//#if VEC_B
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
//#else
@group(0) @binding(2) var<storage, read> b: array<f32>;
//#endif
@group(0) @binding(3) var<storage, read_write> c: array<f32>;
//#if BIAS
@group(0) @binding(4) var<storage, read> bias: array<f32>;
//#endif

// a tile k-major: a_tile[kk * BM + row]; b tile: b_tile[kk * BN + col].
var<workgroup> a_tile: array<f32, BK * BM>;
var<workgroup> b_tile: array<f32, BK * BN>;

fn load_a(tid: u32, base: u32, row0: u32, k0: u32) {
//#if VEC_A
//#if TRANS_A
    // [k, m], m % 4 == 0: vec4 along m.
    for (var l = tid; l < BM * BK / 4u; l += NT) {
        let r = (l % (BM / 4u)) * 4u;
        let kk = l / (BM / 4u);
        let gr = row0 + r;
        let gk = k0 + kk;
        var v = vec4<f32>(0.0);
        if (gr < p.m && gk < p.k) { v = a[(base + gk * p.m + gr) / 4u]; }
        a_tile[kk * BM + r] = v.x;
        a_tile[kk * BM + r + 1u] = v.y;
        a_tile[kk * BM + r + 2u] = v.z;
        a_tile[kk * BM + r + 3u] = v.w;
    }
//#else
    // [m, k], k % 4 == 0: vec4 along k.
    for (var l = tid; l < BM * BK / 4u; l += NT) {
        let kk = (l % (BK / 4u)) * 4u;
        let r = l / (BK / 4u);
        let gr = row0 + r;
        let gk = k0 + kk;
        var v = vec4<f32>(0.0);
        if (gr < p.m && gk < p.k) { v = a[(base + gr * p.k + gk) / 4u]; }
        a_tile[kk * BM + r] = v.x;
        a_tile[(kk + 1u) * BM + r] = v.y;
        a_tile[(kk + 2u) * BM + r] = v.z;
        a_tile[(kk + 3u) * BM + r] = v.w;
    }
//#endif
//#else
//#if TRANS_A
    for (var l = tid; l < BM * BK; l += NT) {
        let r = l % BM;
        let kk = l / BM;
        let gr = row0 + r;
        let gk = k0 + kk;
        var v = 0.0;
        if (gr < p.m && gk < p.k) { v = a[base + gk * p.m + gr]; }
        a_tile[kk * BM + r] = v;
    }
//#else
    for (var l = tid; l < BM * BK; l += NT) {
        let kk = l % BK;
        let r = l / BK;
        let gr = row0 + r;
        let gk = k0 + kk;
        var v = 0.0;
        if (gr < p.m && gk < p.k) { v = a[base + gr * p.k + gk]; }
        a_tile[kk * BM + r] = v;
    }
//#endif
//#endif
}

fn load_b(tid: u32, base: u32, col0: u32, k0: u32) {
//#if VEC_B
//#if TRANS_B
    // [n, k], k % 4 == 0: vec4 along k.
    for (var l = tid; l < BN * BK / 4u; l += NT) {
        let kk = (l % (BK / 4u)) * 4u;
        let cc = l / (BK / 4u);
        let gc = col0 + cc;
        let gk = k0 + kk;
        var v = vec4<f32>(0.0);
        if (gc < p.n && gk < p.k) { v = b[(base + gc * p.k + gk) / 4u]; }
        b_tile[kk * BN + cc] = v.x;
        b_tile[(kk + 1u) * BN + cc] = v.y;
        b_tile[(kk + 2u) * BN + cc] = v.z;
        b_tile[(kk + 3u) * BN + cc] = v.w;
    }
//#else
    // [k, n], n % 4 == 0: vec4 along n.
    for (var l = tid; l < BN * BK / 4u; l += NT) {
        let cc = (l % (BN / 4u)) * 4u;
        let kk = l / (BN / 4u);
        let gc = col0 + cc;
        let gk = k0 + kk;
        var v = vec4<f32>(0.0);
        if (gc < p.n && gk < p.k) { v = b[(base + gk * p.n + gc) / 4u]; }
        b_tile[kk * BN + cc] = v.x;
        b_tile[kk * BN + cc + 1u] = v.y;
        b_tile[kk * BN + cc + 2u] = v.z;
        b_tile[kk * BN + cc + 3u] = v.w;
    }
//#endif
//#else
//#if TRANS_B
    for (var l = tid; l < BN * BK; l += NT) {
        let kk = l % BK;
        let cc = l / BK;
        let gc = col0 + cc;
        let gk = k0 + kk;
        var v = 0.0;
        if (gc < p.n && gk < p.k) { v = b[base + gc * p.k + gk]; }
        b_tile[kk * BN + cc] = v;
    }
//#else
    for (var l = tid; l < BN * BK; l += NT) {
        let cc = l % BN;
        let kk = l / BN;
        let gc = col0 + cc;
        let gk = k0 + kk;
        var v = 0.0;
        if (gc < p.n && gk < p.k) { v = b[base + gk * p.n + gc]; }
        b_tile[kk * BN + cc] = v;
    }
//#endif
//#endif
}

@compute @workgroup_size(NTX, NTY, 1)
fn matmul(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let batch = p.batch_base + wg.z;
    let row0 = wg.y * BM;
    let col0 = wg.x * BN;
    let tid = lid.y * NTX + lid.x;
    let a_base = batch * p.a_stride;
    let b_base = batch * p.b_stride;
    var acc: array<f32, TM * TN>;
    var ra: array<f32, TM>;
    var rb: array<f32, TN>;
    let steps = (p.k + BK - 1u) / BK;
    for (var t = 0u; t < steps; t++) {
        let k0 = t * BK;
        load_a(tid, a_base, row0, k0);
        load_b(tid, b_base, col0, k0);
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            for (var i = 0u; i < TM; i++) {
                ra[i] = a_tile[kk * BM + lid.y + i * NTY];
            }
            for (var j = 0u; j < TN; j++) {
                rb[j] = b_tile[kk * BN + lid.x + j * NTX];
            }
            for (var i = 0u; i < TM; i++) {
                for (var j = 0u; j < TN; j++) {
                    acc[i * TN + j] = fma(ra[i], rb[j], acc[i * TN + j]);
                }
            }
        }
        workgroupBarrier();
    }
    let c_base = batch * p.m * p.n;
    for (var i = 0u; i < TM; i++) {
        let row = row0 + lid.y + i * NTY;
        if (row >= p.m) { break; }
        for (var j = 0u; j < TN; j++) {
            let col = col0 + lid.x + j * NTX;
            if (col < p.n) {
                let at = c_base + row * p.n + col;
                var value = acc[i * TN + j];
//#if BIAS
                value = value + bias[col];
//#endif
//#if ACCUMULATE
                value = c[at] + value;
//#endif
                c[at] = value;
            }
        }
    }
}
