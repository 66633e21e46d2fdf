// Layer normalisation of each row of [rows, cols]: (x - mean) / sqrt(var + eps) * w + b,
// with the biased variance computed in a second pass over the row (as the CPU does),
// and its backward in two kernels:
//   BACKWARD_ROWS     one workgroup per row: xhat = (x - mean) rstd, dxhat = g w,
//                     dx = (dxhat - mean(dxhat) - xhat mean(dxhat xhat)) rstd, and the
//                     row's (mean, rstd) saved for the next kernel;
//   BACKWARD_COLUMNS  one thread per column: dw = sum_rows g xhat, db = sum_rows g.
// Row kernels use 256-thread workgroups, one per row; 2-D grid:
// row = wg.y * num_workgroups.x + wg.x. The column kernel's threads are flat indices
// over the same grid shape.

const WG: u32 = 256u;
var<workgroup> partial: array<f32, WG>;

// Mirrored by LayerNormParams in src/backend/gpu/params.rs; its test compares the layouts.
struct LayerNormParams { rows: u32, cols: u32, eps: f32, pad: u32 }
@group(0) @binding(0) var<uniform> p: LayerNormParams;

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

// Mean and 1 / sqrt(var + eps) of row `base..base + cols` of `x` (every thread gets both).
fn row_stats(lid: u32, base: u32) -> vec2<f32> {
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
    return vec2<f32>(mean, 1.0 / sqrt(tree_sum(lid, q) / n + p.eps));
}

//#if FORWARD
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG)
fn layer_norm_rows(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    let stats = row_stats(lid, base);
    for (var j = lid; j < p.cols; j += WG) {
        out[base + j] = (x[base + j] - stats.x) * stats.y * w[j] + b[j];
    }
}
//#endif

//#if BACKWARD_ROWS
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> g: array<f32>;
@group(0) @binding(4) var<storage, read_write> dx: array<f32>;
@group(0) @binding(5) var<storage, read_write> stats_out: array<f32>;

@compute @workgroup_size(WG)
fn layer_norm_backward_rows(@builtin(workgroup_id) wg: vec3<u32>,
                            @builtin(num_workgroups) nwg: vec3<u32>,
                            @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    let n = f32(p.cols);
    let stats = row_stats(lid, base);
    var sum_dxhat = 0.0;
    var sum_dxhat_xhat = 0.0;
    for (var j = lid; j < p.cols; j += WG) {
        let xhat = (x[base + j] - stats.x) * stats.y;
        let dxhat = g[base + j] * w[j];
        sum_dxhat += dxhat;
        sum_dxhat_xhat += dxhat * xhat;
    }
    let a = tree_sum(lid, sum_dxhat) / n;
    let c = tree_sum(lid, sum_dxhat_xhat) / n;
    for (var j = lid; j < p.cols; j += WG) {
        let xhat = (x[base + j] - stats.x) * stats.y;
        let dxhat = g[base + j] * w[j];
        dx[base + j] = (dxhat - a - xhat * c) * stats.y;
    }
    if (lid == 0u) {
        stats_out[2u * row] = stats.x;
        stats_out[2u * row + 1u] = stats.y;
    }
}
//#endif

//#if BACKWARD_COLUMNS
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> g: array<f32>;
@group(0) @binding(3) var<storage, read> stats: array<f32>;
@group(0) @binding(4) var<storage, read_write> dw: array<f32>;
@group(0) @binding(5) var<storage, read_write> db: array<f32>;

@compute @workgroup_size(WG)
fn layer_norm_backward_columns(@builtin(workgroup_id) wg: vec3<u32>,
                               @builtin(num_workgroups) nwg: vec3<u32>,
                               @builtin(local_invocation_index) lid: u32) {
    let col = (wg.y * nwg.x + wg.x) * WG + lid;
    if (col >= p.cols) { return; }
    var sw = 0.0;
    var sb = 0.0;
    for (var r = 0u; r < p.rows; r++) {
        let at = r * p.cols + col;
        let xhat = (x[at] - stats[2u * r]) * stats[2u * r + 1u];
        sw += g[at] * xhat;
        sb += g[at];
    }
    dw[col] = sw;
    db[col] = sb;
}
//#endif
