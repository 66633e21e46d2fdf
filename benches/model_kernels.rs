//! The model kernels on every device present: fused causal attention against the naive
//! materialised version (time and memory high-water mark) at time 128 and 1024, batched
//! eigh at n = 8, 32 and 128, Philox sampling throughput, the fused Adam step, and the
//! element-wise ops (unary maps, dense and broadcast binary ops).
//!
//! cargo bench --bench model_kernels   (XEMBODY_BENCH_DEVICES=cpu or gpu for one device;
//! XEMBODY_BENCH_KERNELS=attention,eigh,sampling,adam,elementwise for some sections)
//!
//! CPU memory is measured with a counting global allocator (peak bytes allocated during
//! the call above what was live before it). For the GPU the figure is computed from the
//! tensors each version creates (the buffer pool hides allocations from the host).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;
use xembody::{Device, Result, Tensor};

/// System allocator that tracks live and peak bytes.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to `System` with the caller's layout; the counters are
// plain atomics and never affect the returned memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(live, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Peak host bytes allocated while `f` runs, above the live bytes at its start.
fn peak_bytes<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let out = f();
    (out, PEAK.load(Ordering::Relaxed).saturating_sub(base))
}

/// Median seconds of `reps` runs of `f` after one warm-up (`f` must read its result back,
/// so GPU work is included).
fn time(reps: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f().map(|_| s.elapsed().as_secs_f64())
        })
        .collect::<Result<_>>()?;
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut r = xembody::rng::Rng::new(seed);
    (0..n).map(|_| r.range(-1.0, 1.0) as f32).collect()
}

/// softmax(q k^T scale + mask) v with the scores materialised.
fn naive_attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: &Tensor,
    scale: f32,
) -> Result<Tensor> {
    q.matmul_ex(k, false, true)?
        .mul_scalar(scale)?
        .add(mask)?
        .softmax()?
        .matmul(v)
}

fn causal_mask(t: usize, dev: &Device) -> Result<Tensor> {
    let mut m = vec![0.0f32; t * t];
    for i in 0..t {
        for j in i + 1..t {
            m[i * t + j] = -1e9;
        }
    }
    Tensor::from_vec(m, &[t, t], dev)
}

fn mib(bytes: usize) -> f64 {
    bytes as f64 / (1024.0 * 1024.0)
}

fn bench_attention(dev: &Device, label: &str) -> Result<()> {
    let (b, h, d) = (2, 4, 32);
    for t in [128usize, 1024] {
        let shape = [b, h, t, d];
        let n = b * h * t * d;
        let scale = 1.0 / (d as f32).sqrt();
        let vars: Vec<Tensor> = (0..3)
            .map(|i| Tensor::var(random(n, 10 + i), &shape, dev))
            .collect::<Result<_>>()?;
        let w = Tensor::from_vec(random(n, 20), &shape, dev)?;
        let mask = causal_mask(t, dev)?;
        let reps = if t <= 128 { 10 } else { 3 };
        let fused_fwd = |_: ()| -> Result<()> {
            vars[0]
                .detach()
                .causal_attention(&vars[1].detach(), &vars[2].detach(), scale)?
                .to_vec()?;
            Ok(())
        };
        let naive_fwd = |_: ()| -> Result<()> {
            naive_attention(
                &vars[0].detach(),
                &vars[1].detach(),
                &vars[2].detach(),
                &mask,
                scale,
            )?
            .to_vec()?;
            Ok(())
        };
        let fused_step = |_: ()| -> Result<()> {
            let out = vars[0].causal_attention(&vars[1], &vars[2], scale)?;
            let g = out.mul(&w)?.sum_all()?.backward()?;
            for v in &vars {
                if let Some(x) = g.get(v) {
                    x.to_vec()?;
                }
            }
            Ok(())
        };
        let naive_step = |_: ()| -> Result<()> {
            let out = naive_attention(&vars[0], &vars[1], &vars[2], &mask, scale)?;
            let g = out.mul(&w)?.sum_all()?.backward()?;
            for v in &vars {
                if let Some(x) = g.get(v) {
                    x.to_vec()?;
                }
            }
            Ok(())
        };
        let tf = time(reps, || fused_fwd(()))?;
        let tn = time(reps, || naive_fwd(()))?;
        let tfs = time(reps, || fused_step(()))?;
        let tns = time(reps, || naive_step(()))?;
        let (mf, mn, mfs, mns) = if dev.is_cpu() {
            (
                peak_bytes(|| fused_fwd(())).1,
                peak_bytes(|| naive_fwd(())).1,
                peak_bytes(|| fused_step(())).1,
                peak_bytes(|| naive_step(())).1,
            )
        } else {
            // Tensors each version creates (4 bytes per value): fused forward makes out +
            // lse; naive makes scores, scaled, masked, probabilities and out.
            let rows = b * h * t;
            let scores = b * h * t * t;
            (
                4 * (n + rows),
                4 * (4 * scores + n),
                4 * (n + rows + 2 * n + rows + 3 * n),
                4 * (4 * scores + n + 4 * scores + 4 * n),
            )
        };
        let how = if dev.is_cpu() {
            "measured"
        } else {
            "from tensor sizes"
        };
        println!(
            "[{label}] attention [b {b}, h {h}, t {t}, d {d}] forward: fused {:.2} ms, naive {:.2} ms ({:.1}x); forward+backward: fused {:.2} ms, naive {:.2} ms ({:.1}x)",
            tf * 1e3, tn * 1e3, tn / tf, tfs * 1e3, tns * 1e3, tns / tfs
        );
        println!(
            "[{label}] attention t {t} memory high-water ({how}): forward fused {:.2} MiB vs naive {:.2} MiB; forward+backward fused {:.2} MiB vs naive {:.2} MiB",
            mib(mf), mib(mn), mib(mfs), mib(mns)
        );
    }
    Ok(())
}

fn spd_batch(batch: usize, n: usize, seed: u64) -> Vec<f32> {
    // B B^T / n + I: symmetric positive definite with a spread spectrum.
    let b = random(batch * n * n, seed);
    let mut a = vec![0.0f32; batch * n * n];
    for m in 0..batch {
        let bm = &b[m * n * n..(m + 1) * n * n];
        for i in 0..n {
            for j in 0..n {
                let s: f32 = (0..n).map(|k| bm[i * n + k] * bm[j * n + k]).sum();
                a[m * n * n + i * n + j] = s / n as f32 + if i == j { 1.0 } else { 0.0 };
            }
        }
    }
    a
}

fn bench_eigh(dev: &Device, label: &str) -> Result<()> {
    for (n, batch) in [(8usize, 64usize), (32, 64), (128, 8)] {
        let a = Tensor::from_vec(spd_batch(batch, n, 30 + n as u64), &[batch, n, n], dev)?;
        let reps = if n >= 128 { 2 } else { 5 };
        let t = time(reps, || {
            let (l, v) = a.eigh()?;
            l.to_vec()?;
            v.to_vec()?;
            Ok(())
        })?;
        println!(
            "[{label}] eigh batch {batch} x [{n}, {n}]: {:.2} ms ({:.3} ms per matrix)",
            t * 1e3,
            t * 1e3 / batch as f64
        );
    }
    Ok(())
}

fn bench_sampling(dev: &Device, label: &str) -> Result<()> {
    let n = 1 << 22;
    let t = time(5, || {
        Tensor::randn(&[n], 7, 1, dev)?.to_vec()?;
        Ok(())
    })?;
    let mu = Tensor::from_vec(random(n, 40), &[n], dev)?;
    let lv = Tensor::from_vec(random(n, 41), &[n], dev)?;
    let tr = time(5, || {
        Tensor::reparameterize(&mu, &lv, 7, 1)?.to_vec()?;
        Ok(())
    })?;
    println!(
        "[{label}] randn {n} values: {:.2} ms ({:.1} M normals/s, incl. read-back); reparameterize: {:.2} ms ({:.1} M/s)",
        t * 1e3,
        n as f64 / t / 1e6,
        tr * 1e3,
        n as f64 / tr / 1e6
    );
    Ok(())
}

fn bench_adam(dev: &Device, label: &str) -> Result<()> {
    let n = 1 << 20;
    let p = Tensor::from_vec(random(n, 50), &[n], dev)?;
    let g = Tensor::from_vec(random(n, 51), &[n], dev)?;
    let m = Tensor::from_vec(random(n, 52), &[n], dev)?;
    let v = m.abs()?;
    let t = time(5, || {
        let (np, _, _) = Tensor::adam_step(&p, &g, m.clone(), v.clone(), &adam_spec())?;
        np.to_vec()?;
        Ok(())
    })?;
    println!(
        "[{label}] adam_step on {n} parameters: {:.2} ms ({:.0} M params/s, incl. read-back)",
        t * 1e3,
        n as f64 / t / 1e6
    );
    Ok(())
}

fn adam_spec() -> xembody::backend::AdamStepSpec {
    xembody::backend::AdamStepSpec {
        lr: 1e-3,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.01,
        decoupled: true,
        bias_correction1: 0.1,
        bias_correction2: 0.001,
    }
}

/// Element-wise ops at 2^20 values: the unary maps one by one, then binary ops dense and
/// through the broadcast row paths (a bias row, a per-row scale).
fn bench_elementwise(dev: &Device, label: &str) -> Result<()> {
    let (rows, cols) = (2048, 512);
    let n = rows * cols;
    let x = Tensor::from_vec(random(n, 60), &[rows, cols], dev)?;
    let pos = x.abs()?.add_scalar(0.1)?;
    let y = Tensor::from_vec(random(n, 61), &[rows, cols], dev)?;
    let bias = Tensor::from_vec(random(cols, 62), &[cols], dev)?;
    let scale = Tensor::from_vec(random(rows, 63), &[rows, 1], dev)?;
    let xv = Tensor::var(random(n, 60), &[rows, cols], dev)?;
    let gpu = matches!(dev, Device::Gpu(_));
    // The CPU result is complete on return; the GPU's is read back so its work counts.
    let finish = |t: Tensor| -> Result<()> {
        if gpu {
            t.to_vec()?;
        }
        Ok(())
    };
    type Case<'a> = (&'a str, Box<dyn Fn() -> Result<Tensor> + 'a>);
    let cases: Vec<Case> = vec![
        ("exp", Box::new(|| x.exp())),
        ("log", Box::new(|| pos.log())),
        ("tanh", Box::new(|| x.tanh())),
        ("sigmoid", Box::new(|| x.sigmoid())),
        ("relu", Box::new(|| x.relu())),
        ("gelu", Box::new(|| x.gelu())),
        ("powf 2.5", Box::new(|| pos.powf(2.5))),
        ("mul_scalar", Box::new(|| x.mul_scalar(0.5))),
        ("add", Box::new(|| x.add(&y))),
        ("mul", Box::new(|| x.mul(&y))),
        ("div", Box::new(|| x.div(&pos))),
        ("maximum", Box::new(|| x.maximum(&y))),
        ("add bias row", Box::new(|| x.add(&bias))),
        ("mul row scale", Box::new(|| x.mul(&scale))),
        // GELU, a sum and the backward (ones, broadcast, the fused GELU derivative).
        (
            "gelu fwd+bwd",
            Box::new(|| {
                let mut grads = xv.gelu()?.sum_all()?.backward()?;
                grads
                    .remove(&xv)
                    .ok_or_else(|| xembody::Error::invalid("bench", "no gradient"))
            }),
        ),
    ];
    let mut line = format!("[{label}] element-wise on {n} values, ms:");
    for (name, f) in &cases {
        let t = time(15, || finish(f()?))?;
        line.push_str(&format!(" {name} {:.3};", t * 1e3));
    }
    println!("{line}");
    Ok(())
}

fn main() -> Result<()> {
    let which = std::env::var("XEMBODY_BENCH_DEVICES").unwrap_or_else(|_| "all".into());
    let mut devices = Vec::new();
    if which != "gpu" {
        devices.push(Device::cpu());
    }
    if which != "cpu" {
        match Device::gpu_soft() {
            Ok(d) => devices.push(d),
            Err(e) => println!("no wgpu device: {e}"),
        }
    }
    let sections = std::env::var("XEMBODY_BENCH_KERNELS")
        .unwrap_or_else(|_| "attention,eigh,sampling,adam,elementwise".into());
    let on = |name: &str| sections.split(',').any(|s| s.trim() == name);
    for dev in &devices {
        let label = dev.describe();
        if on("attention") {
            bench_attention(dev, &label)?;
        }
        if on("eigh") {
            bench_eigh(dev, &label)?;
        }
        if on("sampling") {
            bench_sampling(dev, &label)?;
        }
        if on("adam") {
            bench_adam(dev, &label)?;
        }
        if on("elementwise") {
            bench_elementwise(dev, &label)?;
        }
    }
    Ok(())
}
