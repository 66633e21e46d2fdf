//! The GPU suite's figures, in one process on one adapter: the fp32 throughput of an FMA
//! loop, matmul GFLOP/s against it and against the adapter's published fp32 peak, fused
//! attention forward and backward, one CycleVAE and one behavior-transformer training step
//! (each beside the same step on 2 CPU threads, run in this process), and the generation
//! of 1,000 demonstrations.
//!
//! Run through `benches/gpu_suite.sh`, which first runs the kernel tests on the adapter.
//! Directly: `XEMBODY_DEVICE=gpu cargo bench --bench gpu_suite` (hardware), or with
//! `-- --shrink` on a software adapter (`XEMBODY_DEVICE=gpu-soft`), which cuts every size
//! so the suite itself is exercised on lavapipe in CI; shrunk figures measure nothing.
//!
//! Every time is the median of a few repetitions after a warm-up, synchronised by
//! reading one value back (so the queue has drained), and printed with its device.

use std::time::Instant;
use xembody::backend::gpu::measured_fp32_gflops;
use xembody::data::normalize::NormStats;
use xembody::data::{Embodiment, Trajectory, DT, HUMAN_DIM, ROBOT_DIM, STEPS};
use xembody::model::{
    BehaviorConfig, BehaviorTransformer, CycleVae, CycleVaeConfig, LossMode, Sampling,
};
use xembody::nn::Optimizer;
use xembody::rng::Rng;
use xembody::{Adam, AdamConfig, Device, Result, Tensor};

/// Published fp32 (non-tensor-core) peaks of known adapters, TFLOP/s, from NVIDIA's and
/// AMD's data sheets (boost clock). The first name fragment the adapter's name contains
/// wins, so the more specific fragments come first.
const KNOWN_PEAKS: [(&str, f64); 12] = [
    ("H100 PCIe", 51.2),
    ("H100", 66.9),
    ("H200", 66.9),
    ("A100", 19.5),
    ("L40S", 91.6),
    ("L40", 90.5),
    ("L4", 30.3),
    ("A10", 31.2),
    ("RTX 4090", 82.6),
    ("RTX 3090", 35.6),
    ("T4", 8.1),
    ("MI300X", 163.4),
];

/// The sizes of one run: full, or shrunk for a software adapter.
struct Sizes {
    /// Threads of the FMA loop (a full size fills any current GPU several times over).
    fma_threads: usize,
    /// Least seconds of one timed FMA-loop run.
    fma_seconds: f64,
    square: Vec<usize>,
    attention_times: Vec<usize>,
    cyclevae_batch: usize,
    behavior_batch: usize,
    behavior_frames: usize,
    demos: usize,
    demo_steps: usize,
    reps: usize,
    /// Run each figure once untimed first (shader compilation, pool warm-up).
    warm_up: bool,
}

impl Sizes {
    fn new(shrink: bool) -> Sizes {
        if shrink {
            Sizes {
                fma_threads: 16 * 1024,
                fma_seconds: 0.01,
                square: vec![64, 128, 256],
                attention_times: vec![16, 64],
                cyclevae_batch: 8,
                behavior_batch: 2,
                behavior_frames: 15,
                demos: 4,
                demo_steps: 8,
                reps: 1,
                warm_up: false,
            }
        } else {
            Sizes {
                fma_threads: 1 << 20,
                fma_seconds: 0.05,
                square: vec![1024, 2048, 4096],
                attention_times: vec![128, 1024],
                cyclevae_batch: 128,
                behavior_batch: 64,
                behavior_frames: STEPS - 1,
                demos: 1000,
                demo_steps: STEPS - 1,
                reps: 5,
                warm_up: true,
            }
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn randn(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| rng.normal() as f32 * 0.5).collect()
}

/// Waits for every queued kernel that `t` depends on by reading one value back.
fn sync(t: &Tensor) -> Result<()> {
    let flat = t.reshape(&[t.numel()])?;
    let _ = flat.narrow(0, 0, 1.min(t.numel()))?.to_vec()?;
    Ok(())
}

/// Median seconds of `f` over `sizes.reps` runs, after one untimed run when the sizes
/// ask for a warm-up.
fn time(sizes: &Sizes, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    if sizes.warm_up {
        f()?;
    }
    let reps = sizes.reps.max(1);
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let start = Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}

/// `x` with three significant digits (GFLOP/s range over five orders of magnitude).
fn three_digits(x: f64) -> String {
    let decimals = if x >= 100.0 {
        0
    } else if x >= 10.0 {
        1
    } else if x >= 1.0 {
        2
    } else {
        3
    };
    format!("{x:.decimals$}")
}

fn peak_tflops(adapter: &str) -> Option<f64> {
    KNOWN_PEAKS
        .iter()
        .find(|(name, _)| adapter.contains(name))
        .map(|&(_, p)| p)
}

/// GFLOP/s of `[m, k] @ [k, n]` on `dev` (eight products per timed run).
fn matmul_gflops(dev: &Device, (m, k, n): (usize, usize, usize), sizes: &Sizes) -> Result<f64> {
    let a = Tensor::from_vec(randn(m * k, 1), &[m, k], dev)?;
    let b = Tensor::from_vec(randn(k * n, 2), &[k, n], dev)?;
    const PER_RUN: usize = 8;
    let s = time(sizes, || {
        let mut last = None;
        for _ in 0..PER_RUN {
            last = Some(a.matmul(&b)?);
        }
        match last {
            Some(c) => sync(&c),
            None => Ok(()),
        }
    })?;
    Ok(2.0 * (m * n * k * PER_RUN) as f64 / s / 1e9)
}

/// The fp32 peaks a matmul figure is put against, TFLOP/s.
struct Peaks {
    /// The data sheet's, when the adapter is in [`KNOWN_PEAKS`].
    published: Option<f64>,
    /// The FMA loop's on this adapter (`measured_fp32_gflops`).
    measured: f64,
}

impl Peaks {
    /// ", x % of the published peak, y % of the measured" for `gflops`.
    fn shares(&self, gflops: f64) -> String {
        let published = self.published.map_or(String::new(), |p| {
            format!(
                ", {:.1} % of the {p} TFLOP/s fp32 peak",
                gflops / (p * 10.0)
            )
        });
        format!(
            "{published}, {:.1} % of the measured {} TFLOP/s",
            gflops / (self.measured * 10.0),
            three_digits(self.measured)
        )
    }
}

fn matmuls(dev: &Device, sizes: &Sizes, peaks: &Peaks) -> Result<()> {
    let percent = |g: f64| peaks.shares(g);
    for &n in &sizes.square {
        let g = matmul_gflops(dev, (n, n, n), sizes)?;
        println!("matmul {n}^3: {} GFLOP/s{}", three_digits(g), percent(g));
    }
    let rows = |full: usize| {
        if sizes.square[0] < 1024 {
            full / 16
        } else {
            full
        }
    };
    // The CycleVAE's first encoder layers at batch 128 and the behavior transformer's
    // tall products (batch 64 x 127 frames = 8128 rows) at d_model 128.
    for (what, shape) in [
        (
            "cyclevae human encoder in",
            (rows(128), HUMAN_DIM * STEPS, 256),
        ),
        (
            "cyclevae robot encoder in",
            (rows(128), ROBOT_DIM * STEPS, 256),
        ),
        ("cyclevae hidden", (rows(128), 256, 128)),
        ("behavior qkv", (rows(8128), 128, 384)),
        ("behavior mlp up", (rows(8128), 128, 512)),
        ("behavior mlp down", (rows(8128), 512, 128)),
    ] {
        let g = matmul_gflops(dev, shape, sizes)?;
        println!(
            "matmul {what} {}x{}x{}: {} GFLOP/s{}",
            shape.0,
            shape.1,
            shape.2,
            three_digits(g),
            percent(g)
        );
    }
    Ok(())
}

fn attention(dev: &Device, sizes: &Sizes) -> Result<()> {
    let (b, h, d) = (8, 4, 32);
    for &t in &sizes.attention_times {
        let n = b * h * t * d;
        let q = Tensor::var(randn(n, 3), &[b, h, t, d], dev)?;
        let k = Tensor::var(randn(n, 4), &[b, h, t, d], dev)?;
        let v = Tensor::var(randn(n, 5), &[b, h, t, d], dev)?;
        let w = Tensor::from_vec(randn(n, 6), &[b, h, t, d], dev)?;
        let scale = 1.0 / (d as f32).sqrt();
        let forward = time(sizes, || sync(&q.causal_attention(&k, &v, scale)?))?;
        let both = time(sizes, || {
            let out = q.causal_attention(&k, &v, scale)?;
            let grads = out.mul(&w)?.sum_all()?.backward()?;
            for x in [&q, &k, &v] {
                if let Some(g) = grads.get(x) {
                    sync(g)?;
                }
            }
            Ok(())
        })?;
        println!(
            "attention [{b}, {h}, {t}, {d}]: forward {:.3} ms, forward + backward {:.3} ms",
            forward * 1e3,
            both * 1e3
        );
    }
    Ok(())
}

fn unit(e: Embodiment) -> NormStats {
    NormStats {
        embodiment: e,
        mean: vec![0.0; e.dim()],
        std: vec![1.0; e.dim()],
    }
}

/// Median seconds of one CycleVAE training step (loss, backward, Adam) at `batch` + `batch`.
fn cyclevae_step(dev: &Device, batch: usize, sizes: &Sizes) -> Result<f64> {
    let model = CycleVae::new(
        CycleVaeConfig::default(),
        unit(Embodiment::Human),
        unit(Embodiment::Robot),
        1,
        dev,
    )?;
    let human = Tensor::from_vec(
        randn(batch * STEPS * HUMAN_DIM, 7),
        &[batch, STEPS * HUMAN_DIM],
        dev,
    )?;
    let robot = Tensor::from_vec(
        randn(batch * STEPS * ROBOT_DIM, 8),
        &[batch, STEPS * ROBOT_DIM],
        dev,
    )?;
    let mut adam = Adam::new(AdamConfig::adam(1e-4))?;
    let params = model.params();
    let mut i = 0u64;
    time(sizes, || {
        i += 1;
        let mode = LossMode::Sampled {
            seed: 1,
            offset: i * 8192,
        };
        let terms = model.loss_terms(&human, &robot, mode, 0.01)?;
        let grads = terms.total.backward()?;
        Optimizer::step(&mut adam, &params, &grads, 1e-4)?;
        sync(&params[0].get())
    })
}

/// Median seconds of one behavior-transformer training step at `batch` x `frames`.
fn behavior_step(dev: &Device, batch: usize, frames: usize, sizes: &Sizes) -> Result<f64> {
    let stats = unit(Embodiment::Human);
    let model = BehaviorTransformer::new(BehaviorConfig::default(), stats, 0, dev)?;
    let params = model.params();
    let mut adam = Adam::new(AdamConfig::adam(1e-4))?;
    let shape = [batch, frames, HUMAN_DIM];
    let x = Tensor::from_vec(randn(batch * frames * HUMAN_DIM, 9), &shape, dev)?;
    let y = Tensor::from_vec(randn(batch * frames * HUMAN_DIM, 10), &shape, dev)?;
    time(sizes, || {
        let loss = model.forward(&x)?.nll(&y)?;
        let grads = loss.backward()?;
        Optimizer::step(&mut adam, &params, &grads, 1e-4)?;
        sync(&params[0].get())
    })
}

/// Seconds to generate `n` demonstrations of `steps` steps from one-frame prefixes.
fn generation(dev: &Device, n: usize, steps: usize) -> Result<f64> {
    let stats = unit(Embodiment::Human);
    let model = BehaviorTransformer::new(BehaviorConfig::default(), stats, 0, dev)?;
    let prefixes: Vec<Trajectory> = (0..n)
        .map(|i| Trajectory::new(Embodiment::Human, DT, randn(HUMAN_DIM, 100 + i as u64)))
        .collect::<Result<_>>()?;
    // One run: at full size it is the longest figure of the suite.
    let start = Instant::now();
    let out = model.generate(&prefixes, steps, Sampling::Temperature(1.0), 0)?;
    let s = start.elapsed().as_secs_f64();
    assert_eq!(out.len(), n, "generated demonstrations");
    Ok(s)
}

/// `f` on a 2-thread CPU pool (the CI machine's size), for the ratios.
fn on_two_cpu_threads<T: Send>(f: impl FnOnce() -> T + Send) -> Option<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .ok()?;
    Some(pool.install(f))
}

fn main() -> Result<()> {
    let shrink = std::env::args().any(|a| a == "--shrink");
    let sizes = Sizes::new(shrink);
    let dev = Device::from_env()?;
    let Some(ctx) = dev.gpu_context() else {
        println!(
            "gpu suite: XEMBODY_DEVICE names no GPU ({}); set gpu, or gpu-soft with --shrink",
            dev.describe()
        );
        return Ok(());
    };
    let adapter = ctx.adapter_info().name.clone();
    let peak = peak_tflops(&adapter);
    println!(
        "adapter: {} ({:?}, {:?}); fp32 peak: {}",
        dev.describe(),
        ctx.adapter_info().device_type,
        ctx.adapter_info().backend,
        peak.map_or("not in the table".to_string(), |p| format!("{p} TFLOP/s"))
    );
    if shrink {
        println!(
            "shrunk sizes (--shrink): the figures below exercise the suite, they measure nothing"
        );
    }
    let start = Instant::now();
    let measured = measured_fp32_gflops(ctx, sizes.fma_threads, sizes.fma_seconds)? / 1e3;
    println!(
        "fp32 FMA loop ({} threads, shaders/fma_peak.wgsl): {} TFLOP/s{}",
        sizes.fma_threads,
        three_digits(measured),
        peak.map_or(String::new(), |p| format!(
            ", {:.1} % of the published peak",
            measured / p * 100.0
        ))
    );
    let peaks = Peaks {
        published: peak,
        measured,
    };
    matmuls(&dev, &sizes, &peaks)?;
    attention(&dev, &sizes)?;

    let b = sizes.cyclevae_batch;
    let gpu = cyclevae_step(&dev, b, &sizes)?;
    let cpu = on_two_cpu_threads(|| cyclevae_step(&Device::cpu(), b, &sizes)).transpose()?;
    println!(
        "cyclevae train step, batch {b} + {b}, default model: {:.1} ms on the GPU{}",
        gpu * 1e3,
        cpu.map_or(String::new(), |c| format!(
            ", {:.1} ms on 2 CPU threads ({:.1}x)",
            c * 1e3,
            c / gpu
        ))
    );

    let (bb, frames) = (sizes.behavior_batch, sizes.behavior_frames);
    let gpu = behavior_step(&dev, bb, frames, &sizes)?;
    let cpu =
        on_two_cpu_threads(|| behavior_step(&Device::cpu(), bb, frames, &sizes)).transpose()?;
    println!(
        "behavior train step, batch {bb} x {frames}, default model: {:.1} ms on the GPU{}",
        gpu * 1e3,
        cpu.map_or(String::new(), |c| format!(
            ", {:.1} ms on 2 CPU threads ({:.1}x)",
            c * 1e3,
            c / gpu
        ))
    );

    let s = generation(&dev, sizes.demos, sizes.demo_steps)?;
    println!(
        "generation: {} demos of {} steps in {s:.2} s ({:.0} demos/s)",
        sizes.demos,
        sizes.demo_steps + 1,
        sizes.demos as f64 / s
    );
    println!("figures took {:.0} s", start.elapsed().as_secs_f64());
    Ok(())
}
