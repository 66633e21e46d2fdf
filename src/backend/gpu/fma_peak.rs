//! Launcher of shaders/fma_peak.wgsl: the adapter's fp32 throughput, measured by a loop of
//! independent fused multiply-adds. The GPU suite reports matmul against it beside the
//! data-sheet peak, which a WGSL kernel may not be able to reach.

use super::context::grid_2d;
use super::params::{word, FmaPeakParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use super::GpuContext;
use crate::error::{Error, Result};
use std::sync::Arc;
use std::time::Instant;

/// Fused multiply-adds per thread in one round of the kernel (8 steps of 4 vec4 chains).
pub const FMAS_PER_ROUND: usize = 128;

/// Threads per workgroup (the shader's `WG`).
const THREADS: usize = 256;

/// Timed runs whose median is reported.
const TIMED_RUNS: usize = 5;

/// Most rounds per thread the calibration tries before giving up.
const MAX_ROUNDS: usize = 1 << 24;

impl GpuStorage {
    /// Runs `x = fma(x, a, b)` for `rounds` rounds on `threads` threads and returns each
    /// thread's sum of its 16 lanes. With `a = b = 1` thread `i`'s sum is
    /// `16 * (i % 64) + 120 + 128 * rounds`, exact while that stays below 2^24.
    pub fn fma_loop(
        ctx: &Arc<GpuContext>,
        threads: usize,
        rounds: usize,
        a: f32,
        b: f32,
    ) -> Result<GpuStorage> {
        let sums = GpuStorage::uninit(ctx, threads)?;
        let params = FmaPeakParams {
            threads: word("fma_loop threads", threads)?,
            rounds: word("fma_loop rounds", rounds)?,
            a,
            b,
        };
        let key = KernelKey {
            shader: Shader::FmaPeak,
            entry: "fma_peak",
            spec: Specialisation::none(),
        };
        ctx.dispatch(
            &key,
            &params,
            &[sums.buffer()],
            grid_2d(threads.div_ceil(THREADS))?,
        )?;
        Ok(sums)
    }
}

/// The adapter's measured fp32 throughput in GFLOP/s (an FMA counts as two): `threads`
/// threads (enough to fill the device), the rounds doubled until one run takes at least
/// `min_seconds`, then the median of five runs.
pub fn measured_fp32_gflops(
    ctx: &Arc<GpuContext>,
    threads: usize,
    min_seconds: f64,
) -> Result<f64> {
    if threads == 0 || !min_seconds.is_finite() || min_seconds <= 0.0 {
        return Err(Error::invalid(
            "measured_fp32_gflops",
            format!("{threads} threads for at least {min_seconds} s"),
        ));
    }
    let run = |rounds: usize| -> Result<f64> {
        let start = Instant::now();
        let sums = GpuStorage::fma_loop(ctx, threads, rounds, 1.0, 1.0)?;
        ctx.synchronize()?;
        drop(sums);
        Ok(start.elapsed().as_secs_f64())
    };
    // The first run also compiles the pipeline; it is not timed.
    run(1)?;
    let mut rounds = 16;
    while run(rounds)? < min_seconds {
        if rounds >= MAX_ROUNDS {
            return Err(Error::Gpu(format!(
                "fma loop: {rounds} rounds on {threads} threads still ran under {min_seconds} s"
            )));
        }
        rounds *= 2;
    }
    let mut times = (0..TIMED_RUNS)
        .map(|_| run(rounds))
        .collect::<Result<Vec<f64>>>()?;
    times.sort_by(f64::total_cmp);
    let flops = 2.0 * (threads * rounds * FMAS_PER_ROUND) as f64;
    Ok(flops / times[TIMED_RUNS / 2] / 1e9)
}
