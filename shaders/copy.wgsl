// Copies: a strided gather into a contiguous buffer (GATHER), and one block of a column
// concatenation (CAT). Binding 0 is the parameter block; 2-D grid as in elementwise.wgsl.

const WG: u32 = 256u;

fn flat_index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WG + lid;
}

//#if GATHER
// Up to 16 axes (merged by the launcher); source element strides, 0 = broadcast.
// Mirrored by GatherParams in src/backend/gpu/params.rs; its test compares the layouts.
struct GatherParams {
    len: u32, rank: u32, offset: u32, pad: u32,
    shape: array<vec4<u32>, 4>,
    strides: array<vec4<u32>, 4>,
}
@group(0) @binding(0) var<uniform> gp: GatherParams;
@group(0) @binding(1) var<storage, read> gx: array<f32>;
@group(0) @binding(2) var<storage, read_write> gout: array<f32>;

@compute @workgroup_size(WG)
fn gather(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = flat_index(wg, nwg, lid);
    if (i >= gp.len) { return; }
    var rem = i;
    var src = gp.offset;
    for (var d = i32(gp.rank) - 1; d >= 0; d--) {
        let q = u32(d) / 4u;
        let r = u32(d) % 4u;
        let dim = gp.shape[q][r];
        src += (rem % dim) * gp.strides[q][r];
        rem = rem / dim;
    }
    gout[i] = gx[src];
}
//#endif

//#if CAT
// Writes a [rows, cols] block at column col_offset of a [rows, total] output.
// Mirrored by CatParams in src/backend/gpu/params.rs; its test compares the layouts.
struct CatParams { rows: u32, cols: u32, total: u32, col_offset: u32 }
@group(0) @binding(0) var<uniform> cp: CatParams;
@group(0) @binding(1) var<storage, read> cx: array<f32>;
@group(0) @binding(2) var<storage, read_write> cout: array<f32>;

@compute @workgroup_size(WG)
fn cat_block(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = flat_index(wg, nwg, lid);
    if (i >= cp.rows * cp.cols) { return; }
    let r = i / cp.cols;
    let c = i % cp.cols;
    cout[r * cp.total + cp.col_offset + c] = cx[i];
}
//#endif
