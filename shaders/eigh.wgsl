// Batched symmetric eigen-decomposition by two-sided Jacobi in parallel (round-robin)
// order, one workgroup per matrix.
//
// Each round pairs the m = n rounded up to even indices into m/2 disjoint (p, q) pairs
// (the circle method of round-robin tournaments: index m-1 fixed, the rest rotating), so
// all m/2 rotations zeroing a_pq commute and run at once: one pass rotates column pairs
// (A J and V J), a second rotates row pairs (J^T (A J)). m - 1 rounds make a sweep that
// visits every pair once. A rotation is skipped when |a_pq| <= tol sqrt(|a_pp a_qq|)
// (relative accuracy, Demmel & Veselic 1992) or |a_pq| is below 1e-9 ||A||_F (rounding
// noise of zero eigenvalues); a sweep that rotates nothing marks the matrix converged.
// Pairs involving the padding index n (odd n) are skipped.
//
// Three kernels, so that no single dispatch runs long (GPU watchdogs, and lavapipe,
// abort dispatches of a second or so): INIT writes sym(A) and V = I to a global scratch
// [batch][A | V | converged flag | ||A||_F^2]; SWEEP (launched repeatedly by the host)
// runs up to p.sweeps sweeps on every matrix not yet converged; FINISH sorts eigenvalues
// ascending by rank (ties by index), permutes V's columns alike and writes the outputs.
// With the flag SHARED (n <= 32) SWEEP works on copies of A and V in workgroup memory
// (2 x 4 KiB); larger n (2 x 64 KiB at n = 128 exceeds the 16 KiB workgroup limit)
// work on the scratch in global memory directly.
// 2-D grid: matrix = wg.y * num_workgroups.x + wg.x.

const WG: u32 = 256u;
const MAX_PAIRS: u32 = 128u;

// Mirrored by EighParams in src/backend/gpu/params.rs; its test compares the layouts.
struct EighParams { batch: u32, n: u32, sweeps: u32, pad0: u32, tol: f32, pad1: f32, pad2: f32, pad3: f32 }
@group(0) @binding(0) var<uniform> p: EighParams;

fn stride_of(n: u32) -> u32 {
    return 2u * n * n + 2u;
}

//#if INIT
@group(0) @binding(1) var<storage, read> a_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> scratch: array<f32>;
var<workgroup> red: array<f32, WG>;

@compute @workgroup_size(WG)
fn eigh_init(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let mat = wg.y * nwg.x + wg.x;
    if (mat >= p.batch) { return; }
    let n = p.n;
    let nn = n * n;
    let base = mat * stride_of(n);
    var part = 0.0;
    for (var e = lid; e < nn; e += WG) {
        let i = e / n;
        let j = e % n;
        let x = 0.5 * (a_in[mat * nn + i * n + j] + a_in[mat * nn + j * n + i]);
        scratch[base + e] = x;
        scratch[base + nn + e] = select(0.0, 1.0, i == j);
        part += x * x;
    }
    red[lid] = part;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (lid < s) {
            red[lid] = red[lid] + red[lid + s];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        scratch[base + 2u * nn] = 0.0;
        scratch[base + 2u * nn + 1u] = red[0];
    }
}
//#endif

//#if SWEEP
@group(0) @binding(1) var<storage, read_write> scratch: array<f32>;
var<workgroup> pairs: array<vec2<u32>, MAX_PAIRS>;
var<workgroup> rot: array<vec2<f32>, MAX_PAIRS>;
var<workgroup> stop: u32;
var<workgroup> rotated: atomic<u32>;

//#if SHARED
const SHARED_N: u32 = 32u;
var<workgroup> sa: array<f32, SHARED_N * SHARED_N>;
var<workgroup> sv: array<f32, SHARED_N * SHARED_N>;
fn a_get(base: u32, i: u32) -> f32 { return sa[i]; }
fn a_set(base: u32, i: u32, x: f32) { sa[i] = x; }
fn v_get(base: u32, i: u32) -> f32 { return sv[i]; }
fn v_set(base: u32, i: u32, x: f32) { sv[i] = x; }
//#else
fn a_get(base: u32, i: u32) -> f32 { return scratch[base + i]; }
fn a_set(base: u32, i: u32, x: f32) { scratch[base + i] = x; }
fn v_get(base: u32, i: u32) -> f32 { return scratch[base + p.n * p.n + i]; }
fn v_set(base: u32, i: u32, x: f32) { scratch[base + p.n * p.n + i] = x; }
//#endif

// Pair k of round r among m (even) indices, as (smaller, larger).
fn pair_of(r: u32, k: u32, m: u32) -> vec2<u32> {
    var x: u32;
    var y: u32;
    if (k == 0u) {
        x = m - 1u;
        y = r;
    } else {
        x = (r + k) % (m - 1u);
        y = (r + m - 1u - k) % (m - 1u);
    }
    return vec2<u32>(min(x, y), max(x, y));
}

@compute @workgroup_size(WG)
fn eigh_sweep(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let mat = wg.y * nwg.x + wg.x;
    if (mat >= p.batch) { return; }
    let n = p.n;
    let nn = n * n;
    let base = mat * stride_of(n);
    if (lid == 0u) {
        stop = select(0u, 1u, scratch[base + 2u * nn] != 0.0);
    }
    if (workgroupUniformLoad(&stop) != 0u) {
        return;
    }
    let abs_floor = 1e-9 * sqrt(scratch[base + 2u * nn + 1u]);
//#if SHARED
    for (var e = lid; e < nn; e += WG) {
        sa[e] = scratch[base + e];
        sv[e] = scratch[base + nn + e];
    }
    workgroupBarrier();
//#endif
    let m = n + (n & 1u);
    let npairs = m / 2u;
    var converged = false;
    for (var sweep = 0u; sweep < p.sweeps; sweep++) {
        if (lid == 0u) {
            atomicStore(&rotated, 0u);
        }
        workgroupBarrier();
        for (var r = 0u; r + 1u < m; r++) {
            for (var k = lid; k < npairs; k += WG) {
                let pq = pair_of(r, k, m);
                pairs[k] = pq;
                var cs = vec2<f32>(1.0, 0.0);
                if (pq.y < n) {
                    let apq = a_get(base, pq.x * n + pq.y);
                    let app = a_get(base, pq.x * n + pq.x);
                    let aqq = a_get(base, pq.y * n + pq.y);
                    if (abs(apq) > max(p.tol * sqrt(abs(app) * abs(aqq)), abs_floor)) {
                        atomicStore(&rotated, 1u);
                        let tau = (aqq - app) / (2.0 * apq);
                        let t = select(-1.0, 1.0, tau >= 0.0) / (abs(tau) + sqrt(1.0 + tau * tau));
                        let c0 = 1.0 / sqrt(1.0 + t * t);
                        let s0 = t * c0;
                        // One Newton step on c^2 + s^2 = 1 with * and + only: GPU sqrt and
                        // division may be a few ulps off, and rotations that are not
                        // orthogonal to f32 rounding make V drift over thousands of them.
                        let fix = 1.5 - 0.5 * (c0 * c0 + s0 * s0);
                        cs = vec2<f32>(c0 * fix, s0 * fix);
                    }
                }
                rot[k] = cs;
            }
            workgroupBarrier();
            // Columns: A J and V J.
            for (var e = lid; e < n * npairs; e += WG) {
                let row = e / npairs;
                let k = e % npairs;
                let pq = pairs[k];
                if (pq.y < n) {
                    let cs = rot[k];
                    let ip = row * n + pq.x;
                    let iq = row * n + pq.y;
                    let ap = a_get(base, ip);
                    let aq = a_get(base, iq);
                    a_set(base, ip, cs.x * ap - cs.y * aq);
                    a_set(base, iq, cs.y * ap + cs.x * aq);
                    let vp = v_get(base, ip);
                    let vq = v_get(base, iq);
                    v_set(base, ip, cs.x * vp - cs.y * vq);
                    v_set(base, iq, cs.y * vp + cs.x * vq);
                }
            }
            storageBarrier();
            workgroupBarrier();
            // Rows: J^T (A J).
            for (var e = lid; e < npairs * n; e += WG) {
                let k = e / n;
                let col = e % n;
                let pq = pairs[k];
                if (pq.y < n) {
                    let cs = rot[k];
                    let ip = pq.x * n + col;
                    let iq = pq.y * n + col;
                    let ap = a_get(base, ip);
                    let aq = a_get(base, iq);
                    a_set(base, ip, cs.x * ap - cs.y * aq);
                    a_set(base, iq, cs.y * ap + cs.x * aq);
                }
            }
            storageBarrier();
            workgroupBarrier();
            for (var k = lid; k < npairs; k += WG) {
                let pq = pairs[k];
                if (pq.y < n && rot[k].y != 0.0) {
                    a_set(base, pq.x * n + pq.y, 0.0);
                    a_set(base, pq.y * n + pq.x, 0.0);
                }
            }
            storageBarrier();
            workgroupBarrier();
        }
        if (lid == 0u) {
            stop = select(0u, 1u, atomicLoad(&rotated) == 0u);
        }
        if (workgroupUniformLoad(&stop) != 0u) {
            converged = true;
            break;
        }
    }
//#if SHARED
    for (var e = lid; e < nn; e += WG) {
        scratch[base + e] = sa[e];
        scratch[base + nn + e] = sv[e];
    }
//#endif
    if (lid == 0u && converged) {
        scratch[base + 2u * nn] = 1.0;
    }
}
//#endif

//#if FINISH
@group(0) @binding(1) var<storage, read> scratch: array<f32>;
@group(0) @binding(2) var<storage, read_write> w_out: array<f32>;
@group(0) @binding(3) var<storage, read_write> v_out: array<f32>;

// Eigenvalue i goes to position #{j : l_j < l_i, or l_j == l_i and j < i}.
@compute @workgroup_size(WG)
fn eigh_finish(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let mat = wg.y * nwg.x + wg.x;
    if (mat >= p.batch) { return; }
    let n = p.n;
    let nn = n * n;
    let base = mat * stride_of(n);
    for (var i = lid; i < n; i += WG) {
        let li = scratch[base + i * n + i];
        var rank = 0u;
        for (var j = 0u; j < n; j++) {
            let lj = scratch[base + j * n + j];
            if (lj < li || (lj == li && j < i)) {
                rank++;
            }
        }
        w_out[mat * n + rank] = li;
        for (var row = 0u; row < n; row++) {
            v_out[mat * nn + row * n + rank] = scratch[base + nn + row * n + i];
        }
    }
}
//#endif
