// Layer normalisation of each row of [rows, cols]: (x - mean) / sqrt(var + eps) * w + b,
// with the biased variance computed in a second pass over the row (as the CPU does).
// One 256-thread workgroup per row; 2-D grid: row = wg.y * num_workgroups.x + wg.x.

const WG: u32 = 256u;
var<workgroup> partial: array<f32, WG>;

// Mirrored by LayerNormParams in src/backend/gpu/params.rs; its test compares the layouts.
struct LayerNormParams { rows: u32, cols: u32, eps: f32, pad: u32 }
@group(0) @binding(0) var<uniform> p: LayerNormParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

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
    // Everyone has read the result before the scratch is reused.
    workgroupBarrier();
    return r;
}

@compute @workgroup_size(WG)
fn layer_norm_rows(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    let n = f32(p.cols);
    var s = 0.0;
    for (var j = lid; j < p.cols; j += WG) {
        s += x[base + j];
    }
    let mean = tree_sum(lid, s) / n;
    var q = 0.0;
    for (var j = lid; j < p.cols; j += WG) {
        let d = x[base + j] - mean;
        q += d * d;
    }
    let inv_std = 1.0 / sqrt(tree_sum(lid, q) / n + p.eps);
    for (var j = lid; j < p.cols; j += WG) {
        out[base + j] = (x[base + j] - mean) * inv_std * w[j] + b[j];
    }
}
