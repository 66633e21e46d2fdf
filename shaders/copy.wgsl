// Copies: a strided gather into a contiguous buffer (GATHER), and a block of rows written
// or added into a buffer in place (BLOCK: concatenation, KV-cache appends, running sums). Binding 0 is the parameter block; 2-D grid as in elementwise.wgsl.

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

//#if BLOCK
// A [rows, cols] block from src (row stride src_stride from src_offset) written into dst
// (row stride dst_stride from dst_offset), replacing (or, with ADD, added onto) dst.
// Mirrored by BlockParams in src/backend/gpu/params.rs; its test compares the layouts.
struct BlockParams {
    rows: u32, cols: u32, src_offset: u32, src_stride: u32,
    dst_offset: u32, dst_stride: u32, pad0: u32, pad1: u32,
}
@group(0) @binding(0) var<uniform> bp: BlockParams;
@group(0) @binding(1) var<storage, read> bsrc: array<f32>;
@group(0) @binding(2) var<storage, read_write> bdst: array<f32>;

@compute @workgroup_size(WG)
fn copy_block(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = flat_index(wg, nwg, lid);
    if (i >= bp.rows * bp.cols) { return; }
    let r = i / bp.cols;
    let c = i % bp.cols;
    let at = bp.dst_offset + r * bp.dst_stride + c;
    let value = bsrc[bp.src_offset + r * bp.src_stride + c];
//#if ADD
    bdst[at] = bdst[at] + value;
//#else
    bdst[at] = value;
//#endif
}
//#endif
