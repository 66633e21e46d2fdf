//! wgpu backend figures: matmul GFLOP/s per size and tile configuration, the CycleVAE
//! layer shapes, and the per-op overhead of a 1,000-float add (batched, and with a
//! readback after every op).
//!
//! Run: `XEMBODY_DEVICE=gpu-soft cargo bench --bench gpu_matmul` (`gpu` for hardware only).
//! Prints one line and exits when no adapter is available.

use std::time::Instant;
use xembody::backend::gpu::{GpuContext, GpuStorage, TileConfig};
use xembody::backend::ops::{BinaryOp, BroadcastLayout, MatmulSpec};
use xembody::rng::Rng;
use xembody::Device;

fn random(seed: u64, len: usize) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..len).map(|_| rng.range(-1.0, 1.0) as f32).collect()
}

fn spec(m: usize, n: usize, k: usize, lhs_t: bool, rhs_t: bool) -> MatmulSpec {
    MatmulSpec {
        batch: 1,
        m,
        n,
        k,
        lhs_batch_stride: m * k,
        rhs_batch_stride: k * n,
        lhs_transposed: lhs_t,
        rhs_transposed: rhs_t,
    }
}

/// Best GFLOP/s over `rounds` timed runs (after one untimed run that compiles the kernel);
/// each run repeats the product until it covers ~0.3 s, at least once.
fn gflops(
    ctx: &std::sync::Arc<GpuContext>,
    s: &MatmulSpec,
    tile: Option<TileConfig>,
    rounds: usize,
) -> f64 {
    let a = GpuStorage::from_slice(ctx, &random(1, s.m * s.k)).expect("upload lhs");
    let b = GpuStorage::from_slice(ctx, &random(2, s.k * s.n)).expect("upload rhs");
    let run = || match tile {
        Some(t) => a.matmul_with(&b, s, t),
        None => a.matmul(&b, s),
    };
    drop(run().expect("matmul"));
    ctx.synchronize().expect("sync");
    let mut best = 0.0f64;
    for _ in 0..rounds {
        let start = Instant::now();
        let mut reps = 0;
        while reps == 0 || start.elapsed().as_secs_f64() < 0.3 {
            drop(run().expect("matmul"));
            reps += 1;
            if reps % 8 == 0 {
                ctx.synchronize().expect("sync");
            }
        }
        ctx.synchronize().expect("sync");
        let secs = start.elapsed().as_secs_f64();
        best = best.max(s.flops() * reps as f64 / secs / 1e9);
    }
    best
}

fn main() {
    let device = match std::env::var("XEMBODY_DEVICE").as_deref() {
        Ok("gpu") => Device::gpu(),
        _ => Device::gpu_soft(),
    };
    let ctx = match device {
        Ok(Device::Gpu(ctx)) => ctx,
        Ok(Device::Cpu) => return,
        Err(e) => {
            println!("gpu_matmul bench skipped: {e}");
            return;
        }
    };
    println!("device: {}", ctx.describe());
    println!();
    per_op_overhead(&ctx);
    println!();
    println!("matmul, square n, GFLOP/s (auto = tile chosen by shape)");
    println!(
        "{:>6} {:>10} {:>10} {:>10} {:>10}",
        "n", "auto", "32x32", "64x64", "128x128"
    );
    // A software adapter runs at ~1 GFLOP/s: one round, and every tile only up to 512,
    // so the bench finishes in minutes and still proves each kernel runs.
    let software = ctx.is_software();
    let rounds = if software { 1 } else { 3 };
    let mut sizes = vec![128, 256, 512, 1024, 2048];
    if !software {
        sizes.push(4096);
    }
    for &n in &sizes {
        let s = spec(n, n, n, false, false);
        let auto = gflops(&ctx, &s, None, rounds);
        let cell = |t: TileConfig| {
            if software && n > 512 {
                "-".to_string()
            } else {
                format!("{:.1}", gflops(&ctx, &s, Some(t), rounds))
            }
        };
        let per: Vec<String> = TileConfig::ALL.iter().map(|&t| cell(t)).collect();
        println!(
            "{n:>6} {auto:>10.1} {:>10} {:>10} {:>10}",
            per[0], per[1], per[2]
        );
    }
    println!();
    println!("CycleVAE layer shapes (batch 128), GFLOP/s, auto tile");
    for (name, s) in [
        ("128x3968 @ 3968x1024", spec(128, 1024, 3968, false, false)),
        (
            "x^T dy: 3968x128 @ 128x1024",
            spec(3968, 1024, 128, true, false),
        ),
        (
            "dy w^T: 128x1024 @ 1024x3968",
            spec(128, 3968, 1024, false, true),
        ),
        ("128x1024 @ 1024x512", spec(128, 512, 1024, false, false)),
        (
            "x^T dy: 1024x128 @ 128x512",
            spec(1024, 512, 128, true, false),
        ),
        (
            "dy w^T: 128x512 @ 512x1024",
            spec(128, 1024, 512, false, true),
        ),
    ] {
        println!("{name:>30} {:>10.1}", gflops(&ctx, &s, None, rounds));
    }
}

/// Microseconds per 1,000-float add: recorded in batches, and read back after each op.
fn per_op_overhead(ctx: &std::sync::Arc<GpuContext>) {
    let n = 1000;
    let layout = BroadcastLayout {
        out_shape: vec![n],
        lhs_strides: vec![1],
        rhs_strides: vec![1],
    };
    let x = GpuStorage::from_slice(ctx, &random(3, n)).expect("upload");
    let mut acc = GpuStorage::from_slice(ctx, &vec![0.0; n]).expect("upload");
    acc = acc.binary(&x, BinaryOp::Add, &layout).expect("add");
    acc.to_vec().expect("readback");
    let ops = 10_000;
    let start = Instant::now();
    for _ in 0..ops {
        acc = acc.binary(&x, BinaryOp::Add, &layout).expect("add");
    }
    acc.to_vec().expect("readback");
    let batched = start.elapsed().as_secs_f64() * 1e6 / ops as f64;
    let ops = 300;
    let start = Instant::now();
    for _ in 0..ops {
        acc = acc.binary(&x, BinaryOp::Add, &layout).expect("add");
        acc.to_vec().expect("readback");
    }
    let synced = start.elapsed().as_secs_f64() * 1e6 / ops as f64;
    println!("add of {n} floats: {batched:.1} us/op batched, {synced:.1} us/op with a readback after each");
    // The host's share alone: recording a batch of adds, fewer than one submit holds, so
    // the time is the op's own work (output buffer, bind group, recorded pass), the same
    // on any adapter; the batch then runs untimed.
    let per_batch = 100;
    let mut recording = Vec::with_capacity(200);
    for _ in 0..200 {
        ctx.synchronize().expect("sync");
        let start = Instant::now();
        for _ in 0..per_batch {
            acc = acc.binary(&x, BinaryOp::Add, &layout).expect("add");
        }
        recording.push(start.elapsed().as_secs_f64() * 1e6 / per_batch as f64);
    }
    ctx.synchronize().expect("sync");
    recording.sort_by(f64::total_cmp);
    println!(
        "add of {n} floats, recording only (batches of {per_batch}, median of 200): {:.2} us/op on the host",
        recording[recording.len() / 2]
    );
    let (created, cached) = ctx.pool_stats().expect("pool stats");
    println!(
        "pool: {created} buffers created in total, {:.1} MiB idle; {} pipelines compiled",
        cached as f64 / (1024.0 * 1024.0),
        ctx.pipelines_compiled()
    );
}
