//! Behavior transformer speed: one training step (forward, Gaussian NLL, backward, Adam)
//! at batch 64 x 127 frames with the default sizes, on the CPU and on the GPU when one is
//! present, beside PyTorch's figure for the same model; and generation throughput
//! (128-step demonstrations per second at batch 1 and 1,000, time of one demonstration).
//!
//! cargo bench --bench behavior [-- --quick] [--train-only | --generate-only]  (XEMBODY_BENCH_DEVICES=cpu: CPU only;
//! XEMBODY_BENCH_REPS=N: N timed training steps, for a steady-state profile;
//! XEMBODY_BENCH_BATCH_1_ONLY=1: no batch-1,000 run, for profiling the one-sequence rollout)

use std::time::Instant;
use xembody::data::{Embodiment, NormStats, Trajectory, DT, HUMAN_DIM, STEPS};
use xembody::model::{BehaviorConfig, BehaviorTransformer, Sampling};
use xembody::nn::Optimizer;
use xembody::rng::Rng;
use xembody::{Adam, AdamConfig, Device, Result, Tensor};

fn unit_stats() -> NormStats {
    NormStats {
        embodiment: Embodiment::Human,
        mean: vec![0.0; HUMAN_DIM],
        std: vec![1.0; HUMAN_DIM],
    }
}

fn randn(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| rng.normal() as f32 * 0.5).collect()
}

/// CPU seconds used so far by all threads of this process (user + system, from
/// /proc/self/stat in clock ticks of 10 ms), or NaN where that file does not exist.
/// On a shared machine wall time depends on the other load; CPU time much less.
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let Some(rest) = stat.rsplit(')').next() else {
        return f64::NAN;
    };
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok());
    match (ticks(11), ticks(12)) {
        (Some(u), Some(s)) => (u + s) / 100.0,
        _ => f64::NAN,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Wall and CPU milliseconds per training step (medians of `reps` after one warm-up step).
fn train_step_ms(device: &Device, reps: usize) -> Result<(f64, f64)> {
    let model = BehaviorTransformer::new(BehaviorConfig::default(), unit_stats(), 0, device)?;
    let params = model.params();
    let mut adam = Adam::new(AdamConfig::adam(1e-4))?;
    let (b, t) = (64, STEPS - 1);
    let x = Tensor::from_vec(randn(b * t * HUMAN_DIM, 1), &[b, t, HUMAN_DIM], device)?;
    let y = Tensor::from_vec(randn(b * t * HUMAN_DIM, 2), &[b, t, HUMAN_DIM], device)?;
    let mut times = Vec::new();
    let mut cpu = Vec::new();
    for rep in 0..=reps {
        let start = Instant::now();
        let cpu_start = cpu_seconds();
        let loss = model.forward(&x)?.nll(&y)?;
        let grads = loss.backward()?;
        Optimizer::step(&mut adam, &params, &grads, 1e-4)?;
        // Wait for the device: read the loss back.
        let _ = loss.item()?;
        let _ = params[0].get().to_vec()?;
        if rep > 0 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
            cpu.push((cpu_seconds() - cpu_start) * 1e3);
        }
    }
    Ok((median(times), median(cpu)))
}

/// Seconds to generate `n` demos of 128 steps from one-frame prefixes (median of `reps`).
/// FNV-1a over the bits of every generated value: two builds that print the same hash
/// generated the same demonstrations, so a speed-up can be checked to change nothing.
fn bits_hash(demos: &[Trajectory]) -> u64 {
    demos
        .iter()
        .flat_map(|d| &d.values)
        .fold(0xcbf2_9ce4_8422_2325, |h, v| {
            (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
        })
}

/// Median seconds to generate `n` demonstrations (after one warm-up run when `reps` > 0)
/// and the bits hash of the first run's output.
fn generation_s(device: &Device, n: usize, reps: usize) -> Result<(f64, u64)> {
    let model = BehaviorTransformer::new(BehaviorConfig::default(), unit_stats(), 0, device)?;
    let prefixes: Vec<Trajectory> = (0..n)
        .map(|i| Trajectory::new(Embodiment::Human, DT, randn(HUMAN_DIM, 10 + i as u64)))
        .collect::<Result<_>>()?;
    let mut times = Vec::new();
    let mut hash = 0;
    for rep in 0..=reps {
        let start = Instant::now();
        let out = model.generate(&prefixes, STEPS - 1, Sampling::Temperature(1.0), rep as u64)?;
        assert_eq!(out.len(), n);
        if rep > 0 || reps == 0 {
            times.push(start.elapsed().as_secs_f64());
        }
        if rep == 0 {
            hash = bits_hash(&out);
        }
    }
    Ok((median(times), hash))
}

/// The weight matrices of `model` as host values: what each decode step of one sequence
/// reads once (the biases, norms and the one position row it uses are a few KiB more).
fn matrix_values(model: &BehaviorTransformer) -> Result<Vec<Vec<f32>>> {
    model
        .params()
        .iter()
        .filter(|p| p.shape().len() == 2 && p.name() != "behavior.position")
        .map(|p| p.get().to_vec())
        .collect()
}

/// The wrapping sum of the values' bits: a read of every value that no arithmetic
/// limits (integer lanes, independent accumulators), so its time is the read's.
#[inline(always)]
fn bits_sum(values: &[f32]) -> u32 {
    values.iter().fold(0u32, |a, v| a.wrapping_add(v.to_bits()))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn bits_sum_avx512(values: &[f32]) -> u32 {
    bits_sum(values)
}

/// Seconds one thread takes to read every matrix `passes` times, in the order a decode
/// step uses them: the least time a one-thread rollout of `passes` steps can take while
/// its weights do not fit in the core's cache and arrive from farther out.
fn weight_read_s(matrices: &[Vec<f32>], passes: usize) -> f64 {
    let start = Instant::now();
    let mut sum = 0u32;
    for _ in 0..passes {
        for m in matrices {
            sum = sum.wrapping_add(read_bits(std::hint::black_box(m)));
        }
    }
    std::hint::black_box(sum);
    start.elapsed().as_secs_f64()
}

/// [`bits_sum`] in the widest registers the CPU has.
fn read_bits(values: &[f32]) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F.
        return unsafe { bits_sum_avx512(values) };
    }
    bits_sum(values)
}

/// Seconds two threads take to read every matrix `passes` times, each its contiguous
/// half of each matrix, without waiting for each other between passes: the floor of a
/// rollout that split every product between the two cores.
fn weight_read_two_threads_s(matrices: &[Vec<f32>], passes: usize) -> f64 {
    let (firsts, seconds): (Vec<&[f32]>, Vec<&[f32]>) =
        matrices.iter().map(|m| m.split_at(m.len() / 2)).unzip();
    let start = Instant::now();
    std::thread::scope(|scope| {
        for mine in [firsts, seconds] {
            scope.spawn(move || {
                let mut sum = 0u32;
                for _ in 0..passes {
                    for m in &mine {
                        sum = sum.wrapping_add(read_bits(std::hint::black_box(m)));
                    }
                }
                std::hint::black_box(sum);
            });
        }
    });
    start.elapsed().as_secs_f64()
}

/// Median seconds of one batch-1 demonstration and of one thread reading the model's
/// matrices once per generated frame, timed alternately so both see the same load.
/// Also the median of [`weight_read_two_threads_s`], and the matrices' bytes.
fn batch_1_against_weight_read(device: &Device, reps: usize) -> Result<(f64, f64, f64, f64)> {
    let model = BehaviorTransformer::new(BehaviorConfig::default(), unit_stats(), 0, device)?;
    let matrices = matrix_values(&model)?;
    let bytes: usize = matrices.iter().map(|m| m.len() * 4).sum();
    let prefix = [Trajectory::new(
        Embodiment::Human,
        DT,
        randn(HUMAN_DIM, 10),
    )?];
    let (mut demo, mut read, mut read2) = (Vec::new(), Vec::new(), Vec::new());
    for rep in 0..=reps {
        let start = Instant::now();
        model.generate(&prefix, STEPS - 1, Sampling::Temperature(1.0), rep as u64)?;
        let demo_s = start.elapsed().as_secs_f64();
        let read_s = weight_read_s(&matrices, STEPS - 1);
        let read2_s = weight_read_two_threads_s(&matrices, STEPS - 1);
        if rep > 0 {
            demo.push(demo_s);
            read.push(read_s);
            read2.push(read2_s);
        }
    }
    Ok((median(demo), median(read), median(read2), bytes as f64))
}

/// Milliseconds of `runs` batch-1 demonstrations generated one after another (after one
/// warm-up): the 10th, 50th, 90th and 99th percentiles and the slowest, so a rollout
/// whose threads wait on each other shows in the tail.
fn batch_1_spread_ms(device: &Device, runs: usize) -> Result<[f64; 5]> {
    let model = BehaviorTransformer::new(BehaviorConfig::default(), unit_stats(), 0, device)?;
    let prefix = [Trajectory::new(
        Embodiment::Human,
        DT,
        randn(HUMAN_DIM, 11),
    )?];
    let mut ms = Vec::with_capacity(runs);
    for rep in 0..=runs {
        let start = Instant::now();
        model.generate(&prefix, STEPS - 1, Sampling::Temperature(1.0), rep as u64)?;
        if rep > 0 {
            ms.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    Ok([at(0.1), at(0.5), at(0.9), at(0.99), ms[ms.len() - 1]])
}

/// Prints the training step and generation figures on `device`; `software` (a CPU-backed
/// Vulkan device, tens of seconds per step) times one step and one batch-1 demo only.
fn report(device: &Device, quick: bool, only: Only, software: bool) -> Result<()> {
    let name = device.describe();
    let reps = match (software, quick) {
        (true, _) => 1,
        (false, true) => 2,
        (false, false) => 5,
    };
    // XEMBODY_BENCH_REPS: more timed steps, so a profile is mostly steady-state steps.
    let reps = std::env::var("XEMBODY_BENCH_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(reps);
    if only != Only::Generation {
        let (ms, cpu_ms) = train_step_ms(device, reps)?;
        println!(
        "train step, batch 64 x 127, d_model 128, 4 layers, 4 heads, MLP 512: {ms:.1} ms wall, {cpu_ms:.0} ms CPU time over all threads ({name}); PyTorch on this machine: benches/compare_pytorch.sh",
        );
    }
    if only == Only::Training {
        return Ok(());
    }
    let batch_1_reps = if quick || software { 0 } else { reps.max(3) };
    let (one, one_bits) = generation_s(device, 1, batch_1_reps)?;
    println!(
        "generation, batch 1: {:.1} ms per 128-step demo, {:.1} demos/s ({name}); bits {one_bits:016x}",
        one * 1e3,
        1.0 / one
    );
    if !software && !quick {
        let runs = batch_1_reps.max(20);
        let (demo, read, read2, bytes) = batch_1_against_weight_read(device, runs)?;
        let rate = |s: f64| bytes * (STEPS - 1) as f64 / s / 1e9;
        println!(
            "generation, batch 1, beside reading the {:.2} MiB of matrices {} times (once per step; medians of {runs} alternating runs): demo {:.2} ms; one thread reads them in {:.2} ms ({:.0} GB/s), demo / read {:.2}; two threads, half each, in {:.2} ms ({:.0} GB/s)",
            bytes / (1 << 20) as f64,
            STEPS - 1,
            demo * 1e3,
            read * 1e3,
            rate(read),
            demo / read,
            read2 * 1e3,
            rate(read2),
        );
    }
    if !software && !quick {
        let runs = 300;
        let spread = batch_1_spread_ms(device, runs)?;
        println!(
            "generation, batch 1, {runs} demos one after another: p10 {:.2}, p50 {:.2}, p90 {:.2}, p99 {:.2}, max {:.2} ms ({name})",
            spread[0], spread[1], spread[2], spread[3], spread[4]
        );
    }
    // XEMBODY_BENCH_BATCH_1_ONLY: stop here, for profiling the batch-1 rollout.
    if software || std::env::var_os("XEMBODY_BENCH_BATCH_1_ONLY").is_some() {
        return Ok(());
    }
    let n = 1000;
    let (many, many_bits) = generation_s(device, n, if quick { 0 } else { 1 })?;
    println!(
        "generation, batch {n}: {many:.2} s, {:.0} demos/s, {:.2} ms per demo ({name}); a person takes {:.2} s per demo; bits {many_bits:016x}",
        n as f64 / many,
        many * 1e3 / n as f64,
        (STEPS - 1) as f64 * DT
    );
    Ok(())
}

/// Which half of the figures a run prints (both by default).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Only {
    Both,
    /// `--train-only`: for profiling the training step without the generation runs.
    Training,
    /// `--generate-only`: for profiling generation.
    Generation,
}

fn main() -> Result<()> {
    if let Ok(load) = std::fs::read_to_string("/proc/loadavg") {
        println!("load average before the run: {}", load.trim());
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let flag = |name: &str| std::env::args().any(|a| a == name);
    let only = match (flag("--train-only"), flag("--generate-only")) {
        (true, _) => Only::Training,
        (false, true) => Only::Generation,
        (false, false) => Only::Both,
    };
    report(&Device::cpu(), quick, only, false)?;
    // XEMBODY_BENCH_DEVICES=cpu: the CPU figures only.
    if std::env::var("XEMBODY_BENCH_DEVICES").as_deref() == Ok("cpu") {
        return Ok(());
    }
    match Device::gpu() {
        Ok(gpu) => report(&gpu, quick, only, false)?,
        Err(e) => {
            println!("no hardware GPU ({e})");
            // The wgpu device present is then the software one, when installed: quick
            // settings, and its times show the GPU path runs end to end, not GPU speed.
            match Device::gpu_soft() {
                Ok(soft) => {
                    println!("software Vulkan on the CPU (not a GPU speed figure):");
                    report(&soft, true, only, true)?;
                }
                Err(e) => println!("no software Vulkan device either ({e}); GPU figures skipped"),
            }
        }
    }
    Ok(())
}
