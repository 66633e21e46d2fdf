//! The FMA-throughput kernel (shaders/fma_peak.wgsl) against its closed form, on thread
//! counts that are not multiples of the workgroup size, and the measurement built on it.

use super::common::gpu_or_skip;
use xembody::backend::gpu::{measured_fp32_gflops, GpuStorage, FMAS_PER_ROUND};
use xembody::Device;

#[test]
fn fma_loop_counts_every_fma_of_every_thread() {
    let Some(Device::Gpu(ctx)) = gpu_or_skip("fma_peak") else {
        return;
    };
    for (threads, rounds) in [(1, 0), (1000, 37), (257, 1), (3 * 256 + 5, 120)] {
        let sums = GpuStorage::fma_loop(&ctx, threads, rounds, 1.0, 1.0)
            .unwrap()
            .to_vec()
            .unwrap();
        assert_eq!(sums.len(), threads);
        for (i, &got) in sums.iter().enumerate() {
            // 16 lanes start at (i % 64) + 0..15 and each gains one per FMA.
            let want = 16 * (i % 64) + 120 + FMAS_PER_ROUND * rounds;
            assert_eq!(
                got, want as f32,
                "{threads} threads x {rounds} rounds: thread {i}"
            );
        }
    }
    // a != 1: each lane follows x = a x + b (unfused rounding is allowed by WGSL).
    let (a, b, rounds) = (0.5f32, 0.25f32, 3);
    let sums = GpuStorage::fma_loop(&ctx, 70, rounds, a, b)
        .unwrap()
        .to_vec()
        .unwrap();
    for (i, &got) in sums.iter().enumerate() {
        let want: f64 = (0..16)
            .map(|lane| {
                let mut x = ((i % 64) + lane) as f64;
                for _ in 0..8 * rounds {
                    x = x * a as f64 + b as f64;
                }
                x
            })
            .sum();
        assert!(
            (got as f64 - want).abs() <= 1e-5 * want.abs(),
            "a = {a}, b = {b}: thread {i}: {got} vs {want}"
        );
    }
}

#[test]
fn measured_fp32_throughput_is_positive_and_bad_requests_are_refused() {
    let Some(Device::Gpu(ctx)) = gpu_or_skip("fma_peak") else {
        return;
    };
    let gflops = measured_fp32_gflops(&ctx, 4096, 0.005).unwrap();
    assert!(gflops.is_finite() && gflops > 0.0, "{gflops} GFLOP/s");
    let err = measured_fp32_gflops(&ctx, 0, 0.005)
        .unwrap_err()
        .to_string();
    assert!(err.contains("0 threads"), "{err}");
    let err = measured_fp32_gflops(&ctx, 64, f64::NAN)
        .unwrap_err()
        .to_string();
    assert!(err.contains("NaN"), "{err}");
}
