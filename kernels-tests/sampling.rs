//! Philox4x32-10 known answers, normal statistics, reparameterisation values and gradients.

use crate::common::{assert_close, check_gradients, random_vec};
use xembody::backend::philox::{normal_at, philox4x32_10};
use xembody::{Device, Tensor};

#[test]
fn philox_matches_random123_known_answers() {
    // Random123 kat_vectors, "philox4x32 10": counter[4] key[2] -> output[4].
    let cases: [([u32; 4], [u32; 2], [u32; 4]); 3] = [
        (
            [0; 4],
            [0; 2],
            [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8],
        ),
        (
            [u32::MAX; 4],
            [u32::MAX; 2],
            [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd],
        ),
        (
            [0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344],
            [0xa4093822, 0x299f31d0],
            [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1],
        ),
    ];
    for (ctr, key, want) in cases {
        assert_eq!(
            philox4x32_10(ctr, key),
            want,
            "counter {ctr:x?} key {key:x?}"
        );
    }
}

#[test]
fn randn_is_a_function_of_seed_offset_and_index() {
    let dev = Device::cpu();
    let a = Tensor::randn(&[3, 7], 42, 5, &dev)
        .unwrap()
        .to_vec()
        .unwrap();
    let b = Tensor::randn(&[10], 42, 5, &dev).unwrap().to_vec().unwrap();
    assert_eq!(a[..10], b[..], "a prefix does not depend on the shape");
    for (i, &x) in a.iter().enumerate() {
        assert_eq!(
            x.to_bits(),
            normal_at(42, 5, i as u64).to_bits(),
            "element {i}"
        );
    }
    let other_offset = Tensor::randn(&[21], 42, 6, &dev).unwrap().to_vec().unwrap();
    let other_seed = Tensor::randn(&[21], 43, 5, &dev).unwrap().to_vec().unwrap();
    assert!(
        a.iter().zip(&other_offset).all(|(x, y)| x != y),
        "offsets give independent streams"
    );
    assert!(
        a.iter().zip(&other_seed).all(|(x, y)| x != y),
        "seeds give independent streams"
    );
    // Large draws run in parallel chunks; element values must not depend on that split.
    let big = Tensor::randn(&[100_003], 1, 2, &dev)
        .unwrap()
        .to_vec()
        .unwrap();
    for i in [0usize, 4095, 4096, 4097, 65_536, 100_002] {
        assert_eq!(
            big[i].to_bits(),
            normal_at(1, 2, i as u64).to_bits(),
            "element {i}"
        );
    }
}

#[test]
fn randn_from_is_the_same_span_of_the_stream() {
    let dev = Device::cpu();
    // Starts in every lane of a Philox block, lengths that end in every lane, and a span
    // long enough to run in parallel chunks.
    for start in [0u64, 1, 2, 3, 4, 5, 31, 4095, 4097, 1_000_001] {
        for len in [1usize, 2, 3, 4, 7, 31, 20_003] {
            let got = Tensor::randn_from(&[len], 9, 4, start, &dev)
                .unwrap()
                .to_vec()
                .unwrap();
            for (i, &x) in got.iter().enumerate() {
                let want = normal_at(9, 4, start + i as u64);
                assert_eq!(
                    x.to_bits(),
                    want.to_bits(),
                    "start {start} len {len} element {i}"
                );
            }
        }
    }
    let past_the_end = Tensor::randn_from(&[8], 0, 0, (1 << 34) - 4, &dev);
    let err = past_the_end
        .expect_err("a span past the stream's end")
        .to_string();
    assert!(err.contains("2^34"), "{err}");
}

/// Standard normal CDF with erf from Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7).
fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    0.5 * (1.0 + erf.copysign(x))
}

#[test]
fn million_normals_have_normal_statistics() {
    let n = 1_000_000;
    let mut x = Tensor::randn(&[n], 2026, 0, &Device::cpu())
        .unwrap()
        .to_vec()
        .unwrap();
    assert!(x.iter().all(|v| v.is_finite()));
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
    let kurt = x.iter().map(|&v| (v as f64 - mean).powi(4)).sum::<f64>() / n as f64 / var.powi(2);
    x.sort_by(f32::total_cmp);
    let ks = x
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let f = normal_cdf(v as f64);
            (f - i as f64 / n as f64)
                .abs()
                .max(((i + 1) as f64 / n as f64 - f).abs())
        })
        .fold(0.0, crate::common::worst_of);
    println!(
        "randn 1e6 draws: mean {mean:.2e}, variance {var:.5}, kurtosis {kurt:.4}, KS D = {ks:.2e} (sqrt(n) D = {:.3})",
        ks * (n as f64).sqrt()
    );
    // 5 standard errors: sd(mean) = 1e-3, sd(var) = sqrt(2/n) = 1.4e-3, sd(kurt) = sqrt(24/n).
    assert!(mean.abs() < 5e-3, "mean {mean}");
    assert!((var - 1.0).abs() < 7e-3, "variance {var}");
    assert!((kurt - 3.0).abs() < 0.025, "kurtosis {kurt}");
    // Kolmogorov: P(sqrt(n) D > 1.95) = 0.001.
    assert!(ks * (n as f64).sqrt() < 1.95, "KS statistic {ks}");
    // Tails: u is never 0, so the largest |z| is bounded by sqrt(-2 ln 2^-24) = 5.77.
    assert!(x[0] > -5.8 && x[n - 1] < 5.8);
}

#[test]
fn reparameterize_values_and_gradients() {
    let dev = Device::cpu();
    let shape = [3, 5];
    let mu = random_vec(15, -1.0, 1.0, 80);
    let lv = random_vec(15, -2.0, 1.0, 81);
    let z = Tensor::reparameterize(
        &Tensor::from_vec(mu.clone(), &shape, &dev).unwrap(),
        &Tensor::from_vec(lv.clone(), &shape, &dev).unwrap(),
        9,
        3,
    )
    .unwrap()
    .to_vec()
    .unwrap();
    let eps = Tensor::randn(&shape, 9, 3, &dev).unwrap().to_vec().unwrap();
    let want: Vec<f32> = (0..15)
        .map(|i| mu[i] + (0.5 * lv[i]).exp() * eps[i])
        .collect();
    assert_close("reparameterize", &z, &want, 1e-6, 1e-6);
    check_gradients(
        "reparameterize",
        &[(mu, shape.to_vec()), (lv, shape.to_vec())],
        |t| Tensor::reparameterize(&t[0], &t[1], 9, 3),
        1e-2,
        5e-3,
    );
    let bad = Tensor::zeros(&[3, 4], &dev).unwrap();
    let good = Tensor::zeros(&shape, &dev).unwrap();
    assert!(Tensor::reparameterize(&good, &bad, 0, 0).is_err());
}
