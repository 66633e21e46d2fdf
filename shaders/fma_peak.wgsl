// The adapter's fp32 FMA throughput, measured: each thread runs `rounds` rounds of eight
// steps of four independent vec4 chains (128 fused multiply-adds per round, unrolled so
// loop control is a small share), x = fma(x, a, b) with a and b read from the uniform
// so nothing folds, and stores the sum of its chains so nothing is dead.
// With a = b = 1 every lane counts up by one per step, so (exact while below 2^24) a
// thread's sum is the sum of its starting values plus 128 * rounds (the kernel test).
// 2-D grid: thread = (wg.y * num_workgroups.x + wg.x) * WG + local index.

const WG: u32 = 256u;

// Mirrored by FmaPeakParams in src/backend/gpu/params.rs; its test compares the layouts.
struct FmaPeakParams {
    threads: u32, rounds: u32, a: f32, b: f32,
}
@group(0) @binding(0) var<uniform> p: FmaPeakParams;
@group(0) @binding(1) var<storage, read_write> sums: array<f32>;

@compute @workgroup_size(WG)
fn fma_peak(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
            @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * WG + lid;
    if (i >= p.threads) { return; }
    // Starting values 0..79, different per thread so no two threads are provably equal.
    let s = f32(i % 64u);
    var x0 = vec4<f32>(s, s + 1.0, s + 2.0, s + 3.0);
    var x1 = x0 + 4.0;
    var x2 = x0 + 8.0;
    var x3 = x0 + 12.0;
    let a = vec4<f32>(p.a);
    let b = vec4<f32>(p.b);
    for (var r = 0u; r < p.rounds; r++) {
        for (var step = 0u; step < 8u; step++) {
            x0 = fma(x0, a, b);
            x1 = fma(x1, a, b);
            x2 = fma(x2, a, b);
            x3 = fma(x3, a, b);
        }
    }
    let t = x0 + x1 + x2 + x3;
    sums[i] = t.x + t.y + t.z + t.w;
}
