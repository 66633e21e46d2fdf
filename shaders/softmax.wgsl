// Softmax or log-softmax of each row of [rows, cols], one 256-thread workgroup per row:
// a tree max (NaN ignored, as f32::max), a tree sum of exp(x - max), then the write.
// The flag LOG selects log-softmax. 2-D grid: row = wg.y * num_workgroups.x + wg.x.

const WG: u32 = 256u;
var<workgroup> partial: array<f32, WG>;

// Mirrored by SoftmaxParams in src/backend/gpu/params.rs; its test compares the layouts.
struct SoftmaxParams { rows: u32, cols: u32, pad0: u32, pad1: u32 }
@group(0) @binding(0) var<uniform> p: SoftmaxParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

fn tree_max(lid: u32, v: f32) -> f32 {
    partial[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (lid < s) {
            let o = partial[lid + s];
            if (o > partial[lid]) { partial[lid] = o; }
        }
        workgroupBarrier();
    }
    let r = partial[0];
    // Everyone has read the result before the scratch is reused.
    workgroupBarrier();
    return r;
}

fn tree_sum(lid: u32, v: f32) -> f32 {
    partial[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (lid < s) {
            partial[lid] = partial[lid] + partial[lid + s];
        }
        workgroupBarrier();
    }
    let r = partial[0];
    workgroupBarrier();
    return r;
}

@compute @workgroup_size(WG)
fn softmax_rows(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    var m = bitcast<f32>(0xff800000u);
    for (var j = lid; j < p.cols; j += WG) {
        let v = x[base + j];
        if (v > m) { m = v; }
    }
    m = tree_max(lid, m);
    var s = 0.0;
    for (var j = lid; j < p.cols; j += WG) {
        s += exp(x[base + j] - m);
    }
    s = tree_sum(lid, s);
//#if LOG
    let log_s = log(s);
    for (var j = lid; j < p.cols; j += WG) {
        out[base + j] = x[base + j] - m - log_s;
    }
//#else
    let inv = 1.0 / s;
    for (var j = lid; j < p.cols; j += WG) {
        out[base + j] = exp(x[base + j] - m) * inv;
    }
//#endif
}
