//! Forward values of the tensor ops on the CPU against naive loops and closed forms,
//! and the errors bad shapes produce.

use xembody::rng::Rng;
use xembody::{Device, Tensor};

fn rand(n: usize, seed: u64) -> Vec<f32> {
    let mut r = Rng::new(seed);
    (0..n).map(|_| r.range(-1.0, 1.0) as f32).collect()
}

fn naive_matmul(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
    let mut c = vec![0.0f64; m * n];
    for i in 0..m {
        for p in 0..k {
            for j in 0..n {
                c[i * n + j] += a[i * k + p] as f64 * b[p * n + j] as f64;
            }
        }
    }
    c.into_iter().map(|x| x as f32).collect()
}

fn transpose(a: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; a.len()];
    for i in 0..rows {
        for j in 0..cols {
            t[j * rows + i] = a[i * cols + j];
        }
    }
    t
}

fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

#[test]
fn matmul_matches_naive_loops_for_ragged_transposed_and_batched_shapes() {
    let dev = Device::cpu();
    // From (130, 70, 190) on they are large enough to be split across threads: by
    // columns, by columns with a column-major result (short m, wide transposed rhs), by
    // rows, and (the last: 128..=256 rows through a weight of over 2^20 elements) as
    // column-major row blocks transposed afterwards.
    let shapes = [
        (1, 1, 1),
        (7, 13, 5),
        (64, 65, 63),
        (130, 70, 190),
        (21, 300, 700),
        (301, 40, 23),
        (130, 1030, 1019),
    ];
    for &(m, k, n) in &shapes {
        let a = rand(m * k, 1);
        let b = rand(k * n, 2);
        let want = naive_matmul(&a, &b, m, k, n);
        let ta = Tensor::from_vec(a.clone(), &[m, k], &dev).unwrap();
        let tb = Tensor::from_vec(b.clone(), &[k, n], &dev).unwrap();
        assert_close(
            &ta.matmul(&tb).unwrap().to_vec().unwrap(),
            &want,
            1e-4,
            "matmul",
        );
        let at = Tensor::from_vec(transpose(&a, m, k), &[k, m], &dev).unwrap();
        let bt = Tensor::from_vec(transpose(&b, k, n), &[n, k], &dev).unwrap();
        assert_close(
            &at.matmul_ex(&tb, true, false).unwrap().to_vec().unwrap(),
            &want,
            1e-4,
            "a^T",
        );
        assert_close(
            &ta.matmul_ex(&bt, false, true).unwrap().to_vec().unwrap(),
            &want,
            1e-4,
            "b^T",
        );
        assert_close(
            &at.matmul_ex(&bt, true, true).unwrap().to_vec().unwrap(),
            &want,
            1e-4,
            "a^T b^T",
        );
    }
    // Batch broadcast: [2, 1, 3, 4] @ [3, 4, 5] -> [2, 3, 3, 5].
    let a = rand(2 * 3 * 4, 3);
    let b = rand(3 * 4 * 5, 4);
    let ta = Tensor::from_vec(a.clone(), &[2, 1, 3, 4], &dev).unwrap();
    let tb = Tensor::from_vec(b.clone(), &[3, 4, 5], &dev).unwrap();
    let c = ta.matmul(&tb).unwrap();
    assert_eq!(c.shape(), &[2, 3, 3, 5]);
    let c = c.to_vec().unwrap();
    for i in 0..2 {
        for j in 0..3 {
            let want = naive_matmul(&a[i * 12..(i + 1) * 12], &b[j * 20..(j + 1) * 20], 3, 4, 5);
            assert_close(
                &c[(i * 3 + j) * 15..(i * 3 + j + 1) * 15],
                &want,
                1e-5,
                "batched",
            );
        }
    }
}

#[test]
fn elementwise_broadcast_reductions_and_shape_ops_have_expected_values() {
    let dev = Device::cpu();
    let a = Tensor::from_vec(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &[2, 3], &dev).unwrap();
    let row = Tensor::from_vec(vec![10.0, 20.0, 30.0], &[3], &dev).unwrap();
    let col = Tensor::from_vec(vec![1.0, 2.0], &[2, 1], &dev).unwrap();
    assert_eq!(
        a.add(&row).unwrap().to_vec().unwrap(),
        vec![11.0, 22.0, 33.0, 14.0, 25.0, 36.0]
    );
    assert_eq!(
        a.mul(&col).unwrap().to_vec().unwrap(),
        vec![1.0, 2.0, 3.0, 8.0, 10.0, 12.0]
    );
    assert_eq!(
        a.sum(0, false).unwrap().to_vec().unwrap(),
        vec![5.0, 7.0, 9.0]
    );
    assert_eq!(a.sum(1, true).unwrap().shape(), &[2, 1]);
    assert_eq!(a.mean(1, false).unwrap().to_vec().unwrap(), vec![2.0, 5.0]);
    assert_eq!(
        a.max(0, false).unwrap().to_vec().unwrap(),
        vec![4.0, 5.0, 6.0]
    );
    assert_eq!(a.min_all().unwrap().item().unwrap(), 1.0);
    assert_eq!(a.sum_all().unwrap().item().unwrap(), 21.0);
    assert_eq!(
        a.transpose(0, 1).unwrap().to_vec().unwrap(),
        vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]
    );
    assert_eq!(
        a.narrow(1, 1, 2).unwrap().to_vec().unwrap(),
        vec![2.0, 3.0, 5.0, 6.0]
    );
    let c = Tensor::cat(&[&a, &col], 1).unwrap();
    assert_eq!(c.shape(), &[2, 4]);
    assert_eq!(
        c.to_vec().unwrap(),
        vec![1.0, 2.0, 3.0, 1.0, 4.0, 5.0, 6.0, 2.0]
    );
    assert_eq!(
        col.broadcast_to(&[2, 2]).unwrap().to_vec().unwrap(),
        vec![1.0, 1.0, 2.0, 2.0]
    );
    let gelu1 = Tensor::scalar(1.0, &dev)
        .unwrap()
        .gelu()
        .unwrap()
        .item()
        .unwrap();
    // GELU tanh form at 1: 0.5 (1 + tanh(sqrt(2/pi) * 1.044715)) = 0.841192.
    assert!((gelu1 - 0.841_192).abs() < 1e-5, "gelu(1) = {gelu1}");
    // Long sums stay accurate (8-way accumulation).
    let ones = Tensor::ones(&[1 << 20], &dev).unwrap();
    assert_eq!(ones.sum_all().unwrap().item().unwrap(), (1 << 20) as f32);
}

#[test]
fn softmax_and_layer_norm_match_closed_forms() {
    let dev = Device::cpu();
    let x = Tensor::from_vec(vec![0.0, 1.0, 2.0, 1000.0, 1000.0, 1000.0], &[2, 3], &dev).unwrap();
    let s = x.softmax().unwrap().to_vec().unwrap();
    let z = 1.0 + 1f32.exp() + 2f32.exp();
    assert_close(
        &s[..3],
        &[1.0 / z, 1f32.exp() / z, 2f32.exp() / z],
        1e-6,
        "softmax",
    );
    assert_close(
        &s[3..],
        &[1.0 / 3.0; 3],
        1e-6,
        "softmax of large equal logits",
    );
    let ls = x.log_softmax().unwrap().to_vec().unwrap();
    assert_close(
        &ls[..3],
        &[-z.ln(), 1.0 - z.ln(), 2.0 - z.ln()],
        1e-6,
        "log_softmax",
    );
    let w = Tensor::from_vec(vec![2.0, 2.0, 2.0], &[3], &dev).unwrap();
    let b = Tensor::from_vec(vec![1.0, 1.0, 1.0], &[3], &dev).unwrap();
    let y = x.layer_norm(&w, &b, 0.0).unwrap().to_vec().unwrap();
    // Row [0, 1, 2]: mean 1, biased var 2/3, so xhat = [-1, 0, 1] * sqrt(3/2).
    let r = (1.5f32).sqrt();
    assert_close(
        &y[..3],
        &[1.0 - 2.0 * r, 1.0, 1.0 + 2.0 * r],
        1e-5,
        "layer_norm",
    );
    let mse = x
        .mse_loss(&x.add_scalar(2.0).unwrap())
        .unwrap()
        .item()
        .unwrap();
    assert_eq!(mse, 4.0);
}

#[test]
fn bad_shapes_and_axes_are_errors_naming_the_op_and_shapes() {
    let dev = Device::cpu();
    let a = Tensor::zeros(&[2, 3], &dev).unwrap();
    let b = Tensor::zeros(&[4, 5], &dev).unwrap();
    let msg = a.matmul(&b).unwrap_err().to_string();
    assert!(
        msg.contains("matmul") && msg.contains("[2, 3]") && msg.contains("[4, 5]"),
        "{msg}"
    );
    let msg = a.add(&b).unwrap_err().to_string();
    assert!(
        msg.contains("add") && msg.contains("[2, 3]") && msg.contains("[4, 5]"),
        "{msg}"
    );
    let msg = a.sum(2, false).unwrap_err().to_string();
    assert!(msg.contains("sum") && msg.contains("axis 2"), "{msg}");
    assert!(a.reshape(&[7]).unwrap_err().to_string().contains("reshape"));
    assert!(a
        .narrow(1, 2, 2)
        .unwrap_err()
        .to_string()
        .contains("narrow"));
    assert!(Tensor::cat(&[&a, &b], 0)
        .unwrap_err()
        .to_string()
        .contains("cat"));
    assert!(Tensor::from_vec(vec![1.0; 5], &[2, 3], &dev).is_err());
    assert!(a.broadcast_to(&[3, 3]).is_err());
    let w = Tensor::zeros(&[2], &dev).unwrap();
    assert!(a
        .layer_norm(&w, &w, 1e-5)
        .unwrap_err()
        .to_string()
        .contains("layer_norm"));
    assert!(a.mse_loss(&b).is_err());
    assert!(Tensor::zeros(&[3], &dev).unwrap().matmul(&a).is_err());
}

/// The in-place column-block product gives the bits of narrowing the weight first (the
/// decode path relies on it: generated demonstrations must not move), on shapes that
/// take each of the CPU matmul's paths (one row, a batch split by threads, the
/// column-major path for 128-256 rows against a large weight); with gradients it
/// records and its gradients equal the narrowed form's.
#[test]
fn column_block_product_has_the_narrowed_weights_bits_and_gradients() {
    let dev = Device::cpu();
    for &(m, k, cols, start, len) in &[
        (1, 128, 384, 128, 128),
        (3, 7, 30, 10, 10),
        (32, 128, 384, 256, 128),
        (130, 129, 50, 3, 47),
        (200, 1100, 3000, 1000, 1000),
        (5, 0, 12, 4, 4),
    ] {
        let x = Tensor::from_vec(rand(m * k, 1), &[m, k], &dev).unwrap();
        let w = Tensor::from_vec(rand(k * cols, 2), &[k, cols], &dev).unwrap();
        let b = Tensor::from_vec(rand(cols, 3), &[cols], &dev).unwrap();
        let narrowed = x
            .matmul_bias(
                &w.narrow(1, start, len).unwrap(),
                &b.narrow(0, start, len).unwrap(),
            )
            .unwrap();
        let in_place = x.matmul_bias_columns(&w, &b, start, len).unwrap();
        assert_eq!(in_place.shape(), &[m, len]);
        let bits =
            |t: &Tensor| -> Vec<u32> { t.to_vec().unwrap().iter().map(|v| v.to_bits()).collect() };
        assert_eq!(
            bits(&in_place),
            bits(&narrowed),
            "[{m}, {k}] @ [{k}, {cols}][:, {start}..]"
        );
        if k > 0 {
            let mut expect = naive_matmul(
                &x.to_vec().unwrap(),
                &w.narrow(1, start, len).unwrap().to_vec().unwrap(),
                m,
                k,
                len,
            );
            let bias = b.to_vec().unwrap();
            for (i, e) in expect.iter_mut().enumerate() {
                *e += bias[start + i % len];
            }
            assert_close(
                &in_place.to_vec().unwrap(),
                &expect,
                1e-4,
                "column block vs loops",
            );
        }
    }
    // With gradients: recorded, and the same gradients as the narrowed form.
    let (m, k, cols) = (4, 6, 15);
    let x = Tensor::var(rand(m * k, 4), &[m, k], &dev).unwrap();
    let w = Tensor::var(rand(k * cols, 5), &[k, cols], &dev).unwrap();
    let b = Tensor::var(rand(cols, 6), &[cols], &dev).unwrap();
    let in_place = x.matmul_bias_columns(&w, &b, 5, 5).unwrap();
    let narrowed = x
        .matmul_bias(&w.narrow(1, 5, 5).unwrap(), &b.narrow(0, 5, 5).unwrap())
        .unwrap();
    let grads = |y: &Tensor| y.square().unwrap().sum_all().unwrap().backward().unwrap();
    let (g1, g2) = (grads(&in_place), grads(&narrowed));
    for t in [&x, &w, &b] {
        let (a, e) = (
            g1.get(t).unwrap().to_vec().unwrap(),
            g2.get(t).unwrap().to_vec().unwrap(),
        );
        assert_eq!(a, e, "gradient");
        assert!(a.iter().any(|v| *v != 0.0));
    }
    // Bad shapes and ranges are refused, naming them.
    let err = x
        .matmul_bias_columns(&w, &b, 12, 5)
        .unwrap_err()
        .to_string();
    assert!(err.contains("columns 12..17"), "{err}");
    let short_bias = Tensor::zeros(&[cols - 1], &dev).unwrap();
    assert!(x.matmul_bias_columns(&w, &short_bias, 0, 5).is_err());
    assert!(w.matmul_bias_columns(&w, &b, 0, 5).is_err());
}

/// Element (index) of a row-major shape at a flat position.
fn unravel(mut flat: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (i, &d) in shape.iter().enumerate().rev() {
        idx[i] = flat % d;
        flat /= d;
    }
    idx
}

/// Transposes that move no element (only axes of length 1 change places) share the
/// buffer; every transpose, sharing or not, puts each element where the index swap says,
/// and its gradient is the transpose back.
#[test]
fn transposes_match_the_index_swap_with_and_without_moving_data() {
    let dev = Device::cpu();
    for (shape, a, b) in [
        (vec![2, 3, 1, 4], 1, 2),
        (vec![2, 1, 3, 4], 1, 2),
        (vec![1, 5], 0, 1),
        (vec![1, 4, 1], 0, 2),
        (vec![3, 1, 1, 2], 0, 3),
        (vec![2, 3, 4], 0, 2),
        (vec![1, 3, 4, 1], 0, 3),
    ] {
        let n: usize = shape.iter().product();
        let values = rand(n, 9);
        let x = Tensor::var(values.clone(), &shape, &dev).unwrap();
        let t = x.transpose(a, b).unwrap();
        let mut out_shape = shape.clone();
        out_shape.swap(a, b);
        assert_eq!(t.shape(), &out_shape[..]);
        let got = t.to_vec().unwrap();
        for (flat, &v) in got.iter().enumerate() {
            let mut idx = unravel(flat, &out_shape);
            idx.swap(a, b);
            let src = idx.iter().zip(&shape).fold(0, |acc, (&i, &d)| acc * d + i);
            assert_eq!(v, values[src], "{shape:?} swap({a}, {b}) at {flat}");
        }
        // Gradient of sum(w * t) with a distinct weight per element: w transposed back.
        let w: Vec<f32> = (0..n).map(|i| i as f32 + 1.0).collect();
        let wt = Tensor::from_vec(w, &out_shape, &dev).unwrap();
        let grads = t.mul(&wt).unwrap().sum_all().unwrap().backward().unwrap();
        let expect = wt.transpose(a, b).unwrap().to_vec().unwrap();
        assert_eq!(
            grads.get(&x).unwrap().to_vec().unwrap(),
            expect,
            "{shape:?} gradient"
        );
    }
}
