// One fused Adam/AdamW update of a parameter tensor, one thread per element, mirroring
// adam_element in src/backend/cpu/adam.rs:
//   g' = g (+ wd p unless decoupled); m' = b1 m + (1 - b1) g'; v' = b2 v + (1 - b2) g'^2
//   p' = p (- lr wd p if decoupled) - lr (m' / bc1) / (sqrt(v' / bc2) + eps)
// 2-D grid: element = (wg.y * num_workgroups.x + wg.x) * WG + local index.

const WG: u32 = 256u;

// Mirrored by AdamParams in src/backend/gpu/params.rs; its test compares the layouts.
struct AdamParams {
    len: u32, decoupled: u32, pad0: u32, pad1: u32,
    lr: f32, beta1: f32, beta2: f32, eps: f32,
    weight_decay: f32, bias_correction1: f32, bias_correction2: f32, pad2: f32,
}
@group(0) @binding(0) var<uniform> p: AdamParams;
@group(0) @binding(1) var<storage, read> param: array<f32>;
@group(0) @binding(2) var<storage, read> grad: array<f32>;
@group(0) @binding(3) var<storage, read> m_in: array<f32>;
@group(0) @binding(4) var<storage, read> v_in: array<f32>;
@group(0) @binding(5) var<storage, read_write> param_out: array<f32>;
@group(0) @binding(6) var<storage, read_write> m_out: array<f32>;
@group(0) @binding(7) var<storage, read_write> v_out: array<f32>;

@compute @workgroup_size(WG)
fn adam_step(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * WG + lid;
    if (i >= p.len) { return; }
    var w = param[i];
    var g = grad[i];
    if (p.decoupled == 0u) {
        g = g + p.weight_decay * w;
    }
    let m = p.beta1 * m_in[i] + (1.0 - p.beta1) * g;
    let v = p.beta2 * v_in[i] + (1.0 - p.beta2) * g * g;
    let m_hat = m / p.bias_correction1;
    let v_hat = v / p.bias_correction2;
    if (p.decoupled != 0u) {
        w = w - p.lr * p.weight_decay * w;
    }
    param_out[i] = w - p.lr * m_hat / (sqrt(v_hat) + p.eps);
    m_out[i] = m;
    v_out[i] = v;
}
