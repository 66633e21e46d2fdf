// Fused causal attention, FlashAttention-2 style (Dao, 2023): tiles of BC key/value rows
// are staged through workgroup memory, each thread owns one query row (its q, output
// accumulator and running max/sum in registers), and the softmax is computed online
// with one rescale per tile. The [time, time] score matrix never exists. The forward
// saves lse = max + log(sum) per row; the backward kernels recompute p = exp(s - lse).
//
// Layout: each operand's row r of head h (of bh) starts at
// (h / heads) * batch + (h % heads) * head + off + r * row and holds D consecutive values
// (the HeadRows of src/backend/fused.rs): dense [bh, len, D] tensors, a KV cache with
// spare rows per head, or q, k, v read in place from one packed [batch, time, 3 * H * D]
// projection (output and its gradient [batch, time, H * D]). The gradients dq, dk, dv
// share the layout of q, k, v; d_out shares the output's; lse and delta are [bh, q_len].
// Query row i sees keys 0..=offset + i. One workgroup of BR threads per block of BR rows (queries for the
// forward and dq kernels, keys for the dk/dv kernel); 2-D grid:
// flat = wg.y * num_workgroups.x + wg.x, head = flat / blocks, block = flat % blocks.
// Specialised by D (head_dim), BR, BC, and one of the flags FORWARD, DELTA, DQ, DKV.

// Mirrored by AttentionParams in src/backend/gpu/params.rs; its test compares the layouts.
struct AttentionParams {
    bh: u32, q_len: u32, kv_len: u32, offset: u32, scale: f32, rows: u32, pad0: u32, pad1: u32,
    q_heads: u32, q_batch: u32, q_head: u32, q_row: u32, q_off: u32,
    k_heads: u32, k_batch: u32, k_head: u32, k_row: u32, k_off: u32,
    v_heads: u32, v_batch: u32, v_head: u32, v_row: u32, v_off: u32,
    o_heads: u32, o_batch: u32, o_head: u32, o_row: u32, o_off: u32,
}
@group(0) @binding(0) var<uniform> p: AttentionParams;

// First value of row r of head h in each operand's layout.
fn q_at(h: u32, r: u32) -> u32 {
    return (h / p.q_heads) * p.q_batch + (h % p.q_heads) * p.q_head + p.q_off + r * p.q_row;
}
fn k_at(h: u32, r: u32) -> u32 {
    return (h / p.k_heads) * p.k_batch + (h % p.k_heads) * p.k_head + p.k_off + r * p.k_row;
}
fn v_at(h: u32, r: u32) -> u32 {
    return (h / p.v_heads) * p.v_batch + (h % p.v_heads) * p.v_head + p.v_off + r * p.v_row;
}
fn o_at(h: u32, r: u32) -> u32 {
    return (h / p.o_heads) * p.o_batch + (h % p.o_heads) * p.o_head + p.o_off + r * p.o_row;
}

// A start value below every score that still gives exp(start - s) = 0 without infinities.
const NEG_BIG: f32 = -1e30;

//#if DELTA
// delta[r] = dO_r . O_r, the softmax-backward correction of each query row.
@group(0) @binding(1) var<storage, read> o: array<f32>;
@group(0) @binding(2) var<storage, read> d_out: array<f32>;
@group(0) @binding(3) var<storage, read_write> delta: array<f32>;

@compute @workgroup_size(BR)
fn attention_delta(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let r = (wg.y * nwg.x + wg.x) * BR + lid;
    if (r >= p.rows) { return; }
    let base = o_at(r / p.q_len, r % p.q_len);
    var acc = 0.0;
    for (var x = 0u; x < D; x++) {
        acc += d_out[base + x] * o[base + x];
    }
    delta[r] = acc;
}
//#endif

//#if FORWARD
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
@group(0) @binding(5) var<storage, read_write> lse: array<f32>;

var<workgroup> k_tile: array<f32, BC * D>;
var<workgroup> v_tile: array<f32, BC * D>;

@compute @workgroup_size(BR)
fn attention_forward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let blocks = (p.q_len + BR - 1u) / BR;
    let flat = wg.y * nwg.x + wg.x;
    let head = flat / blocks;
    if (head >= p.bh) { return; }
    let first_row = (flat % blocks) * BR;
    let i = first_row + lid;
    let row_ok = i < p.q_len;
    let row = min(i, p.q_len - 1u);
    let q_base = q_at(head, row);
    var qr: array<f32, D>;
    var acc: array<f32, D>;
    for (var x = 0u; x < D; x++) {
        qr[x] = q[q_base + x];
        acc[x] = 0.0;
    }
    let row_keys = min(p.offset + row + 1u, p.kv_len);
    let last_row = min(first_row + BR, p.q_len) - 1u;
    let block_keys = min(p.offset + last_row + 1u, p.kv_len);
    var m = NEG_BIG;
    var l = 0.0;
    for (var t0 = 0u; t0 < block_keys; t0 += BC) {
        let tile_len = min(BC, block_keys - t0);
        for (var e = lid; e < tile_len * D; e += BR) {
            let r = t0 + e / D;
            k_tile[e] = k[k_at(head, r) + e % D];
            v_tile[e] = v[v_at(head, r) + e % D];
        }
        workgroupBarrier();
        var s: array<f32, BC>;
        var tile_max = NEG_BIG;
        for (var j = 0u; j < tile_len; j++) {
            if (t0 + j < row_keys) {
                var dot = 0.0;
                for (var x = 0u; x < D; x++) {
                    dot += qr[x] * k_tile[j * D + x];
                }
                s[j] = p.scale * dot;
                tile_max = max(tile_max, s[j]);
            }
        }
        let new_m = max(m, tile_max);
        let correction = exp(m - new_m);
        l = l * correction;
        for (var x = 0u; x < D; x++) {
            acc[x] = acc[x] * correction;
        }
        for (var j = 0u; j < tile_len; j++) {
            if (t0 + j < row_keys) {
                let pj = exp(s[j] - new_m);
                l += pj;
                for (var x = 0u; x < D; x++) {
                    acc[x] += pj * v_tile[j * D + x];
                }
            }
        }
        m = new_m;
        workgroupBarrier();
    }
    if (row_ok) {
        let inv = 1.0 / l;
        let o_base = o_at(head, row);
        for (var x = 0u; x < D; x++) {
            out[o_base + x] = acc[x] * inv;
        }
        lse[head * p.q_len + row] = m + log(l);
    }
}
//#endif

//#if DQ
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read> d_out: array<f32>;
@group(0) @binding(5) var<storage, read> lse: array<f32>;
@group(0) @binding(6) var<storage, read> delta: array<f32>;
@group(0) @binding(7) var<storage, read_write> dq: array<f32>;

var<workgroup> k_tile: array<f32, BC * D>;
var<workgroup> v_tile: array<f32, BC * D>;

// dq_i = scale sum_j p_ij (dO_i . v_j - delta_i) k_j over the keys row i sees.
@compute @workgroup_size(BR)
fn attention_dq(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let blocks = (p.q_len + BR - 1u) / BR;
    let flat = wg.y * nwg.x + wg.x;
    let head = flat / blocks;
    if (head >= p.bh) { return; }
    let first_row = (flat % blocks) * BR;
    let i = first_row + lid;
    let row_ok = i < p.q_len;
    let row = min(i, p.q_len - 1u);
    let q_base = q_at(head, row);
    let o_base = o_at(head, row);
    var qr: array<f32, D>;
    var gr: array<f32, D>;
    var acc: array<f32, D>;
    for (var x = 0u; x < D; x++) {
        qr[x] = q[q_base + x];
        gr[x] = d_out[o_base + x];
        acc[x] = 0.0;
    }
    let row_lse = lse[head * p.q_len + row];
    let row_delta = delta[head * p.q_len + row];
    let row_keys = min(p.offset + row + 1u, p.kv_len);
    let last_row = min(first_row + BR, p.q_len) - 1u;
    let block_keys = min(p.offset + last_row + 1u, p.kv_len);
    for (var t0 = 0u; t0 < block_keys; t0 += BC) {
        let tile_len = min(BC, block_keys - t0);
        for (var e = lid; e < tile_len * D; e += BR) {
            let r = t0 + e / D;
            k_tile[e] = k[k_at(head, r) + e % D];
            v_tile[e] = v[v_at(head, r) + e % D];
        }
        workgroupBarrier();
        for (var j = 0u; j < tile_len; j++) {
            if (t0 + j < row_keys) {
                var qk = 0.0;
                var gv = 0.0;
                for (var x = 0u; x < D; x++) {
                    qk += qr[x] * k_tile[j * D + x];
                    gv += gr[x] * v_tile[j * D + x];
                }
                let pj = exp(p.scale * qk - row_lse);
                let ds = p.scale * pj * (gv - row_delta);
                for (var x = 0u; x < D; x++) {
                    acc[x] += ds * k_tile[j * D + x];
                }
            }
        }
        workgroupBarrier();
    }
    if (row_ok) {
        for (var x = 0u; x < D; x++) {
            dq[q_base + x] = acc[x];
        }
    }
}
//#endif

//#if DKV
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read> d_out: array<f32>;
@group(0) @binding(5) var<storage, read> lse: array<f32>;
@group(0) @binding(6) var<storage, read> delta: array<f32>;
// dk and dv may be one buffer (a packed gradient): they write disjoint rows.
@group(0) @binding(7) var<storage, read_write> dk: array<f32>;
@group(0) @binding(8) var<storage, read_write> dv: array<f32>;

var<workgroup> q_tile: array<f32, BC * D>;
var<workgroup> g_tile: array<f32, BC * D>;
var<workgroup> lse_tile: array<f32, BC>;
var<workgroup> delta_tile: array<f32, BC>;

// For key row j: dv_j = sum_i p_ij dO_i and dk_j = scale sum_i p_ij (dO_i . v_j - delta_i) q_i
// over the query rows that see it (i >= j - offset); query tiles stream through memory.
@compute @workgroup_size(BR)
fn attention_dkv(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let blocks = (p.kv_len + BR - 1u) / BR;
    let flat = wg.y * nwg.x + wg.x;
    let head = flat / blocks;
    if (head >= p.bh) { return; }
    let first_key = (flat % blocks) * BR;
    let j = first_key + lid;
    let key_ok = j < p.kv_len;
    let key = min(j, p.kv_len - 1u);
    let k_base = k_at(head, key);
    let v_base = v_at(head, key);
    var kr: array<f32, D>;
    var vr: array<f32, D>;
    var dk_acc: array<f32, D>;
    var dv_acc: array<f32, D>;
    for (var x = 0u; x < D; x++) {
        kr[x] = k[k_base + x];
        vr[x] = v[v_base + x];
        dk_acc[x] = 0.0;
        dv_acc[x] = 0.0;
    }
    // Query i sees key j iff j <= offset + i: the block's first key bounds the first query.
    var first_query = 0u;
    if (first_key > p.offset) { first_query = first_key - p.offset; }
    let lse_base = head * p.q_len;
    for (var t0 = first_query; t0 < p.q_len; t0 += BC) {
        let tile_len = min(BC, p.q_len - t0);
        for (var e = lid; e < tile_len * D; e += BR) {
            let r = t0 + e / D;
            q_tile[e] = q[q_at(head, r) + e % D];
            g_tile[e] = d_out[o_at(head, r) + e % D];
        }
        for (var e = lid; e < tile_len; e += BR) {
            lse_tile[e] = lse[lse_base + t0 + e];
            delta_tile[e] = delta[lse_base + t0 + e];
        }
        workgroupBarrier();
        for (var ii = 0u; ii < tile_len; ii++) {
            if (key <= p.offset + t0 + ii) {
                var qk = 0.0;
                var gv = 0.0;
                for (var x = 0u; x < D; x++) {
                    qk += q_tile[ii * D + x] * kr[x];
                    gv += g_tile[ii * D + x] * vr[x];
                }
                let pij = exp(p.scale * qk - lse_tile[ii]);
                let ds = p.scale * pij * (gv - delta_tile[ii]);
                for (var x = 0u; x < D; x++) {
                    dv_acc[x] += pij * g_tile[ii * D + x];
                    dk_acc[x] += ds * q_tile[ii * D + x];
                }
            }
        }
        workgroupBarrier();
    }
    if (key_ok) {
        for (var x = 0u; x < D; x++) {
            dk[k_base + x] = dk_acc[x];
            dv[v_base + x] = dv_acc[x];
        }
    }
}
//#endif
