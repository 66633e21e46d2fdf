//! The fused ops of the backend contract on the wgpu device against the CPU backend, on
//! shapes that are not multiples of any tile or workgroup size: matmul with a bias
//! epilogue, a product accumulated into a running sum, block copies and in-place sums
//! (KV-cache appends, concatenation, gradient sums), layer-norm backward, attention over
//! a cache with spare rows, and a KV-cached decode that crosses the cache's regrowth.
//!
//! They run on whatever adapter `Device::gpu_soft()` opens (lavapipe included; hardware
//! only with `XEMBODY_DEVICE=gpu`). With none they print one line and pass, unless
//! `XEMBODY_REQUIRE_GPU=1`, which fails.

use crate::common::{assert_close, gpu_device, random_vec};
use std::sync::Once;
use xembody::backend::{BlockCopy, MatmulSpec, Storage};
use xembody::nn::{CausalSelfAttention, KvCache};
use xembody::rng::Rng;
use xembody::{Device, Tensor};

fn gpu() -> Option<Device> {
    static NOTE: Once = Once::new();
    gpu_device("fused-op", &NOTE)
}

fn on(dev: &Device, values: &[f32]) -> Storage {
    Storage::from_vec(values.to_vec(), dev).unwrap()
}

fn plain(m: usize, n: usize, k: usize, lhs_transposed: bool) -> MatmulSpec {
    MatmulSpec {
        batch: 1,
        m,
        n,
        k,
        lhs_batch_stride: 0,
        rhs_batch_stride: 0,
        lhs_transposed,
        rhs_transposed: false,
    }
}

/// (m, k, n) of every product case: ragged against the 32, 64 and 128 tiles, thin, wide,
/// an empty contraction and an empty output.
const PRODUCTS: [(usize, usize, usize); 9] = [
    (1, 1, 1),
    (33, 17, 65),
    (130, 64, 129),
    (257, 31, 3),
    (5, 300, 7),
    (129, 1, 257),
    (64, 64, 64),
    (9, 0, 11),
    (0, 5, 4),
];

#[test]
fn gpu_matmul_bias_matches_the_cpu() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    for (i, &(m, k, n)) in PRODUCTS.iter().enumerate() {
        let x = random_vec(m * k, -1.0, 1.0, 10 + i as u64);
        let w = random_vec(k * n, -1.0, 1.0, 20 + i as u64);
        let b = random_vec(n, -2.0, 2.0, 30 + i as u64);
        let spec = plain(m, n, k, false);
        let run = |d: &Device| {
            on(d, &x)
                .matmul_bias(&on(d, &w), &on(d, &b), &spec)
                .unwrap()
                .to_vec()
                .unwrap()
        };
        let (got, want) = (run(&dev), run(&cpu));
        assert_eq!(got.len(), m * n);
        assert_close(&format!("matmul_bias {m}x{k}x{n}"), &got, &want, 1e-5, 1e-4);
    }
    // A bias of the wrong length is an error on either device, not a read past its end.
    for d in [&dev, &cpu] {
        let err = on(d, &[1.0; 6])
            .matmul_bias(&on(d, &[1.0; 6]), &on(d, &[0.0; 2]), &plain(2, 3, 3, false))
            .unwrap_err();
        assert!(err.to_string().contains("bias"), "{err}");
    }
}

/// The product with a block of a fused weight's columns: on the device the block is
/// copied out, on the CPU read in place; both match, and a block past the weight's
/// columns is refused on either.
#[test]
fn gpu_matmul_bias_columns_matches_the_cpu() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    for (i, &(m, k, n)) in PRODUCTS.iter().enumerate() {
        // The block is columns n/3.. of a weight with n + n/3 + 2 columns.
        let (cols, start) = (n + n / 3 + 2, n / 3);
        let x = random_vec(m * k, -1.0, 1.0, 110 + i as u64);
        let w = random_vec(k * cols, -1.0, 1.0, 120 + i as u64);
        let b = random_vec(cols, -2.0, 2.0, 130 + i as u64);
        let spec = plain(m, n, k, false);
        let run = |d: &Device| {
            on(d, &x)
                .matmul_bias_columns(&on(d, &w), &on(d, &b), &spec, (start, cols))
                .unwrap()
                .to_vec()
                .unwrap()
        };
        let (got, want) = (run(&dev), run(&cpu));
        assert_eq!(got.len(), m * n);
        assert_close(
            &format!("matmul_bias_columns {m}x{k}x{n}"),
            &got,
            &want,
            1e-5,
            1e-4,
        );
    }
    for d in [&dev, &cpu] {
        let err = on(d, &[1.0; 6])
            .matmul_bias_columns(
                &on(d, &[1.0; 12]),
                &on(d, &[0.0; 4]),
                &plain(2, 3, 3, false),
                (2, 4),
            )
            .unwrap_err();
        assert!(err.to_string().contains("columns 2..5"), "{err}");
    }
}

#[test]
fn gpu_add_transposed_product_accumulates_like_the_cpu() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    for (i, &(m, k, n)) in PRODUCTS.iter().enumerate() {
        let lhs = random_vec(k * m, -1.0, 1.0, 40 + i as u64);
        let rhs = random_vec(k * n, -1.0, 1.0, 50 + i as u64);
        let start = random_vec(m * n, -3.0, 3.0, 60 + i as u64);
        let run = |d: &Device| {
            let mut acc = on(d, &start);
            // Twice: the second product lands on the first's sum.
            for _ in 0..2 {
                acc.add_transposed_product(&on(d, &lhs), &on(d, &rhs), (m, n, k))
                    .unwrap();
            }
            acc.to_vec().unwrap()
        };
        let (got, want) = (run(&dev), run(&cpu));
        assert_close(
            &format!("acc += 2 lhs^T rhs {m}x{k}x{n}"),
            &got,
            &want,
            2e-5,
            1e-4,
        );
        // And the sum is the start plus twice the product, not just the product.
        let product = on(&cpu, &lhs)
            .matmul(&on(&cpu, &rhs), &plain(m, n, k, true))
            .unwrap()
            .to_vec()
            .unwrap();
        let expected: Vec<f32> = start
            .iter()
            .zip(&product)
            .map(|(s, p)| s + 2.0 * p)
            .collect();
        assert_close("accumulated sum", &got, &expected, 2e-5, 1e-4);
    }
}

#[test]
fn gpu_block_copies_and_sums_match_the_cpu() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    let blocks = [
        // A KV-cache append: 6 heads of 3 rows x 5 values after 17 rows of 40 per head.
        BlockCopy {
            rows: 6,
            cols: 15,
            src_offset: 0,
            src_stride: 15,
            dst_offset: 17 * 5,
            dst_stride: 40 * 5,
            add: false,
        },
        // A regrowth: the first 17 rows of 40-row heads into 80-row heads.
        BlockCopy {
            rows: 6,
            cols: 85,
            src_offset: 0,
            src_stride: 200,
            dst_offset: 0,
            dst_stride: 400,
            add: false,
        },
        // A ragged strided sum at offsets on both sides.
        BlockCopy {
            rows: 37,
            cols: 13,
            src_offset: 3,
            src_stride: 19,
            dst_offset: 7,
            dst_stride: 21,
            add: true,
        },
        // Whole-buffer sums (one run) and copies, past one workgroup.
        BlockCopy::whole(1000, true),
        BlockCopy::whole(1000, false),
        BlockCopy::whole(0, true),
    ];
    for (i, block) in blocks.iter().enumerate() {
        let src_len =
            block.src_offset + block.rows.saturating_sub(1) * block.src_stride + block.cols;
        let dst_len =
            block.dst_offset + block.rows.saturating_sub(1) * block.dst_stride + block.cols;
        let src = random_vec(src_len, -1.0, 1.0, 70 + i as u64);
        let dst = random_vec(dst_len + 5, -1.0, 1.0, 80 + i as u64);
        let run = |d: &Device| {
            let mut out = on(d, &dst);
            out.copy_block_into(&on(d, &src), block).unwrap();
            out.to_vec().unwrap()
        };
        let (got, want) = (run(&dev), run(&cpu));
        // Copies and single additions are exact in IEEE arithmetic on both devices.
        assert_eq!(got, want, "block {block:?}");
        let touched = (0..block.rows)
            .flat_map(|r| (0..block.cols).map(move |c| block.dst_offset + r * block.dst_stride + c))
            .collect::<std::collections::HashSet<_>>();
        for (j, (g, d0)) in got.iter().zip(&dst).enumerate() {
            if !touched.contains(&j) {
                assert_eq!(g, d0, "block {block:?} wrote outside itself at {j}");
            }
        }
    }
    // add_assign is the whole-buffer sum.
    let (a, b) = (
        random_vec(777, -1.0, 1.0, 90),
        random_vec(777, -1.0, 1.0, 91),
    );
    let mut acc = on(&dev, &a);
    acc.add_assign(&on(&dev, &b)).unwrap();
    let want: Vec<f32> = a.iter().zip(&b).map(|(x, y)| x + y).collect();
    assert_eq!(acc.to_vec().unwrap(), want);
    // Blocks that leave either buffer, and overlapping destination rows, are errors.
    for bad in [
        BlockCopy {
            rows: 2,
            cols: 4,
            src_offset: 0,
            src_stride: 4,
            dst_offset: 3,
            dst_stride: 4,
            add: false,
        },
        BlockCopy {
            rows: 3,
            cols: 4,
            src_offset: 0,
            src_stride: 2,
            dst_offset: 0,
            dst_stride: 2,
            add: false,
        },
    ] {
        for d in [&dev, &cpu] {
            let mut out = on(d, &[0.0; 10]);
            let err = out.copy_block_into(&on(d, &[1.0; 8]), &bad).unwrap_err();
            assert!(err.to_string().contains("block copy"), "{err}");
            assert_eq!(
                out.to_vec().unwrap(),
                vec![0.0; 10],
                "a refused block wrote"
            );
        }
    }
    let mut short = on(&dev, &[0.0; 3]);
    assert!(short.add_assign(&on(&dev, &[1.0; 4])).is_err());
}

#[test]
fn gpu_layer_norm_backward_matches_the_cpu() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    // Columns below, at and past the 256-thread workgroup and its multiples; rows past
    // one column-kernel workgroup; and no rows.
    for (i, &(rows, cols)) in [
        (1usize, 1usize),
        (7, 300),
        (130, 257),
        (3, 1000),
        (65, 64),
        (300, 5),
        (0, 9),
    ]
    .iter()
    .enumerate()
    {
        let x = random_vec(rows * cols, -2.0, 2.0, 100 + i as u64);
        let w = random_vec(cols, 0.5, 1.5, 110 + i as u64);
        let g = random_vec(rows * cols, -1.0, 1.0, 120 + i as u64);
        let run = |d: &Device| {
            let (dx, dw, db) = on(d, &x)
                .layer_norm_backward(&on(d, &w), &on(d, &g), rows, cols, 1e-5)
                .unwrap();
            [
                dx.to_vec().unwrap(),
                dw.to_vec().unwrap(),
                db.to_vec().unwrap(),
            ]
        };
        let (got, want) = (run(&dev), run(&cpu));
        for (name, (a, b)) in ["dx", "dw", "db"].iter().zip(got.iter().zip(&want)) {
            // Sums over up to 300 rows in another order: relative error ~ rows * eps.
            assert_close(
                &format!("layer_norm backward {name} [{rows}, {cols}]"),
                a,
                b,
                5e-5,
                5e-4,
            );
        }
    }
    // Through autograd: a tensor graph on the GPU takes the fused kernel too.
    let (rows, cols) = (33, 70);
    let x = random_vec(rows * cols, -1.0, 1.0, 130);
    let w = random_vec(cols, 0.5, 1.5, 131);
    let b = random_vec(cols, -0.5, 0.5, 132);
    let mix = random_vec(rows * cols, -1.0, 1.0, 133);
    let grads = |d: &Device| {
        let xt = Tensor::var(x.clone(), &[rows, cols], d).unwrap();
        let wt = Tensor::var(w.clone(), &[cols], d).unwrap();
        let bt = Tensor::var(b.clone(), &[cols], d).unwrap();
        let m = Tensor::from_vec(mix.clone(), &[rows, cols], d).unwrap();
        let loss = xt
            .layer_norm(&wt, &bt, 1e-5)
            .unwrap()
            .mul(&m)
            .unwrap()
            .sum_all()
            .unwrap();
        let g = loss.backward().unwrap();
        [&xt, &wt, &bt].map(|t| g.get(t).unwrap().to_vec().unwrap())
    };
    for (name, (a, b)) in ["dx", "dw", "db"]
        .iter()
        .zip(grads(&dev).iter().zip(&grads(&cpu)))
    {
        assert_close(&format!("autograd layer_norm {name}"), a, b, 5e-5, 5e-4);
    }
}

#[test]
fn gpu_attention_over_cache_rows_with_spare_capacity_matches_the_cpu() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    // (new rows, cached keys, capacity per head, head_dim): spare rows hold noise that
    // must never be read.
    for &(t_new, kv_len, cap, d) in &[
        (1usize, 1usize, 16usize, 8usize),
        (1, 70, 128, 32),
        (5, 33, 64, 5),
        (3, 20, 21, 16),
    ] {
        let (b, h) = (2, 3);
        let q = random_vec(b * h * t_new * d, -1.0, 1.0, 140);
        let k = random_vec(b * h * cap * d, -1.0, 1.0, 141);
        let v = random_vec(b * h * cap * d, -1.0, 1.0, 142);
        let offset = kv_len - t_new;
        let run = |dev: &Device| {
            let qt = Tensor::from_vec(q.clone(), &[b, h, t_new, d], dev).unwrap();
            let kt = Tensor::from_vec(k.clone(), &[b, h, cap, d], dev).unwrap();
            let vt = Tensor::from_vec(v.clone(), &[b, h, cap, d], dev).unwrap();
            qt.attention_with_cache_rows(&kt, &vt, kv_len, 0.4, offset)
                .unwrap()
                .to_vec()
                .unwrap()
        };
        assert_close(
            &format!("cache rows t_new={t_new} kv_len={kv_len} cap={cap} d={d}"),
            &run(&dev),
            &run(&cpu),
            1e-5,
            1e-4,
        );
    }
}

#[test]
fn gpu_kv_cached_decode_matches_the_full_forward_across_regrowth() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    let (batch, steps, width, heads) = (3, 40, 24, 4);
    let x = random_vec(batch * steps * width, -1.0, 1.0, 150);
    let decode = |d: &Device| {
        // The same weights on both devices: one seeded initialisation each.
        let layer = CausalSelfAttention::new("attn", width, heads, &mut Rng::new(7), d).unwrap();
        let xs = Tensor::from_vec(x.clone(), &[batch, steps, width], d).unwrap();
        let full = layer.forward(&xs).unwrap().to_vec().unwrap();
        let mut cache = KvCache::new();
        let mut rows = vec![Vec::new(); batch];
        // One position at a time: capacities 16, 32 and 64 are all passed through.
        for t in 0..steps {
            let step = xs.narrow(1, t, 1).unwrap();
            let y = layer
                .forward_cached(&step, &mut cache)
                .unwrap()
                .to_vec()
                .unwrap();
            for (bi, r) in rows.iter_mut().enumerate() {
                r.extend_from_slice(&y[bi * width..(bi + 1) * width]);
            }
        }
        assert_eq!(cache.len(), steps);
        (full, rows.concat())
    };
    let (full_gpu, cached_gpu) = decode(&dev);
    let (full_cpu, cached_cpu) = decode(&cpu);
    assert_close("gpu cached vs gpu full", &cached_gpu, &full_gpu, 1e-5, 1e-4);
    assert_close(
        "gpu cached vs cpu cached",
        &cached_gpu,
        &cached_cpu,
        1e-5,
        1e-4,
    );
    assert_close("gpu full vs cpu full", &full_gpu, &full_cpu, 1e-5, 1e-4);
}
