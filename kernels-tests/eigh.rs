//! Batched symmetric eigh: reconstruction, orthogonality, closed-form spectra, gradients.

use crate::common::{check_gradients, random_vec};
use xembody::{Device, Tensor};

/// A random orthogonal `[n, n]` matrix: a product of n Householder reflections (f64).
fn random_orthogonal(n: usize, seed: u64) -> Vec<f64> {
    let mut q = vec![0.0f64; n * n];
    for i in 0..n {
        q[i * n + i] = 1.0;
    }
    for r in 0..n {
        let u: Vec<f64> = random_vec(n, -1.0, 1.0, seed * 1000 + r as u64)
            .iter()
            .map(|&x| x as f64)
            .collect();
        let uu: f64 = u.iter().map(|x| x * x).sum();
        // q <- q (I - 2 u u^T / u^T u)
        for row in 0..n {
            let dot: f64 = (0..n).map(|c| q[row * n + c] * u[c]).sum();
            for c in 0..n {
                q[row * n + c] -= 2.0 * dot * u[c] / uu;
            }
        }
    }
    q
}

/// Q diag(values) Q^T as f32, with Q random orthogonal.
pub fn with_spectrum(values: &[f64], seed: u64) -> Vec<f32> {
    let n = values.len();
    let q = random_orthogonal(n, seed);
    let mut a = vec![0.0f32; n * n];
    for i in 0..n {
        for j in 0..n {
            a[i * n + j] = (0..n)
                .map(|k| q[i * n + k] * values[k] * q[j * n + k])
                .sum::<f64>() as f32;
        }
    }
    // Exactly symmetric input.
    for i in 0..n {
        for j in 0..i {
            a[i * n + j] = a[j * n + i];
        }
    }
    a
}

/// (max |V diag(l) V^T - A| / max|A|, max |V^T V - I|) in f64.
pub fn residuals(a: &[f32], l: &[f32], v: &[f32], n: usize) -> (f64, f64) {
    let amax = a
        .iter()
        .fold(0.0f64, |m, &x| m.max(x.abs() as f64))
        .max(1e-30);
    let (mut rec, mut orth) = (0.0f64, 0.0f64);
    for i in 0..n {
        for j in 0..n {
            let r: f64 = (0..n)
                .map(|k| v[i * n + k] as f64 * l[k] as f64 * v[j * n + k] as f64)
                .sum();
            rec = rec.max((r - a[i * n + j] as f64).abs() / amax);
            let o: f64 = (0..n)
                .map(|k| v[k * n + i] as f64 * v[k * n + j] as f64)
                .sum();
            orth = orth.max((o - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    (rec, orth)
}

fn eigh_host(a: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
    let t = Tensor::from_vec(a.to_vec(), &[n, n], &Device::cpu()).unwrap();
    let (l, v) = t.eigh().unwrap();
    (l.to_vec().unwrap(), v.to_vec().unwrap())
}

#[test]
fn eigh_reconstructs_and_is_orthogonal_across_spectra_and_sizes() {
    let (mut worst_rec, mut worst_orth, mut worst_val) = (0.0f64, 0.0f64, 0.0f64);
    for &n in &[1usize, 2, 3, 5, 8, 17, 32, 64, 100, 128] {
        let spectra: Vec<(&str, Vec<f64>)> = vec![
            // SPD: eigenvalues spread over [0.5, 10].
            (
                "spd",
                (0..n).map(|i| 0.5 + 9.5 * i as f64 / n as f64).collect(),
            ),
            // Rank-deficient PSD: half the eigenvalues exactly 0.
            (
                "rank-deficient",
                (0..n)
                    .map(|i| if i % 2 == 0 { 0.0 } else { 1.0 + i as f64 })
                    .collect(),
            ),
            // Clustered: three clusters of width 1e-4, signs mixed.
            (
                "clustered",
                (0..n)
                    .map(|i| [-2.0, 1.0, 3.0][i % 3] + 1e-4 * (i / 3) as f64 / n as f64)
                    .collect(),
            ),
        ];
        for (name, spectrum) in spectra {
            let a = with_spectrum(&spectrum, n as u64 + 3);
            let (l, v) = eigh_host(&a, n);
            assert!(
                l.windows(2).all(|w| w[0] <= w[1]),
                "{name} n={n}: not ascending"
            );
            let (rec, orth) = residuals(&a, &l, &v, n);
            let mut sorted = spectrum.clone();
            sorted.sort_by(f64::total_cmp);
            // Relative to the largest |eigenvalue|; absolute for the zero matrix (the n = 1
            // rank-deficient case), where the relative error is 0 / 0.
            let scale = sorted.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            let scale = if scale > 0.0 { scale } else { 1.0 };
            let val_err = l
                .iter()
                .zip(&sorted)
                .map(|(&x, y)| (x as f64 - y).abs() / scale)
                .fold(0.0, crate::common::worst_of);
            // f32 inputs and outputs: errors of a few ulps times sqrt(n).
            let tol = 2e-7 * (n as f64).sqrt().max(1.0) * 4.0;
            assert!(
                rec < tol,
                "{name} n={n}: reconstruction {rec:.2e} > {tol:.2e}"
            );
            assert!(
                orth < tol,
                "{name} n={n}: orthogonality {orth:.2e} > {tol:.2e}"
            );
            assert!(
                val_err < tol,
                "{name} n={n}: eigenvalue error {val_err:.2e}"
            );
            worst_rec = worst_rec.max(rec);
            worst_orth = worst_orth.max(orth);
            worst_val = worst_val.max(val_err);
        }
    }
    println!(
        "eigh n<=128: max reconstruction {worst_rec:.2e} (rel. to max|A|), max |V^T V - I| {worst_orth:.2e}, max eigenvalue error {worst_val:.2e} (rel.)"
    );
}

#[test]
fn eigh_of_second_difference_matrix_matches_closed_form() {
    // tridiag(-1, 2, -1) of order n: l_k = 2 - 2 cos(k pi / (n + 1)), k = 1..n.
    for &n in &[1usize, 2, 5, 16, 50, 128] {
        let mut a = vec![0.0f32; n * n];
        for i in 0..n {
            a[i * n + i] = 2.0;
            if i + 1 < n {
                a[i * n + i + 1] = -1.0;
                a[(i + 1) * n + i] = -1.0;
            }
        }
        let (l, _) = eigh_host(&a, n);
        for (k, &got) in l.iter().enumerate() {
            let want = 2.0 - 2.0 * ((k + 1) as f64 * std::f64::consts::PI / (n + 1) as f64).cos();
            assert!(
                (got as f64 - want).abs() < 1e-6,
                "n={n} k={k}: {got} vs {want}"
            );
        }
    }
}

#[test]
fn eigh_batches_leading_axes() {
    let dev = Device::cpu();
    let n = 6;
    let mats: Vec<Vec<f32>> = (0..6)
        .map(|s| with_spectrum(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0 + s as f64], s + 1))
        .collect();
    let flat: Vec<f32> = mats.concat();
    let (l, v) = Tensor::from_vec(flat, &[2, 3, n, n], &dev)
        .unwrap()
        .eigh()
        .unwrap();
    assert_eq!(l.shape(), &[2, 3, n]);
    assert_eq!(v.shape(), &[2, 3, n, n]);
    let (l, v) = (l.to_vec().unwrap(), v.to_vec().unwrap());
    for (b, m) in mats.iter().enumerate() {
        let (lb, vb) = eigh_host(m, n);
        assert_eq!(l[b * n..(b + 1) * n], lb[..]);
        assert_eq!(v[b * n * n..(b + 1) * n * n], vb[..]);
    }
    assert!(Tensor::zeros(&[3, 4], &dev).unwrap().eigh().is_err());
    assert!(Tensor::zeros(&[4], &dev).unwrap().eigh().is_err());
}

/// Input matrix for gradient checks: X is unconstrained, the op sees (X + X^T) / 2.
fn symmetrised(x: &Tensor) -> xembody::Result<Tensor> {
    x.add(&x.t()?)?.mul_scalar(0.5)
}

#[test]
fn eigh_gradients_match_finite_differences() {
    let n = 5;
    // Well-separated spectrum, so finite differences stay on one branch.
    let a = with_spectrum(&[-3.0, -1.0, 0.5, 2.0, 4.5], 11);
    check_gradients(
        "sum of top-2 eigenvalues",
        &[(a.clone(), vec![n, n])],
        |t| symmetrised(&t[0])?.eigh()?.0.narrow(0, n - 2, 2)?.sum_all(),
        1e-2,
        5e-3,
    );
    check_gradients(
        "all eigenvalues",
        &[(a.clone(), vec![n, n])],
        |t| Ok(symmetrised(&t[0])?.eigh()?.0),
        1e-2,
        5e-3,
    );
    // Sign-invariant eigenvector losses: squared projections, and canonicalised vectors.
    let c = Tensor::from_vec(random_vec(n, -1.0, 1.0, 12), &[n, 1], &Device::cpu()).unwrap();
    check_gradients(
        "(v_k . c)^2 of top-3 eigenvectors",
        &[(a.clone(), vec![n, n])],
        |t| {
            let v = symmetrised(&t[0])?.eigh()?.1.narrow(1, n - 3, 3)?;
            v.matmul_ex(&c, true, false)?.square()
        },
        1e-2,
        5e-3,
    );
    check_gradients(
        "canonicalised eigenvectors",
        &[(a, vec![n, n])],
        |t| {
            symmetrised(&t[0])?
                .eigh()?
                .1
                .canonicalize_eigenvector_signs()
        },
        1e-2,
        5e-3,
    );
    // Batched covariance: top eigenvalue of X^T X / m for a [2, 8, 3] batch of data.
    check_gradients(
        "top eigenvalue of batched covariance",
        &[(random_vec(48, -1.0, 1.0, 13), vec![2, 8, 3])],
        |t| {
            let cov = t[0].matmul_ex(&t[0], true, false)?.mul_scalar(1.0 / 8.0)?;
            cov.eigh()?.0.narrow(1, 2, 1)
        },
        1e-2,
        5e-3,
    );
}

#[test]
fn eigh_gradients_stay_finite_on_repeated_eigenvalues() {
    let dev = Device::cpu();
    let n = 4;
    for spectrum in [[3.0, 3.0, 3.0, 3.0], [1.0, 2.0, 2.0, 5.0]] {
        let a = Tensor::var(with_spectrum(&spectrum, 21), &[n, n], &dev).unwrap();
        let (l, v) = a.eigh().unwrap();
        assert!(l.to_vec().unwrap().iter().all(|x| x.is_finite()));
        // Trace = sum of all eigenvalues: gradient exactly I, whatever the degeneracy.
        let g = l.sum_all().unwrap().backward().unwrap();
        let ga = g.get(&a).unwrap().to_vec().unwrap();
        for i in 0..n {
            for j in 0..n {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (ga[i * n + j] - want).abs() < 1e-5,
                    "{spectrum:?} d trace [{i},{j}] = {}",
                    ga[i * n + j]
                );
            }
        }
        let c = Tensor::from_vec(vec![0.3, -0.2, 0.9, 0.1], &[n, 1], &dev).unwrap();
        let loss = v
            .canonicalize_eigenvector_signs()
            .unwrap()
            .matmul_ex(&c, true, false)
            .unwrap()
            .square()
            .unwrap()
            .sum_all()
            .unwrap();
        let g = loss.backward().unwrap();
        let gv = g.get(&a).unwrap().to_vec().unwrap();
        assert!(
            gv.iter().all(|x| x.is_finite()),
            "{spectrum:?}: non-finite eigenvector gradient {gv:?}"
        );
    }
}

#[test]
fn eigenvector_sign_helpers() {
    let dev = Device::cpu();
    // Columns: [0.6, -0.8] -> largest is -0.8 -> flipped; [0.8, 0.6] kept.
    let v = Tensor::from_vec(vec![0.6, 0.8, -0.8, 0.6], &[2, 2], &dev).unwrap();
    let c = v
        .canonicalize_eigenvector_signs()
        .unwrap()
        .to_vec()
        .unwrap();
    assert_eq!(c, vec![-0.6, 0.8, 0.8, 0.6]);
    let reference = Tensor::from_vec(vec![1.0, -1.0, 0.0, -1.0], &[2, 2], &dev).unwrap();
    let a = v
        .align_eigenvector_signs(&reference)
        .unwrap()
        .to_vec()
        .unwrap();
    // Column 0 . ref = 0.6 > 0 kept; column 1 . ref = -0.6 flipped.
    assert_eq!(a, vec![0.6, -0.8, -0.8, -0.6]);
    // A column with a +-tie at the peak keeps its sign instead of vanishing.
    let tie = Tensor::from_vec(vec![0.5, -0.5], &[2, 1], &dev).unwrap();
    assert_eq!(
        tie.canonicalize_eigenvector_signs()
            .unwrap()
            .to_vec()
            .unwrap(),
        vec![0.5, -0.5]
    );
}
