// Reductions of the middle axis of a contiguous [outer, len, inner] array to [outer, inner].
//
// ROWS (inner == 1): one 256-thread workgroup per segment of a row (segs segments of
// seg_len elements; the launcher uses several only for long rows and then reduces the
// [outer, segs] partials again); each thread folds a strided slice of the segment, then a
// tree in workgroup memory combines the partials.
// COLS (inner > 1): a workgroup covers CX consecutive outputs of one outer index; its CY
// thread rows fold interleaved slices of the reduced axis (reads stay coalesced along
// inner) and a tree over CY combines them.
// init(op) and combine(op, acc, x) are generated from ReduceOp (src/backend/ops.rs) and
// prepended (src/backend/gpu/op_wgsl.rs); max and min propagate NaN like the CPU.

// Mirrored by ReduceParams in src/backend/gpu/params.rs; its test compares the layouts.
struct ReduceParams { outer: u32, len: u32, inner: u32, op: u32, seg_len: u32, segs: u32, pad0: u32, pad1: u32 }
@group(0) @binding(0) var<uniform> p: ReduceParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

//#if ROWS
const WG: u32 = 256u;
var<workgroup> partial: array<f32, WG>;

@compute @workgroup_size(WG)
fn reduce_rows(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let id = wg.y * nwg.x + wg.x;
    if (id >= p.outer * p.segs) { return; }
    let row = id / p.segs;
    let start = (id % p.segs) * p.seg_len;
    let end = min(start + p.seg_len, p.len);
    let base = row * p.len;
    var acc = init(p.op);
    for (var j = start + lid; j < end; j += WG) {
        acc = combine(p.op, acc, x[base + j]);
    }
    partial[lid] = acc;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (lid < s) {
            partial[lid] = combine(p.op, partial[lid], partial[lid + s]);
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        out[id] = partial[0];
    }
}
//#endif

//#if COLS
const CX: u32 = 32u;
const CY: u32 = 8u;
var<workgroup> partial: array<f32, 256>;

@compute @workgroup_size(CX, CY, 1)
fn reduce_cols(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_id) lid: vec3<u32>) {
    let tiles = (p.inner + CX - 1u) / CX;
    let id = wg.y * nwg.x + wg.x;
    if (id >= p.outer * tiles) { return; }
    let o = id / tiles;
    let col = (id % tiles) * CX + lid.x;
    var acc = init(p.op);
    if (col < p.inner) {
        for (var r = lid.y; r < p.len; r += CY) {
            acc = combine(p.op, acc, x[(o * p.len + r) * p.inner + col]);
        }
    }
    let slot = lid.y * CX + lid.x;
    partial[slot] = acc;
    workgroupBarrier();
    for (var s = CY / 2u; s > 0u; s = s / 2u) {
        if (lid.y < s) {
            partial[slot] = combine(p.op, partial[slot], partial[slot + s * CX]);
        }
        workgroupBarrier();
    }
    if (lid.y == 0u && col < p.inner) {
        out[o * p.inner + col] = partial[lid.x];
    }
}
//#endif
