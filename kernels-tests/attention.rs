//! Fused causal attention against a materialised f64 reference, gradients, KV cache.

use crate::common::{assert_close, check_gradients, max_abs_diff, random_vec};
use xembody::{Device, Result, Tensor};

/// softmax(q k^T scale + causal mask) v in f64 with the full score matrix;
/// q `[bh, tq, d]`, k and v `[bh, tk, d]`, query i sees keys `0..=offset + i`.
pub fn naive_attention(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    (bh, tq, tk, d): (usize, usize, usize, usize),
    scale: f32,
    offset: usize,
) -> Vec<f32> {
    let mut out = vec![0.0f32; bh * tq * d];
    for b in 0..bh {
        let mut scores = vec![f64::NEG_INFINITY; tq * tk];
        for i in 0..tq {
            for j in 0..(offset + i + 1).min(tk) {
                let mut s = 0.0f64;
                for x in 0..d {
                    s += q[(b * tq + i) * d + x] as f64 * k[(b * tk + j) * d + x] as f64;
                }
                scores[i * tk + j] = s * scale as f64;
            }
        }
        for i in 0..tq {
            let row = &scores[i * tk..(i + 1) * tk];
            let max = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let p: Vec<f64> = row.iter().map(|s| (s - max).exp()).collect();
            let sum: f64 = p.iter().sum();
            for x in 0..d {
                let mut acc = 0.0f64;
                for j in 0..tk {
                    acc += p[j] * v[(b * tk + j) * d + x] as f64;
                }
                out[(b * tq + i) * d + x] = (acc / sum) as f32;
            }
        }
    }
    out
}

/// The same attention in tensor ops (materialised scores, mask, softmax) for autograd.
fn composed_attention(q: &Tensor, k: &Tensor, v: &Tensor, scale: f32) -> Result<Tensor> {
    let t = q.shape()[2];
    let mut mask = vec![0.0f32; t * t];
    for i in 0..t {
        for j in i + 1..t {
            mask[i * t + j] = -1e9;
        }
    }
    let mask = Tensor::from_vec(mask, &[t, t], q.device())?;
    q.matmul_ex(k, false, true)?
        .mul_scalar(scale)?
        .add(&mask)?
        .softmax()?
        .matmul(v)
}

fn qkv(shape: &[usize], seed: u64) -> Vec<Vec<f32>> {
    let n = shape.iter().product();
    (0..3).map(|i| random_vec(n, -1.0, 1.0, seed + i)).collect()
}

#[test]
fn attention_matches_materialised_reference_on_ragged_sizes() {
    let dev = Device::cpu();
    let mut worst = 0.0f32;
    let grid = [1usize, 2, 3, 4, 5, 7, 63, 64, 65, 129, 300]
        .iter()
        .flat_map(|&t| [16usize, 32, 64].map(|d| (t, d)))
        // Head sizes that are not multiples of the 8-wide accumulators.
        .chain([(33, 5), (70, 100), (9, 1)]);
    for (t, d) in grid {
        {
            let shape = [2, 2, t, d];
            let x = qkv(&shape, (t * 100 + d) as u64);
            let scale = 1.0 / (d as f32).sqrt();
            let (q, k, v) = (
                Tensor::from_vec(x[0].clone(), &shape, &dev).unwrap(),
                Tensor::from_vec(x[1].clone(), &shape, &dev).unwrap(),
                Tensor::from_vec(x[2].clone(), &shape, &dev).unwrap(),
            );
            let got = q.causal_attention(&k, &v, scale).unwrap().to_vec().unwrap();
            let want = naive_attention(&x[0], &x[1], &x[2], (4, t, t, d), scale, 0);
            assert_close(&format!("attention t={t} d={d}"), &got, &want, 2e-6, 1e-5);
            worst = worst.max(max_abs_diff(&got, &want));
        }
    }
    println!("causal_attention forward: max |fused - f64 reference| = {worst:.2e}");
}

#[test]
fn attention_large_scores_stay_finite() {
    // Scores of +-400: the online softmax must rescale, not overflow.
    let dev = Device::cpu();
    let shape = [1, 1, 70, 16];
    let x = qkv(&shape, 7);
    let q: Vec<f32> = x[0].iter().map(|a| a * 20.0).collect();
    let k: Vec<f32> = x[1].iter().map(|a| a * 20.0).collect();
    let got = Tensor::from_vec(q.clone(), &shape, &dev)
        .unwrap()
        .causal_attention(
            &Tensor::from_vec(k.clone(), &shape, &dev).unwrap(),
            &Tensor::from_vec(x[2].clone(), &shape, &dev).unwrap(),
            1.0,
        )
        .unwrap()
        .to_vec()
        .unwrap();
    let want = naive_attention(&q, &k, &x[2], (1, 70, 70, 16), 1.0, 0);
    assert_close("attention with scores of ~400", &got, &want, 1e-5, 1e-4);
}

#[test]
fn attention_gradients_match_finite_differences() {
    for (shape, scale) in [([1, 2, 5, 3], 0.7f32), ([2, 1, 3, 4], 0.5)] {
        let x = qkv(&shape, 40);
        check_gradients(
            &format!("causal_attention {shape:?}"),
            &[
                (x[0].clone(), shape.to_vec()),
                (x[1].clone(), shape.to_vec()),
                (x[2].clone(), shape.to_vec()),
            ],
            |t| t[0].causal_attention(&t[1], &t[2], scale),
            1e-2,
            5e-3,
        );
    }
    // KV-cache form: 3 new rows at offset 2 against 6 cached keys (key 5 unseen).
    let (qs, ks) = ([1, 2, 3, 4], [1, 2, 6, 4]);
    check_gradients(
        "attention_with_cache",
        &[
            (random_vec(24, -1.0, 1.0, 50), qs.to_vec()),
            (random_vec(48, -1.0, 1.0, 51), ks.to_vec()),
            (random_vec(48, -1.0, 1.0, 52), ks.to_vec()),
        ],
        |t| t[0].attention_with_cache(&t[1], &t[2], 0.6, 2),
        1e-2,
        5e-3,
    );
}

#[test]
fn attention_backward_matches_autograd_of_materialised_attention() {
    let dev = Device::cpu();
    let mut worst = 0.0f32;
    for &(t, d) in &[(1usize, 16usize), (7, 16), (65, 32), (129, 16)] {
        let shape = [2, 1, t, d];
        let x = qkv(&shape, 60 + t as u64);
        let w = Tensor::from_vec(random_vec(2 * t * d, -1.0, 1.0, 61), &shape, &dev).unwrap();
        let scale = 1.0 / (d as f32).sqrt();
        let grads_of = |fused: bool| -> Vec<Vec<f32>> {
            let vars: Vec<Tensor> = x
                .iter()
                .map(|v| Tensor::var(v.clone(), &shape, &dev).unwrap())
                .collect();
            let out = if fused {
                vars[0].causal_attention(&vars[1], &vars[2], scale)
            } else {
                composed_attention(&vars[0], &vars[1], &vars[2], scale)
            }
            .unwrap();
            let g = out.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
            vars.iter()
                .map(|v| g.get(v).unwrap().to_vec().unwrap())
                .collect()
        };
        let (fused, composed) = (grads_of(true), grads_of(false));
        for (name, (a, b)) in ["dq", "dk", "dv"].iter().zip(fused.iter().zip(&composed)) {
            assert_close(&format!("{name} t={t} d={d}"), a, b, 1e-5, 1e-4);
            worst = worst.max(max_abs_diff(a, b));
        }
    }
    println!("causal_attention backward: max |fused - autograd of materialised| = {worst:.2e}");
}

#[test]
fn incremental_attention_equals_full() {
    let dev = Device::cpu();
    let (t, d) = (37, 16);
    let shape = [2, 3, t, d];
    let x = qkv(&shape, 70);
    let [q, k, v] = [0, 1, 2].map(|i| Tensor::from_vec(x[i].clone(), &shape, &dev).unwrap());
    let full = q.causal_attention(&k, &v, 0.25).unwrap();
    // Same numerics, not necessarily the same bits: the GEMM tiles differ in row count.
    let mut worst = 0.0f32;
    // A block of new rows against the whole cache.
    for split in [0, 1, 20, 33, 34, 36] {
        let q_new = q.narrow(2, split, t - split).unwrap();
        let inc = q_new.attention_with_cache(&k, &v, 0.25, split).unwrap();
        let want = full.narrow(2, split, t - split).unwrap();
        let (a, b) = (inc.to_vec().unwrap(), want.to_vec().unwrap());
        assert_close(&format!("split {split}"), &a, &b, 1e-6, 1e-6);
        worst = worst.max(max_abs_diff(&a, &b));
    }
    // Token by token with a growing cache, as generation runs it.
    for i in [0, 5, 36] {
        let q_i = q.narrow(2, i, 1).unwrap();
        let (k_c, v_c) = (
            k.narrow(2, 0, i + 1).unwrap(),
            v.narrow(2, 0, i + 1).unwrap(),
        );
        let inc = q_i.attention_with_cache(&k_c, &v_c, 0.25, i).unwrap();
        let (a, b) = (
            inc.to_vec().unwrap(),
            full.narrow(2, i, 1).unwrap().to_vec().unwrap(),
        );
        assert_close(&format!("token {i}"), &a, &b, 1e-6, 1e-6);
        worst = worst.max(max_abs_diff(&a, &b));
    }
    println!("attention_with_cache: max |incremental - full| = {worst:.2e}");
}

#[test]
fn attention_rejects_bad_shapes() {
    let dev = Device::cpu();
    let z = |s: &[usize]| Tensor::zeros(s, &dev).unwrap();
    let a = z(&[1, 2, 4, 8]);
    assert!(a
        .causal_attention(&z(&[1, 2, 4, 4]), &z(&[1, 2, 4, 4]), 1.0)
        .is_err());
    assert!(a
        .causal_attention(&z(&[1, 2, 5, 8]), &z(&[1, 2, 5, 8]), 1.0)
        .is_err());
    assert!(a
        .causal_attention(&z(&[1, 3, 4, 8]), &z(&[1, 3, 4, 8]), 1.0)
        .is_err());
    assert!(z(&[2, 4, 8]).causal_attention(&a, &a, 1.0).is_err());
    assert!(a
        .attention_with_cache(&z(&[1, 2, 6, 8]), &z(&[1, 2, 6, 8]), 1.0, 3)
        .is_err());
    assert!(a
        .attention_with_cache(&z(&[1, 2, 6, 8]), &z(&[1, 2, 6, 8]), 1.0, 2)
        .is_ok());
    let err = a
        .causal_attention(&a, &a, f32::NAN)
        .unwrap_err()
        .to_string();
    assert!(err.contains("causal_attention"), "{err}");
}

#[test]
fn packed_attention_matches_split_heads_forward_and_backward() {
    // The packed kernel reads q, k, v in place from [batch, time, 3 * heads * d] and
    // writes [batch, time, heads * d]; the reference splits the projection, moves heads
    // to [batch, heads, time, d], runs the dense fused kernel (checked against f64
    // above) and merges back. The last shape is large enough to run in parallel and has
    // a time axis past two 64-row blocks.
    let dev = Device::cpu();
    for &(b, t, heads, d) in &[
        (1usize, 1usize, 1usize, 4usize),
        (2, 70, 3, 5),
        (2, 130, 2, 16),
    ] {
        let width = heads * d;
        let x = random_vec(b * t * 3 * width, -1.0, 1.0, 300 + t as u64);
        let w = Tensor::from_vec(
            random_vec(b * t * width, -1.0, 1.0, 301),
            &[b, t, width],
            &dev,
        )
        .unwrap();
        let scale = 1.0 / (d as f32).sqrt();
        let run = |packed: bool| -> (Vec<f32>, Vec<f32>) {
            let qkv = Tensor::var(x.clone(), &[b, t, 3 * width], &dev).unwrap();
            let out = if packed {
                qkv.causal_attention_packed(heads, scale).unwrap()
            } else {
                let part = |i: usize| {
                    qkv.narrow(2, i * width, width)
                        .unwrap()
                        .reshape(&[b, t, heads, d])
                        .unwrap()
                        .transpose(1, 2)
                        .unwrap()
                };
                part(0)
                    .causal_attention(&part(1), &part(2), scale)
                    .unwrap()
                    .transpose(1, 2)
                    .unwrap()
                    .reshape(&[b, t, width])
                    .unwrap()
            };
            assert_eq!(out.shape(), &[b, t, width]);
            let g = out.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
            (
                out.to_vec().unwrap(),
                g.get(&qkv).unwrap().to_vec().unwrap(),
            )
        };
        let ((out_p, grad_p), (out_s, grad_s)) = (run(true), run(false));
        let what = format!("b={b} t={t} heads={heads} d={d}");
        assert_close(&format!("output {what}"), &out_p, &out_s, 1e-6, 1e-5);
        assert_close(&format!("d qkv {what}"), &grad_p, &grad_s, 1e-6, 1e-5);
    }
    let x = Tensor::zeros(&[2, 3, 12], &dev).unwrap();
    assert!(
        x.causal_attention_packed(5, 1.0).is_err(),
        "12 is not 3 x 5 x d"
    );
    assert!(x.causal_attention_packed(0, 1.0).is_err(), "no heads");
    assert!(x.causal_attention_packed(2, f32::NAN).is_err(), "scale");
    assert!(Tensor::zeros(&[6, 12], &dev)
        .unwrap()
        .causal_attention_packed(2, 1.0)
        .is_err());
}
