//! The model kernels on the wgpu device against the CPU reference: attention (forward,
//! backward, KV cache), Philox draws (bit-identical), reparameterisation, eigh, Adam.
//!
//! They run on whatever adapter `Device::gpu_soft()` opens (lavapipe included; hardware
//! only with `XEMBODY_DEVICE=gpu`). With none they print one line and pass, unless
//! `XEMBODY_REQUIRE_GPU=1`, which fails.

use crate::attention::naive_attention;
use crate::common::{assert_close, gpu_device, max_abs_diff, random_vec};
use crate::eigh::{residuals, with_spectrum};
use std::sync::Once;
use xembody::nn::{Adam, AdamConfig, Param};
use xembody::{Device, Tensor};

fn gpu() -> Option<Device> {
    static NOTE: Once = Once::new();
    gpu_device("model-kernel", &NOTE)
}

/// How many elements of two same-length tensors differ in their bits.
fn differing_bits(a: &Tensor, b: &Tensor) -> usize {
    let (a, b) = (a.to_vec().unwrap(), b.to_vec().unwrap());
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(&b)
        .filter(|(x, y)| x.to_bits() != y.to_bits())
        .count()
}

#[test]
fn gpu_randn_is_bit_identical_to_cpu() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    let mut cases = 0;
    for &(len, seed, offset) in &[
        (1usize, 0u64, 0u64),
        (3, 1, 0),
        (4, 42, 7),
        (5, 0xdead_beef_1234_5678, 1 << 40),
        (1023, u64::MAX, u64::MAX),
        (100_003, 2026, 3),
    ] {
        let draw = |d: &Device| Tensor::randn(&[len], seed, offset, d).unwrap();
        let differing = differing_bits(&draw(&dev), &draw(&cpu));
        assert_eq!(
            differing, 0,
            "len {len} seed {seed:#x} offset {offset:#x}: {differing} draws differ in their bits"
        );
        cases += 1;
    }
    println!("gpu randn: {cases} cases bit-identical to the CPU");
}

#[test]
fn gpu_randn_from_is_bit_identical_to_cpu_at_unaligned_starts() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    let mut cases = 0;
    for start in [0u64, 1, 2, 3, 5, 31 * 992, (1 << 34) - 1031] {
        for len in [1usize, 2, 3, 4, 6, 31 * 8, 1027] {
            let draw = |d: &Device| Tensor::randn_from(&[len], 77, 3, start, d).unwrap();
            let differing = differing_bits(&draw(&dev), &draw(&cpu));
            assert_eq!(
                differing, 0,
                "start {start} len {len}: {differing} draws differ"
            );
            cases += 1;
        }
    }
    println!("gpu randn_from: {cases} unaligned spans bit-identical to the CPU");
}

#[test]
fn gpu_reparameterize_matches_cpu_values_and_gradients() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    let shape = [7, 13];
    let mu = random_vec(91, -1.0, 1.0, 100);
    let lv = random_vec(91, -3.0, 1.0, 101);
    let w = random_vec(91, -1.0, 1.0, 102);
    let run = |d: &Device| {
        let m = Tensor::var(mu.clone(), &shape, d).unwrap();
        let l = Tensor::var(lv.clone(), &shape, d).unwrap();
        let z = Tensor::reparameterize(&m, &l, 5, 9).unwrap();
        let wt = Tensor::from_vec(w.clone(), &shape, d).unwrap();
        let g = z.mul(&wt).unwrap().sum_all().unwrap().backward().unwrap();
        (
            z.to_vec().unwrap(),
            g.get(&m).unwrap().to_vec().unwrap(),
            g.get(&l).unwrap().to_vec().unwrap(),
        )
    };
    let (zg, dmg, dlg) = run(&dev);
    let (zc, dmc, dlc) = run(&cpu);
    assert_close("gpu reparameterize", &zg, &zc, 1e-6, 1e-6);
    assert_close("gpu d mu", &dmg, &dmc, 1e-6, 1e-6);
    assert_close("gpu d logvar", &dlg, &dlc, 1e-6, 1e-6);
    println!(
        "gpu reparameterize: max |gpu - cpu| = {:.2e}",
        max_abs_diff(&zg, &zc)
    );
}

#[test]
fn gpu_attention_matches_cpu_forward_backward_and_cache() {
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    let (mut worst_fwd, mut worst_bwd, mut cases) = (0.0f32, 0.0f32, 0);
    let grid = [1usize, 7, 65, 129, 300]
        .iter()
        .flat_map(|&t| [16usize, 32, 64].map(|d| (t, d)))
        // Odd head sizes: tiles of 1536 / d rows that do not divide the time axis.
        .chain([(33, 5), (70, 100), (9, 128)]);
    for (t, d) in grid {
        {
            let shape = [1, 2, t, d];
            let n = 2 * t * d;
            let x: Vec<Vec<f32>> = (0..4)
                .map(|i| random_vec(n, -1.0, 1.0, (t * d) as u64 + i))
                .collect();
            let scale = 1.0 / (d as f32).sqrt();
            let run = |dev: &Device| {
                let v: Vec<Tensor> = x[..3]
                    .iter()
                    .map(|a| Tensor::var(a.clone(), &shape, dev).unwrap())
                    .collect();
                let out = v[0].causal_attention(&v[1], &v[2], scale).unwrap();
                let w = Tensor::from_vec(x[3].clone(), &shape, dev).unwrap();
                let g = out.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
                let grads: Vec<Vec<f32>> = v
                    .iter()
                    .map(|t| g.get(t).unwrap().to_vec().unwrap())
                    .collect();
                (out.to_vec().unwrap(), grads)
            };
            let (og, gg) = run(&dev);
            let (oc, gc) = run(&cpu);
            let want = naive_attention(&x[0], &x[1], &x[2], (2, t, t, d), scale, 0);
            assert_close(&format!("gpu attention t={t} d={d}"), &og, &oc, 1e-5, 1e-4);
            assert_close(
                &format!("gpu attention t={t} d={d} vs f64"),
                &og,
                &want,
                1e-5,
                1e-4,
            );
            worst_fwd = worst_fwd.max(max_abs_diff(&og, &want));
            for (name, (a, b)) in ["dq", "dk", "dv"].iter().zip(gg.iter().zip(&gc)) {
                assert_close(&format!("gpu {name} t={t} d={d}"), a, b, 2e-5, 2e-4);
                worst_bwd = worst_bwd.max(max_abs_diff(a, b));
            }
            cases += 1;
        }
    }
    // KV-cache form: new rows at an offset into a longer cache (and a key nobody sees).
    for &(t_new, t_total, offset, d) in &[
        (1usize, 1usize, 0usize, 16usize),
        (1, 70, 69, 32),
        (5, 130, 120, 64),
        (3, 20, 10, 16),
    ] {
        let q = random_vec(2 * t_new * d, -1.0, 1.0, 200);
        let k = random_vec(2 * t_total * d, -1.0, 1.0, 201);
        let v = random_vec(2 * t_total * d, -1.0, 1.0, 202);
        let (qs, ks) = ([2, 1, t_new, d], [2, 1, t_total, d]);
        let run = |dev: &Device| {
            let qt = Tensor::from_vec(q.clone(), &qs, dev).unwrap();
            let kt = Tensor::from_vec(k.clone(), &ks, dev).unwrap();
            let vt = Tensor::from_vec(v.clone(), &ks, dev).unwrap();
            qt.attention_with_cache(&kt, &vt, 0.3, offset)
                .unwrap()
                .to_vec()
                .unwrap()
        };
        assert_close(
            &format!("gpu cache t_new={t_new} t_total={t_total}"),
            &run(&dev),
            &run(&cpu),
            1e-5,
            1e-4,
        );
        cases += 1;
    }
    println!("gpu attention: {cases} cases; max |gpu - f64 reference| forward {worst_fwd:.2e}, max |gpu - cpu| backward {worst_bwd:.2e}");
}

#[test]
fn gpu_packed_attention_matches_the_cpu_packed_kernel() {
    // On the GPU the packed form is composed from layout ops and the dense kernel; on the
    // CPU it is one kernel reading the projection in place. Both must agree, gradient too.
    let Some(dev) = gpu() else { return };
    let cpu = Device::cpu();
    for &(b, t, heads, d) in &[
        (1usize, 1usize, 1usize, 4usize),
        (2, 70, 3, 5),
        (1, 130, 4, 32),
    ] {
        let width = heads * d;
        let x = random_vec(b * t * 3 * width, -1.0, 1.0, 400 + t as u64);
        let w = random_vec(b * t * width, -1.0, 1.0, 401);
        let run = |dev: &Device| {
            let qkv = Tensor::var(x.clone(), &[b, t, 3 * width], dev).unwrap();
            let out = qkv.causal_attention_packed(heads, 0.4).unwrap();
            let wt = Tensor::from_vec(w.clone(), &[b, t, width], dev).unwrap();
            let g = out.mul(&wt).unwrap().sum_all().unwrap().backward().unwrap();
            (
                out.to_vec().unwrap(),
                g.get(&qkv).unwrap().to_vec().unwrap(),
            )
        };
        let ((og, gg), (oc, gc)) = (run(&dev), run(&cpu));
        let what = format!("b={b} t={t} heads={heads} d={d}");
        assert_close(
            &format!("gpu packed attention {what}"),
            &og,
            &oc,
            1e-5,
            1e-4,
        );
        assert_close(&format!("gpu packed d qkv {what}"), &gg, &gc, 2e-5, 2e-4);
    }
}

#[test]
fn gpu_eigh_matches_cpu_and_decomposes() {
    let Some(dev) = gpu() else { return };
    let (mut worst_val, mut worst_rec, mut worst_orth, mut cases) = (0.0f64, 0.0f64, 0.0f64, 0);
    for &n in &[1usize, 2, 5, 8, 17, 32, 33, 64, 128] {
        let spectra: [Vec<f64>; 3] = [
            (0..n).map(|i| 0.5 + 9.5 * i as f64 / n as f64).collect(),
            (0..n)
                .map(|i| if i % 2 == 0 { 0.0 } else { 1.0 + i as f64 })
                .collect(),
            (0..n)
                .map(|i| [-2.0, 1.0, 3.0][i % 3] + 1e-4 * (i / 3) as f64 / n as f64)
                .collect(),
        ];
        for spectrum in spectra {
            let a = with_spectrum(&spectrum, n as u64 + 40);
            let (lg, vg) = Tensor::from_vec(a.clone(), &[n, n], &dev)
                .unwrap()
                .eigh()
                .unwrap();
            let (lg, vg) = (lg.to_vec().unwrap(), vg.to_vec().unwrap());
            let (lc, _) = Tensor::from_vec(a.clone(), &[n, n], &Device::cpu())
                .unwrap()
                .eigh()
                .unwrap();
            let lc = lc.to_vec().unwrap();
            let scale = lc.iter().fold(1e-30f32, |m, x| m.max(x.abs())) as f64;
            let val = lg
                .iter()
                .zip(&lc)
                .map(|(a, b)| (a - b).abs() as f64 / scale)
                .fold(0.0, crate::common::worst_of);
            let (rec, orth) = residuals(&a, &lg, &vg, n);
            // f32 Jacobi: rounding of ~10 n rotations per entry, so errors grow like n ulps.
            let tol_val = 1e-7 * n as f64 + 1e-6;
            let tol_vec = 2.5e-7 * n as f64 + 1e-6;
            assert!(
                val < tol_val,
                "gpu eigh n={n}: eigenvalues differ by {val:.2e} (rel.)"
            );
            assert!(rec < tol_vec, "gpu eigh n={n}: reconstruction {rec:.2e}");
            assert!(orth < tol_vec, "gpu eigh n={n}: orthogonality {orth:.2e}");
            worst_val = worst_val.max(val);
            worst_rec = worst_rec.max(rec);
            worst_orth = worst_orth.max(orth);
            cases += 1;
        }
    }
    // A batch of 64 matrices of order 32 with well-separated spectra: canonicalised
    // eigenvectors agree with the CPU's, matrix by matrix.
    let n = 32;
    let flat: Vec<f32> = (0..64)
        .flat_map(|b| {
            with_spectrum(
                &(0..n)
                    .map(|i| (i as f64 + 1.0) * (1.0 + b as f64 / 64.0))
                    .collect::<Vec<_>>(),
                b + 500,
            )
        })
        .collect();
    let run = |d: &Device| {
        let (l, v) = Tensor::from_vec(flat.clone(), &[64, n, n], d)
            .unwrap()
            .eigh()
            .unwrap();
        (
            l.to_vec().unwrap(),
            v.canonicalize_eigenvector_signs()
                .unwrap()
                .to_vec()
                .unwrap(),
        )
    };
    let (lg, vg) = run(&dev);
    let (lc, vc) = run(&Device::cpu());
    assert_close("gpu eigh batch 64 values", &lg, &lc, 1e-5, 1e-5);
    assert_close("gpu eigh batch 64 vectors", &vg, &vc, 2e-4, 0.0);
    cases += 1;
    println!("gpu eigh: {cases} cases; max eigenvalue |gpu - cpu| {worst_val:.2e} (rel.), reconstruction {worst_rec:.2e}, |V^T V - I| {worst_orth:.2e}; batch-64 vectors max diff {:.2e}", max_abs_diff(&vg, &vc));
}

#[test]
fn gpu_adam_tracks_cpu_adam() {
    let Some(dev) = gpu() else { return };
    let n = 1000;
    let init = random_vec(n, -2.0, 2.0, 300);
    let target = random_vec(n, -1.0, 1.0, 301);
    let run = |d: &Device, config: AdamConfig| {
        let p = Param::new("w", Tensor::var(init.clone(), &[n], d).unwrap());
        let t = Tensor::from_vec(target.clone(), &[n], d).unwrap();
        let mut adam = Adam::new(config).unwrap();
        for _ in 0..200 {
            let loss = p
                .get()
                .sub(&t)
                .unwrap()
                .square()
                .unwrap()
                .sum_all()
                .unwrap();
            let g = loss.backward().unwrap();
            adam.step(std::slice::from_ref(&p), &g).unwrap();
        }
        p.get().to_vec().unwrap()
    };
    let mut worst = 0.0f32;
    for config in [AdamConfig::adam(0.01), AdamConfig::adamw(0.01, 0.1)] {
        let (g, c) = (run(&dev, config), run(&Device::cpu(), config));
        assert_close(&format!("gpu adam {config:?}"), &g, &c, 1e-5, 1e-5);
        worst = worst.max(max_abs_diff(&g, &c));
    }
    println!("gpu adam: 2 cases x 200 steps; max |gpu - cpu| = {worst:.2e}");
}

#[test]
fn gpu_eigh_gradients_match_cpu() {
    let Some(dev) = gpu() else { return };
    let n = 6;
    let a = with_spectrum(&[-2.0, -0.5, 0.7, 1.9, 3.2, 5.0], 77);
    let c = random_vec(n, -1.0, 1.0, 78);
    let run = |d: &Device| {
        let x = Tensor::var(a.clone(), &[n, n], d).unwrap();
        let (l, v) = x.eigh().unwrap();
        let ct = Tensor::from_vec(c.clone(), &[n, 1], d).unwrap();
        let proj = v
            .canonicalize_eigenvector_signs()
            .unwrap()
            .narrow(1, n - 3, 3)
            .unwrap()
            .matmul_ex(&ct, true, false)
            .unwrap();
        let loss = l
            .narrow(0, n - 2, 2)
            .unwrap()
            .sum_all()
            .unwrap()
            .add(&proj.square().unwrap().sum_all().unwrap())
            .unwrap();
        loss.backward().unwrap().get(&x).unwrap().to_vec().unwrap()
    };
    let (g, c_) = (run(&dev), run(&Device::cpu()));
    assert_close("gpu eigh gradient", &g, &c_, 1e-4, 1e-4);
    println!(
        "gpu eigh backward: max |gpu - cpu| = {:.2e}",
        max_abs_diff(&g, &c_)
    );
}
