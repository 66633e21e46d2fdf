//! One full CycleVAE training step (forward, backward, Adam) at batch 128 human + 128
//! robot with the default architecture, on the CPU and on the wgpu device when present:
//! median milliseconds and achieved GFLOP/s (matmul FLOPs counted analytically).
//!
//! cargo bench --bench cyclevae_step (XEMBODY_BENCH_THREADS=2 runs only 2 threads;
//! XEMBODY_BENCH_DEVICES=cpu skips the wgpu device; XEMBODY_BENCH_REPS=30 times 30 CPU
//! steps instead of 7, so a profile of the run is mostly steady-state steps)

use std::time::Instant;
use xembody::data::normalize::NormStats;
use xembody::data::{Embodiment, HUMAN_DIM, ROBOT_DIM, STEPS};
use xembody::model::{CycleVae, CycleVaeConfig, LossMode};
use xembody::nn::Optimizer;
use xembody::rng::Rng;
use xembody::{Adam, AdamConfig, Device, Tensor};

const BATCH: usize = 128;

fn unit(e: Embodiment) -> NormStats {
    NormStats {
        embodiment: e,
        mean: vec![0.0; e.dim()],
        std: vec![1.0; e.dim()],
    }
}

/// Matmul FLOPs of one step, counted from `loss_terms`: each encoder runs twice (its own
/// batch, and the other side's decoded batch in a cycle), each decoder three times
/// (reconstruction and both cycles), M_HR three times and M_RH twice, all on batches of
/// 128. Backward costs two products per forward product, except the input gradient of
/// each encoder's first layer on the raw data batch (no gradient needed there).
fn step_flops(model: &CycleVae) -> f64 {
    let weights = |m: &xembody::nn::Mlp| {
        m.layers
            .iter()
            .map(|l| (l.inputs() * l.outputs()) as f64)
            .sum::<f64>()
    };
    let first = |m: &xembody::nn::Mlp| {
        m.layers
            .first()
            .map_or(0.0, |l| (l.inputs() * l.outputs()) as f64)
    };
    let encoders = weights(&model.human.encoder) + weights(&model.robot.encoder);
    let flat =
        |d: &xembody::model::Decoder| weights(d.as_flat().expect("the default decoder is flat"));
    let decoders = flat(&model.human.decoder) + flat(&model.robot.decoder);
    let maps = 3.0 * weights(&model.map_hr) + 2.0 * weights(&model.map_rh);
    // Multiply-adds per batch row: forward, then backward (two products per forward
    // one, less the skipped input gradients).
    let forward = 2.0 * encoders + 3.0 * decoders + maps;
    let skipped = first(&model.human.encoder) + first(&model.robot.encoder);
    2.0 * BATCH as f64 * (3.0 * forward - skipped)
}

/// Median step time (ms) and GFLOP/s over `reps` steps after one warm-up step.
fn bench(device: &Device, reps: usize) -> Option<(f64, f64)> {
    let model = CycleVae::new(
        CycleVaeConfig::default(),
        unit(Embodiment::Human),
        unit(Embodiment::Robot),
        1,
        device,
    )
    .ok()?;
    let mut rng = Rng::new(2);
    let mut data = |n: usize| {
        Tensor::from_vec(
            (0..n).map(|_| rng.normal() as f32).collect(),
            &[BATCH, n / BATCH],
            device,
        )
        .expect("data")
    };
    let human = data(BATCH * STEPS * HUMAN_DIM);
    let robot = data(BATCH * STEPS * ROBOT_DIM);
    let mut adam = Adam::new(AdamConfig::adam(1e-4)).expect("adam");
    let params = model.params();
    let mut step = |i: u64| {
        let terms = model
            .loss_terms(
                &human,
                &robot,
                LossMode::Sampled {
                    seed: 1,
                    offset: i * 8192,
                },
                0.01,
            )
            .expect("loss");
        let grads = terms.total.backward().expect("backward");
        Optimizer::step(&mut adam, &params, &grads, 1e-4).expect("adam");
        // A read-back ends the step on every device (the trainer reads the loss terms).
        terms.total.item().expect("item")
    };
    step(0);
    let mut times: Vec<f64> = (1..=reps)
        .map(|i| {
            let t = Instant::now();
            std::hint::black_box(step(i as u64));
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    Some((median * 1e3, step_flops(&model) / median / 1e9))
}

/// Thread counts to run: `XEMBODY_BENCH_THREADS` (for example `2`) or 1 and 2.
fn thread_counts() -> Vec<usize> {
    match std::env::var("XEMBODY_BENCH_THREADS") {
        Ok(v) => v.split(',').filter_map(|t| t.trim().parse().ok()).collect(),
        Err(_) => vec![1, 2],
    }
}

/// Timed steps: `XEMBODY_BENCH_REPS` when set, else `default`.
fn bench_reps(default: usize) -> usize {
    std::env::var("XEMBODY_BENCH_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    for threads in thread_counts() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        let dev = Device::cpu();
        if let Some((ms, gflops)) = pool.install(|| bench(&dev, bench_reps(7))) {
            println!("cyclevae train step, batch 128+128, default model: {ms:.1} ms ({gflops:.1} GFLOP/s), cpu, {threads} threads; PyTorch on this machine: benches/compare_pytorch.sh");
        }
    }
    if std::env::var("XEMBODY_BENCH_DEVICES").as_deref() == Ok("cpu") {
        return;
    }
    match Device::gpu() {
        Ok(dev) => gpu_step(&dev, 5, ""),
        Err(e) => {
            println!("no hardware GPU ({e})");
            // The wgpu device present is then the software one, when installed: its time
            // shows the GPU path runs end to end, not GPU speed. One timed step: lavapipe
            // takes tens of seconds for it.
            match Device::gpu_soft() {
                Ok(dev) => gpu_step(
                    &dev,
                    1,
                    " (software Vulkan on the CPU: not a GPU speed figure)",
                ),
                Err(e) => println!("no software Vulkan device either ({e}); GPU step not measured"),
            }
        }
    }
}

/// Times and prints the step on a wgpu device, `note` appended to the line.
fn gpu_step(dev: &Device, reps: usize, note: &str) {
    if let Some((ms, gflops)) = bench(dev, reps) {
        println!(
            "cyclevae train step: {ms:.1} ms ({gflops:.1} GFLOP/s), {}{note}",
            dev.describe()
        );
    }
}
