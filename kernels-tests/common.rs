//! Shared helpers: random inputs, closeness checks, finite-difference gradients.
#![allow(dead_code)] // each helper is used by some, not all, test modules

use xembody::rng::Rng;
use xembody::{Device, Result, Tensor};

/// Uniform values in [lo, hi) from a seeded stream.
pub fn random_vec(n: usize, lo: f32, hi: f32, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| rng.range(lo as f64, hi as f64) as f32)
        .collect()
}

/// Error of one element against its reference, NaN-aware: 0 when both are equal (equal
/// infinities included) or both NaN, infinite when exactly one is NaN or non-finite,
/// else |x - y|. (`f32::max` returns the non-NaN argument, so a NaN error folded with it
/// would vanish: a NaN from a kernel against a finite reference would pass.)
pub fn element_error(x: f32, y: f32) -> f32 {
    if x == y || (x.is_nan() && y.is_nan()) {
        0.0
    } else if !(x.is_finite() && y.is_finite()) {
        f32::INFINITY
    } else {
        (x - y).abs()
    }
}

/// The larger of two errors, NaN-propagating (a NaN error stays NaN and fails every
/// `<` or `<=` check), for folds of f64 error terms.
pub fn worst_of(acc: f64, e: f64) -> f64 {
    if acc.is_nan() || e.is_nan() {
        f64::NAN
    } else {
        acc.max(e)
    }
}

/// Largest |a - b| / (atol + rtol |b|) over the elements; <= 1 means close (NaN-aware,
/// see [`element_error`]).
pub fn closeness(a: &[f32], b: &[f32], atol: f32, rtol: f32) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let e = element_error(*x, *y);
            if e == 0.0 || e.is_infinite() {
                e
            } else {
                e / (atol + rtol * y.abs())
            }
        })
        .fold(0.0f32, f32::max)
}

/// Panics with context unless `a` and `b` agree within tolerances.
pub fn assert_close(what: &str, a: &[f32], b: &[f32], atol: f32, rtol: f32) {
    let c = closeness(a, b, atol, rtol);
    assert!(
        c <= 1.0,
        "{what}: closeness {c} > 1 (atol {atol}, rtol {rtol})\n got  {:?}\n want {:?}",
        &a[..a.len().min(8)],
        &b[..b.len().min(8)]
    );
}

/// Largest element error (NaN-aware, see [`element_error`]).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| element_error(*x, *y))
        .fold(0.0, f32::max)
}

/// The adapter the GPU cases run on: a hardware one, else a software one such as lavapipe
/// (`Device::gpu_soft()`); only a hardware one when `XEMBODY_DEVICE=gpu`, so a run meant
/// for a hardware GPU (benches/gpu_suite.sh) can't pass on lavapipe instead.
fn open_test_gpu() -> xembody::Result<Device> {
    if std::env::var("XEMBODY_DEVICE").as_deref() == Ok("gpu") {
        Device::gpu()
    } else {
        Device::gpu_soft()
    }
}

/// The wgpu device a file's GPU cases run on ([`open_test_gpu`]), or `None` to skip
/// them. The adapter, or why there is none, is printed once per `note` under `label`;
/// with `XEMBODY_REQUIRE_GPU=1` a missing adapter panics instead of skipping.
pub fn gpu_device(label: &str, note: &std::sync::Once) -> Option<Device> {
    match open_test_gpu() {
        Ok(d) => {
            note.call_once(|| println!("{label} GPU cases on {}", d.describe()));
            Some(d)
        }
        Err(e) => {
            if std::env::var("XEMBODY_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("XEMBODY_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            note.call_once(|| println!("{label} GPU cases skipped: {e}"));
            None
        }
    }
}

/// Checks the autograd gradient of `f` against central finite differences on the CPU.
///
/// The scalar checked is `sum(f(inputs) * w)` for a fixed random `w`, so every output
/// element contributes with a different weight.
pub fn check_gradients(
    name: &str,
    inputs: &[(Vec<f32>, Vec<usize>)],
    f: impl Fn(&[Tensor]) -> Result<Tensor>,
    h: f32,
    tol: f32,
) {
    let dev = Device::cpu();
    let vars: Vec<Tensor> = inputs
        .iter()
        .map(|(v, s)| Tensor::var(v.clone(), s, &dev).unwrap())
        .collect();
    let out = f(&vars).unwrap();
    let w = Tensor::from_vec(random_vec(out.numel(), -1.0, 1.0, 99), out.shape(), &dev).unwrap();
    let loss = out.mul(&w).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let eval = |vals: &[Vec<f32>]| -> f64 {
        let ts: Vec<Tensor> = vals
            .iter()
            .zip(inputs)
            .map(|(v, (_, s))| Tensor::from_vec(v.clone(), s, &dev).unwrap())
            .collect();
        let o = f(&ts).unwrap().to_vec().unwrap();
        let wv = w.to_vec().unwrap();
        o.iter().zip(&wv).map(|(a, b)| *a as f64 * *b as f64).sum()
    };
    for (i, (v, _)) in inputs.iter().enumerate() {
        let analytic = grads
            .get(&vars[i])
            .unwrap_or_else(|| panic!("{name}: no gradient for input {i}"))
            .to_vec()
            .unwrap();
        assert_eq!(
            analytic.len(),
            v.len(),
            "{name}: gradient shape of input {i}"
        );
        for j in 0..v.len() {
            let mut vals: Vec<Vec<f32>> = inputs.iter().map(|(v, _)| v.clone()).collect();
            vals[i][j] = v[j] + h;
            let plus = eval(&vals);
            vals[i][j] = v[j] - h;
            let minus = eval(&vals);
            let numeric = ((plus - minus) / (2.0 * h as f64)) as f32;
            let err = (analytic[j] - numeric).abs() / (1.0 + numeric.abs());
            assert!(
                err <= tol,
                "{name}: d/d input{i}[{j}]: autograd {} vs finite difference {numeric} (err {err})",
                analytic[j]
            );
        }
    }
}

/// The GPU the kernel cases run on ([`open_test_gpu`]), or `None` after printing one
/// line, unless `XEMBODY_REQUIRE_GPU=1`, which makes a missing adapter a failure.
pub fn gpu_or_skip(suite: &str) -> Option<Device> {
    match open_test_gpu() {
        Ok(d) => Some(d),
        Err(e) => {
            if std::env::var("XEMBODY_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("{suite}: XEMBODY_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            println!("{suite}: GPU cases skipped (no adapter: {e})");
            None
        }
    }
}

/// The op a [`GpuCase`] runs on its inputs.
pub type OpUnderTest = Box<dyn Fn(&[Tensor]) -> Result<Tensor>>;

/// One op checked on the GPU against the CPU: forward values and input gradients of
/// `sum(f(inputs) * w)`.
pub struct GpuCase {
    /// Name shown on failure.
    pub name: String,
    /// Input values and shapes.
    pub inputs: Vec<(Vec<f32>, Vec<usize>)>,
    /// The op under test.
    pub f: OpUnderTest,
    /// Absolute and relative tolerance of the forward values.
    pub tol: (f32, f32),
    /// Whether to compare gradients too.
    pub grads: bool,
}

/// Forward output and input gradients of a case on `dev`.
fn run_case(case: &GpuCase, dev: &Device) -> Result<(Vec<f32>, Vec<Vec<f32>>)> {
    let vars: Vec<Tensor> = case
        .inputs
        .iter()
        .map(|(v, s)| {
            if case.grads {
                Tensor::var(v.clone(), s, dev)
            } else {
                Tensor::from_vec(v.clone(), s, dev)
            }
        })
        .collect::<Result<_>>()?;
    let out = (case.f)(&vars)?;
    let values = out.to_vec()?;
    if !case.grads {
        return Ok((values, vec![]));
    }
    let w = Tensor::from_vec(random_vec(out.numel(), -1.0, 1.0, 77), out.shape(), dev)?;
    let grads = out.mul(&w)?.sum_all()?.backward()?;
    let g = vars
        .iter()
        .map(|v| {
            grads
                .get(v)
                .map(|g| g.to_vec())
                .unwrap_or_else(|| Ok(vec![]))
        })
        .collect::<Result<_>>()?;
    Ok((values, g))
}

/// Runs every case on the CPU and on `gpu`; returns the failures and the largest
/// relative error seen per case name.
pub fn compare_on_gpu(cases: &[GpuCase], gpu: &Device) -> (Vec<String>, Vec<(String, f32)>) {
    let cpu = Device::cpu();
    let mut failures = Vec::new();
    let mut worst = Vec::new();
    for case in cases {
        let (want, want_g) = match run_case(case, &cpu) {
            Ok(r) => r,
            Err(e) => {
                failures.push(format!("{}: cpu error {e}", case.name));
                continue;
            }
        };
        let (got, got_g) = match run_case(case, gpu) {
            Ok(r) => r,
            Err(e) => {
                failures.push(format!("{}: gpu error {e}", case.name));
                continue;
            }
        };
        let (atol, rtol) = case.tol;
        let mut c = closeness(&got, &want, atol, rtol);
        // Gradients pass through several kernels: allow 4x the forward tolerance.
        for (i, (g, w)) in got_g.iter().zip(&want_g).enumerate() {
            if g.len() != w.len() {
                failures.push(format!(
                    "{}: gradient {i} has {} values on gpu, {} on cpu",
                    case.name,
                    g.len(),
                    w.len()
                ));
                continue;
            }
            c = c.max(closeness(g, w, 4.0 * atol, 4.0 * rtol));
        }
        if c.is_nan() || c > 1.0 {
            failures.push(format!(
                "{}: closeness {c} > 1 (atol {atol}, rtol {rtol})",
                case.name
            ));
        }
        worst.push((case.name.clone(), max_abs_diff(&got, &want)));
    }
    (failures, worst)
}

#[test]
fn a_nan_or_infinity_against_a_finite_reference_fails_the_checks() {
    // The flaw this guards against: folding errors with f32::max drops a NaN.
    assert!(closeness(&[0.5, f32::NAN], &[0.5, 1.0], 1e-3, 1e-3) > 1.0);
    assert!(closeness(&[1.0], &[f32::NAN], 1e-3, 1e-3) > 1.0);
    assert!(closeness(&[f32::INFINITY], &[1.0], 1e-3, 1e-3) > 1.0);
    assert_eq!(max_abs_diff(&[f32::NAN, 0.0], &[0.0, 0.0]), f32::INFINITY);
    let caught = std::panic::catch_unwind(|| assert_close("nan", &[f32::NAN], &[2.0], 1.0, 1.0));
    assert!(caught.is_err(), "assert_close passed a NaN against 2.0");
    // Agreement in the IEEE sense still passes: both NaN, equal infinities, exact values.
    let same = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 3.0];
    assert_eq!(closeness(&same, &same, 0.0, 0.0), 0.0);
    // Finite errors are scaled by the tolerance as before: 0.1 / (0.1 + 0.1 * 1) = 0.5.
    assert!((closeness(&[1.1], &[1.0], 0.1, 0.1) - 0.5).abs() < 1e-6);
    assert!(worst_of(0.0, f64::NAN).is_nan() && worst_of(f64::NAN, 1.0).is_nan());
    assert_eq!(worst_of(0.5, 0.25), 0.5);
}
