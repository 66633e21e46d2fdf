//! Every GPU kernel against the CPU reference on random data and ragged shapes (every
//! element-wise op of the op table's `ALL` lists, at its declared tolerance).
//!
//! The cases run on whatever adapter `Device::gpu_soft()` opens (lavapipe included). With
//! none, one line says they were skipped, unless `XEMBODY_REQUIRE_GPU=1`, which fails.

use super::{GpuContext, GpuStorage, TileConfig};
use crate::backend::cpu::CpuStorage;
use crate::backend::ops::{
    BinaryOp, BroadcastLayout, MatmulSpec, ReduceDims, ReduceOp, StridedLayout, UnaryOp,
};
use crate::backend::Storage;
use crate::error::Error;
use crate::rng::Rng;
use crate::tensor::Device;
use std::sync::{Arc, Once};

/// The shared context, or `None` (after one printed line) when no adapter exists.
fn ctx() -> Option<Arc<GpuContext>> {
    static SKIP_NOTE: Once = Once::new();
    match Device::gpu_soft() {
        Ok(Device::Gpu(ctx)) => Some(ctx),
        Ok(Device::Cpu) => unreachable!("gpu_soft returns a GPU or an error"),
        Err(e) => {
            if std::env::var("XEMBODY_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("XEMBODY_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            // Straight to stderr: the test harness captures eprintln! of passing tests.
            SKIP_NOTE.call_once(|| {
                use std::io::Write;
                let _ = writeln!(std::io::stderr(), "gpu backend tests skipped: {e}");
            });
            None
        }
    }
}

fn random(seed: u64, len: usize, lo: f32, hi: f32) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..len)
        .map(|_| rng.range(lo as f64, hi as f64) as f32)
        .collect()
}

fn up(ctx: &Arc<GpuContext>, values: &[f32]) -> GpuStorage {
    GpuStorage::from_slice(ctx, values).unwrap()
}

/// Equal as IEEE values with NaN == NaN, or within `abs + rel * |want|`.
fn close(got: f32, want: f32, abs: f32, rel: f32) -> bool {
    if want.is_nan() || got.is_nan() {
        return want.is_nan() && got.is_nan();
    }
    if want.is_infinite() || got.is_infinite() {
        return got == want;
    }
    (got - want).abs() <= abs + rel * want.abs()
}

fn assert_close(what: &str, got: &[f32], want: &[f32], abs: f32, rel: f32) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(
            close(g, w, abs, rel),
            "{what}: element {i}: gpu {g} vs cpu {w} (abs {abs}, rel {rel})"
        );
    }
}

/// Row-major strides of `shape`.
fn strides_of(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

/// NumPy broadcasting of two shapes into a layout.
fn broadcast(a: &[usize], b: &[usize]) -> BroadcastLayout {
    let rank = a.len().max(b.len());
    let pad = |s: &[usize]| {
        let mut v = vec![1; rank - s.len()];
        v.extend_from_slice(s);
        v
    };
    let (pa, pb) = (pad(a), pad(b));
    let out_shape: Vec<usize> = pa
        .iter()
        .zip(&pb)
        .map(|(&x, &y)| if x == 1 { y } else { x })
        .collect();
    let bstrides = |p: &[usize]| {
        let s = strides_of(p);
        p.iter()
            .zip(&s)
            .map(|(&d, &st)| if d == 1 { 0 } else { st })
            .collect::<Vec<_>>()
    };
    BroadcastLayout {
        lhs_strides: bstrides(&pa),
        rhs_strides: bstrides(&pb),
        out_shape,
    }
}

#[test]
fn unary_ops_match_cpu_on_ragged_lengths() {
    let Some(ctx) = ctx() else { return };
    for len in [0usize, 1, 7, 13, 257, 4099] {
        // Both signs, including values where log/sqrt are NaN and tanh saturates.
        let mut x = random(len as u64, len, -12.0, 12.0);
        if len > 3 {
            x[0] = 0.0;
            x[1] = -0.0;
            x[2] = 1.0;
        }
        let gx = up(&ctx, &x);
        let cx = CpuStorage::from_vec(x.clone());
        for &op in UnaryOp::ALL {
            let got = gx.unary(op).unwrap().to_vec().unwrap();
            let want = cx.unary(op).into_vec();
            let (abs, rel) = op.gpu_tolerance();
            assert_close(&format!("{op:?} len {len}"), &got, &want, abs, rel);
        }
    }
}

#[test]
fn powf_matches_f32_powf_on_negative_bases_and_zero() {
    let Some(ctx) = ctx() else { return };
    let x = vec![
        -3.0, -2.0, -1.5, -1.0, -0.5, -0.0, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0, -7.25, 9.0,
    ];
    let gx = up(&ctx, &x);
    let cx = CpuStorage::from_vec(x.clone());
    for p in [
        0.0, 1.0, 2.0, 3.0, -1.0, -2.0, -3.0, 0.5, 1.5, -0.5, 7.0, 1e8, 2.25,
    ] {
        let got = gx.unary(UnaryOp::Powf(p)).unwrap().to_vec().unwrap();
        let want = cx.unary(UnaryOp::Powf(p)).into_vec();
        assert_close(&format!("powf({p})"), &got, &want, 1e-6, 2e-5);
    }
    // The cases WGSL's pow leaves undefined, spelled out.
    let got = gx.unary(UnaryOp::Powf(3.0)).unwrap().to_vec().unwrap();
    assert_eq!(got[0], -27.0);
    let got = gx.unary(UnaryOp::Powf(0.5)).unwrap().to_vec().unwrap();
    assert!(got[0].is_nan() && got[7] > 0.7 && got[7] < 0.71);
    let got = gx.unary(UnaryOp::Powf(-1.0)).unwrap().to_vec().unwrap();
    assert_eq!(got[6], f32::INFINITY);
}

#[test]
fn binary_ops_match_cpu_with_broadcasting() {
    let Some(ctx) = ctx() else { return };
    let cases: [(&[usize], &[usize]); 9] = [
        (&[7, 13], &[7, 13]),
        (&[1], &[257]),
        (&[257], &[]),
        (&[7, 1], &[1, 13]),
        (&[2, 3, 5, 7], &[3, 1, 7]),
        (&[3, 1, 5, 1, 2], &[1, 4, 1, 3, 2]),
        (&[127, 1], &[127, 3]),
        (&[2, 1, 3, 1, 2, 1, 2, 1, 2], &[1, 2, 1, 2, 1, 2, 1, 2, 1]),
        (&[0, 3], &[1, 3]),
    ];
    for (i, (sa, sb)) in cases.iter().enumerate() {
        let layout = broadcast(sa, sb);
        let na: usize = sa.iter().product();
        let nb: usize = sb.iter().product();
        let mut a = random(100 + i as u64, na, -3.0, 3.0);
        let b = random(200 + i as u64, nb, -3.0, 3.0);
        // Plant equal pairs so Eq has ones to find (same index in both when dense).
        if na > 2 && nb > 2 {
            a[1] = b[1];
        }
        let (ga, gb) = (up(&ctx, &a), up(&ctx, &b));
        let (ca, cb) = (CpuStorage::from_vec(a), CpuStorage::from_vec(b));
        for &op in BinaryOp::ALL {
            let got = ga.binary(&gb, op, &layout).unwrap().to_vec().unwrap();
            let want = ca.binary(&cb, op, &layout).into_vec();
            let (abs, rel) = op.gpu_tolerance();
            assert_close(&format!("{op:?} {sa:?} with {sb:?}"), &got, &want, abs, rel);
        }
    }
}

#[test]
fn binary_eq_and_maximum_follow_cpu_on_nan_and_ties() {
    let Some(ctx) = ctx() else { return };
    let a = vec![1.0, f32::NAN, 2.0, -0.5, f32::NAN];
    let b = vec![1.0, 3.0, f32::NAN, 0.5, f32::NAN];
    let layout = broadcast(&[5], &[5]);
    let (ga, gb) = (up(&ctx, &a), up(&ctx, &b));
    let eq = ga
        .binary(&gb, BinaryOp::Eq, &layout)
        .unwrap()
        .to_vec()
        .unwrap();
    assert_eq!(eq, vec![1.0, 0.0, 0.0, 0.0, 0.0]);
    let max = ga
        .binary(&gb, BinaryOp::Maximum, &layout)
        .unwrap()
        .to_vec()
        .unwrap();
    assert_eq!(&max[..4], &[1.0, 3.0, 2.0, 0.5]);
    assert!(max[4].is_nan());
}

#[test]
fn reductions_match_cpu_for_rows_and_columns() {
    let Some(ctx) = ctx() else { return };
    let dims = [
        (1, 1, 1),
        (7, 13, 1),
        (3, 257, 1),
        (1, 100_003, 1),
        (3, 16_385, 1),
        (2, 1_100_000, 1),
        (5, 7, 13),
        (2, 127, 3),
        (1, 1000, 257),
        (70_000, 3, 1),
        (3, 0, 2),
        (4, 5, 0),
    ];
    for (i, &(outer, len, inner)) in dims.iter().enumerate() {
        let x = random(300 + i as u64, outer * len * inner, -2.0, 2.0);
        let gx = up(&ctx, &x);
        let cx = CpuStorage::from_vec(x.clone());
        let d = ReduceDims { outer, len, inner };
        for op in [ReduceOp::Sum, ReduceOp::Max, ReduceOp::Min] {
            let got = gx.reduce(op, d).unwrap().to_vec().unwrap();
            let want = cx.reduce(op, d).into_vec();
            // Sums differ by summation order: bound by len * eps * max|x| (here |x| <= 2).
            let abs = if op == ReduceOp::Sum {
                len as f32 * f32::EPSILON * 2.0
            } else {
                0.0
            };
            assert_close(&format!("{op:?} {d:?}"), &got, &want, abs, 0.0);
        }
    }
}

#[test]
fn reduce_max_propagates_nan() {
    let Some(ctx) = ctx() else { return };
    let mut x = random(7, 3 * 300, -1.0, 1.0);
    x[300 + 17] = f32::NAN;
    let gx = up(&ctx, &x);
    for (dims, nan_at) in [
        (
            ReduceDims {
                outer: 3,
                len: 300,
                inner: 1,
            },
            1,
        ),
        (
            ReduceDims {
                outer: 1,
                len: 300,
                inner: 3,
            },
            317 % 3,
        ),
    ] {
        for op in [ReduceOp::Max, ReduceOp::Min] {
            let got = gx.reduce(op, dims).unwrap().to_vec().unwrap();
            for (i, v) in got.iter().enumerate() {
                assert_eq!(v.is_nan(), i == nan_at, "{op:?} {dims:?} output {i}: {v}");
            }
        }
    }
    // A long row is reduced in segments and then again: the NaN must survive both passes.
    let mut long = random(8, 50_000, -1.0, 1.0);
    long[33_333] = f32::NAN;
    let g = up(&ctx, &long);
    let dims = ReduceDims {
        outer: 1,
        len: 50_000,
        inner: 1,
    };
    for op in [ReduceOp::Max, ReduceOp::Min, ReduceOp::Sum] {
        assert!(
            g.reduce(op, dims).unwrap().to_vec().unwrap()[0].is_nan(),
            "{op:?}"
        );
    }
}

#[test]
fn softmax_and_log_softmax_match_cpu() {
    let Some(ctx) = ctx() else { return };
    for (i, &(rows, cols)) in [(1, 1), (7, 13), (3, 257), (2, 1000), (70_000, 3), (0, 5)]
        .iter()
        .enumerate()
    {
        // Large logits: without the max subtraction exp would overflow.
        let x = random(400 + i as u64, rows * cols, -60.0, 90.0);
        let gx = up(&ctx, &x);
        let cx = CpuStorage::from_vec(x);
        for log in [false, true] {
            let got = gx.softmax(rows, cols, log).unwrap().to_vec().unwrap();
            let want = cx.softmax(rows, cols, log).into_vec();
            let (abs, rel) = if log { (2e-5, 1e-5) } else { (1e-7, 2e-5) };
            assert_close(
                &format!("softmax log={log} [{rows}, {cols}]"),
                &got,
                &want,
                abs,
                rel,
            );
        }
    }
}

#[test]
fn layer_norm_matches_cpu() {
    let Some(ctx) = ctx() else { return };
    for (i, &(rows, cols)) in [(1, 1), (7, 13), (3, 257), (4, 1000), (513, 7)]
        .iter()
        .enumerate()
    {
        let x = random(500 + i as u64, rows * cols, -3.0, 5.0);
        let w = random(600 + i as u64, cols, 0.5, 1.5);
        let b = random(700 + i as u64, cols, -1.0, 1.0);
        let (gx, gw, gb) = (up(&ctx, &x), up(&ctx, &w), up(&ctx, &b));
        let (cx, cw, cb) = (
            CpuStorage::from_vec(x),
            CpuStorage::from_vec(w),
            CpuStorage::from_vec(b),
        );
        let got = gx
            .layer_norm(&gw, &gb, rows, cols, 1e-5)
            .unwrap()
            .to_vec()
            .unwrap();
        let want = cx.layer_norm(&cw, &cb, rows, cols, 1e-5).into_vec();
        assert_close(
            &format!("layer_norm [{rows}, {cols}]"),
            &got,
            &want,
            2e-5,
            1e-5,
        );
    }
}

/// Runs `spec` on random operands with `tile` (or the automatic choice) against the CPU.
fn check_matmul(ctx: &Arc<GpuContext>, spec: MatmulSpec, tile: Option<TileConfig>, seed: u64) {
    let lhs_len = (spec.batch.max(1) - 1) * spec.lhs_batch_stride + spec.m * spec.k;
    let rhs_len = (spec.batch.max(1) - 1) * spec.rhs_batch_stride + spec.k * spec.n;
    let a = random(seed, lhs_len, -1.0, 1.0);
    let b = random(seed + 1, rhs_len, -1.0, 1.0);
    let (ga, gb) = (up(ctx, &a), up(ctx, &b));
    let got = match tile {
        Some(t) => ga.matmul_with(&gb, &spec, t),
        None => ga.matmul(&gb, &spec),
    }
    .unwrap()
    .to_vec()
    .unwrap();
    let want = CpuStorage::from_vec(a)
        .matmul(&CpuStorage::from_vec(b), &spec)
        .into_vec();
    // |x| <= 1: the rounding error of a k-term dot product is at most k * eps.
    let abs = spec.k as f32 * f32::EPSILON + 1e-7;
    assert_close(
        &format!("matmul {spec:?} tile {tile:?}"),
        &got,
        &want,
        abs,
        0.0,
    );
}

fn plain(m: usize, n: usize, k: usize, ta: bool, tb: bool) -> MatmulSpec {
    MatmulSpec {
        batch: 1,
        m,
        n,
        k,
        lhs_batch_stride: m * k,
        rhs_batch_stride: k * n,
        lhs_transposed: ta,
        rhs_transposed: tb,
    }
}

#[test]
fn matmul_matches_cpu_on_ragged_shapes_every_tile_and_transposition() {
    let Some(ctx) = ctx() else { return };
    let tiles = [
        None,
        Some(TileConfig::SMALL),
        Some(TileConfig::MEDIUM),
        Some(TileConfig::LARGE),
    ];
    let mut seed = 1000;
    for &(m, n, k) in &[
        (1, 1, 1),
        (17, 33, 65),
        (130, 70, 190),
        (7, 1, 13),
        (1, 257, 3),
    ] {
        for ta in [false, true] {
            for tb in [false, true] {
                for tile in tiles {
                    check_matmul(&ctx, plain(m, n, k, ta, tb), tile, seed);
                    seed += 2;
                }
            }
        }
    }
}

#[test]
fn matmul_vec4_paths_match_cpu() {
    let Some(ctx) = ctx() else { return };
    // Multiples of 4 along every extent turn on the vec4 loads; ragged against the tiles.
    let mut seed = 2000;
    for &(m, n, k) in &[(4, 4, 4), (68, 132, 260), (132, 8, 36)] {
        for ta in [false, true] {
            for tb in [false, true] {
                for tile in TileConfig::ALL {
                    check_matmul(&ctx, plain(m, n, k, ta, tb), Some(tile), seed);
                    seed += 2;
                }
            }
        }
    }
}

#[test]
fn batched_matmul_with_broadcast_strides_matches_cpu() {
    let Some(ctx) = ctx() else { return };
    let (m, n, k) = (13, 7, 29);
    for (lhs_stride, rhs_stride, ta, tb) in [
        (m * k, k * n, false, false),
        (0, k * n, false, true),
        (m * k, 0, true, false),
        (0, 0, true, true),
    ] {
        let spec = MatmulSpec {
            batch: 5,
            m,
            n,
            k,
            lhs_batch_stride: lhs_stride,
            rhs_batch_stride: rhs_stride,
            lhs_transposed: ta,
            rhs_transposed: tb,
        };
        check_matmul(&ctx, spec, None, 3000 + lhs_stride as u64);
        check_matmul(
            &ctx,
            spec,
            Some(TileConfig::MEDIUM),
            3100 + rhs_stride as u64,
        );
    }
}

#[test]
fn matmul_with_empty_contraction_is_zero() {
    let Some(ctx) = ctx() else { return };
    let a = up(&ctx, &[]);
    let b = up(&ctx, &[]);
    let got = a
        .matmul(&b, &plain(3, 5, 0, false, false))
        .unwrap()
        .to_vec()
        .unwrap();
    assert_eq!(got, vec![0.0; 15]);
}

#[test]
fn copy_strided_matches_cpu() {
    let Some(ctx) = ctx() else { return };
    let x = random(4000, 7 * 13 * 5, -1.0, 1.0);
    let gx = up(&ctx, &x);
    let cx = CpuStorage::from_vec(x);
    let layouts = [
        // Transpose of a [7, 65] matrix.
        StridedLayout {
            shape: vec![65, 7],
            strides: vec![1, 65],
            offset: 0,
        },
        // A narrowed window (contiguous: the buffer-copy path).
        StridedLayout {
            shape: vec![3, 65],
            strides: vec![65, 1],
            offset: 130,
        },
        // Narrow along the last axis, with an offset.
        StridedLayout {
            shape: vec![7, 13, 2],
            strides: vec![65, 5, 1],
            offset: 3,
        },
        // Permutation of three axes.
        StridedLayout {
            shape: vec![5, 7, 13],
            strides: vec![1, 65, 5],
            offset: 0,
        },
        // Broadcast of a row.
        StridedLayout {
            shape: vec![4, 13],
            strides: vec![0, 1],
            offset: 13,
        },
        // A scalar.
        StridedLayout {
            shape: vec![],
            strides: vec![],
            offset: 17,
        },
        // Empty.
        StridedLayout {
            shape: vec![0, 4],
            strides: vec![4, 1],
            offset: 0,
        },
    ];
    for layout in &layouts {
        let got = gx.copy_strided(layout).unwrap().to_vec().unwrap();
        let want = cx.copy_strided(layout).into_vec();
        assert_eq!(got, want, "{layout:?}");
    }
}

#[test]
fn cat_columns_matches_cpu() {
    let Some(ctx) = ctx() else { return };
    for rows in [1usize, 7] {
        let cols = [3usize, 1, 13];
        let parts: Vec<Vec<f32>> = cols
            .iter()
            .enumerate()
            .map(|(i, c)| random(5000 + i as u64, rows * c, -1.0, 1.0))
            .collect();
        let gpu: Vec<GpuStorage> = parts.iter().map(|p| up(&ctx, p)).collect();
        let cpu: Vec<CpuStorage> = parts
            .iter()
            .map(|p| CpuStorage::from_vec(p.clone()))
            .collect();
        let gp: Vec<(&GpuStorage, usize)> = gpu.iter().zip(cols).collect();
        let cp: Vec<(&CpuStorage, usize)> = cpu.iter().zip(cols).collect();
        let got = GpuStorage::cat_columns(&gp, rows)
            .unwrap()
            .to_vec()
            .unwrap();
        assert_eq!(
            got,
            CpuStorage::cat_columns(&cp, rows).into_vec(),
            "rows {rows}"
        );
    }
}

#[test]
fn grids_beyond_65535_workgroups_cover_every_element() {
    let Some(ctx) = ctx() else { return };
    // 65,536 workgroups of 256 and a ragged tail: needs the second grid dimension.
    let len = 65_536 * 256 + 300;
    let ones = GpuStorage::full(&ctx, len, 1.0).unwrap();
    let got = ones
        .unary(UnaryOp::AddScalar(2.0))
        .unwrap()
        .to_vec()
        .unwrap();
    assert_eq!(got.len(), len);
    assert!(got.iter().all(|&v| v == 3.0));
}

#[test]
fn released_buffers_are_not_overwritten_by_uploads_before_pending_reads() {
    let Some(ctx) = ctx() else { return };
    // a's buffer is released while the recorded `neg` still reads it; the next upload of
    // the same size class must not land in it before that command runs.
    for round in 0..20 {
        let a_vals = random(6000 + round, 1000, 1.0, 2.0);
        let a = up(&ctx, &a_vals);
        let b = a.unary(UnaryOp::Neg).unwrap();
        drop(a);
        let c = up(&ctx, &vec![100.0; 1000]);
        let got = b.to_vec().unwrap();
        assert!(
            got.iter().zip(&a_vals).all(|(g, a)| *g == -a),
            "round {round}: neg read the later upload"
        );
        assert_eq!(c.to_vec().unwrap()[999], 100.0);
    }
}

#[test]
fn pool_reuses_buffers_across_a_long_batch() {
    if ctx().is_none() {
        return;
    }
    // A private context: other tests running in parallel must not move its counters.
    let ctx = GpuContext::new(true).unwrap();
    let x = up(&ctx, &random(7000, 1000, -1.0, 1.0));
    let mut acc = x.unary(UnaryOp::MulScalar(0.0)).unwrap();
    let (before, _) = ctx.pool_stats().unwrap();
    for _ in 0..1000 {
        let layout = broadcast(&[1000], &[1000]);
        acc = acc.binary(&x, BinaryOp::Add, &layout).unwrap();
    }
    let (after, _) = ctx.pool_stats().unwrap();
    let got = acc.to_vec().unwrap();
    // The same 1000 IEEE additions on the host: bit-identical.
    let xs = x.to_vec().unwrap();
    let mut want = vec![0.0f32; 1000];
    for _ in 0..1000 {
        want.iter_mut().zip(&xs).for_each(|(w, v)| *w += v);
    }
    assert_eq!(got, want, "1000 chained adds");
    // Other tests share the pool, so allow some slack; without reuse this would be ~1000.
    assert!(
        after - before < 100,
        "{} buffers created for 1000 adds",
        after - before
    );
}

#[test]
fn mixed_devices_and_bad_layouts_are_errors() {
    let Some(ctx) = ctx() else { return };
    let gpu = Storage::Gpu(up(&ctx, &[1.0, 2.0, 3.0]));
    let cpu = Storage::Cpu(CpuStorage::from_vec(vec![1.0, 2.0, 3.0]));
    let layout = broadcast(&[3], &[3]);
    let err = gpu.binary(&cpu, BinaryOp::Add, &layout).unwrap_err();
    assert!(matches!(err, Error::DeviceMismatch { .. }), "{err}");
    let err = cpu.matmul(&gpu, &plain(1, 1, 3, false, false)).unwrap_err();
    assert!(matches!(err, Error::DeviceMismatch { .. }), "{err}");
    // A layout reaching past the buffer is refused instead of reading garbage.
    let Storage::Gpu(g) = &gpu else {
        unreachable!()
    };
    let bad = StridedLayout {
        shape: vec![3],
        strides: vec![2],
        offset: 0,
    };
    assert!(g.copy_strided(&bad).is_err());
    let bad = ReduceDims {
        outer: 2,
        len: 2,
        inner: 1,
    };
    assert!(g.reduce(ReduceOp::Sum, bad).is_err());
    assert!(g.matmul(g, &plain(2, 2, 2, false, false)).is_err());
}

#[test]
fn storage_round_trips_and_devices_describe_the_adapter() {
    let Some(ctx) = ctx() else { return };
    let device = Device::Gpu(ctx.clone());
    let values = random(8000, 1234, -5.0, 5.0);
    let s = Storage::from_vec(values.clone(), &device).unwrap();
    assert_eq!(
        s.to_vec().unwrap(),
        values,
        "upload and readback are bit-exact"
    );
    assert!(s.device().same(&device));
    assert!(!s.device().same(&Device::Cpu));
    let back = s.to_device(&Device::Cpu).unwrap();
    assert_eq!(back.to_vec().unwrap(), values);
    let again = back.to_device(&device).unwrap().to_device(&device).unwrap();
    assert_eq!(again.to_vec().unwrap(), values);
    assert_eq!(
        Storage::full(5, 2.5, &device).unwrap().to_vec().unwrap(),
        vec![2.5; 5]
    );
    let name = &ctx.adapter_info().name;
    assert!(
        device.describe().starts_with(name.as_str()),
        "{}",
        device.describe()
    );
    // Every call shares the one context.
    assert!(Device::gpu_soft().unwrap().same(&device));
    if ctx.is_software() {
        let err = Device::gpu().unwrap_err().to_string();
        assert!(
            err.contains("no hardware GPU") && err.contains(name.as_str()),
            "{err}"
        );
    }
}

#[test]
fn storage_and_device_can_cross_threads() {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<GpuStorage>();
    send_sync::<Storage>();
    send_sync::<Device>();
    let Some(ctx) = ctx() else { return };
    let s = up(&ctx, &[1.0, 2.0]);
    let doubled = std::thread::scope(|scope| {
        scope
            .spawn(|| s.unary(UnaryOp::MulScalar(2.0)).unwrap().to_vec().unwrap())
            .join()
            .unwrap()
    });
    assert_eq!(doubled, vec![2.0, 4.0]);
}
