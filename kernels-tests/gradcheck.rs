//! Autograd against central finite differences, on the CPU backend, for every op (the
//! element-wise ones walked from the op table's `ALL` lists, at their declared domains).

use crate::common::{check_gradients, random_vec};
use std::ops::Range;
use xembody::backend::{BinaryOp, Derivative, UnaryOp};
use xembody::{Device, Result, Tensor};

type UnaryFn = fn(&Tensor) -> Result<Tensor>;

const H: f32 = 1e-2;
const TOL: f32 = 5e-3;

fn input(shape: &[usize], lo: f32, hi: f32, seed: u64) -> (Vec<f32>, Vec<usize>) {
    (
        random_vec(shape.iter().product(), lo, hi, seed),
        shape.to_vec(),
    )
}

/// `n` distinct values 0.05 apart in a seeded random order.
fn distinct(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = xembody::rng::Rng::new(seed);
    let mut v: Vec<f32> = (0..n).map(|i| i as f32 * 0.05 - 1.0).collect();
    for i in (1..n).rev() {
        v.swap(i, rng.below(i + 1));
    }
    v
}

/// `n` samples of `domain`, none within [`APART`] of `except` (where the derivative
/// jumps, so a finite difference across it is meaningless).
fn sample(domain: Range<f32>, n: usize, seed: u64, except: Option<f32>) -> Vec<f32> {
    let mut v = random_vec(n, domain.start, domain.end, seed);
    if let Some(at) = except {
        for x in &mut v {
            if (*x - at).abs() < APART {
                *x = at + if *x < at { -APART } else { APART };
            }
        }
    }
    v
}

/// Distance kept from where a derivative jumps: several finite-difference steps.
const APART: f32 = 0.05;

/// `values` moved onto a grid of spacing 2 APART, shifted by APART for the right
/// operand, so a left and a right value are never within APART of each other (no ties
/// within a finite-difference step).
fn on_grid(values: Vec<f32>, right: bool) -> Vec<f32> {
    let shift = if right { APART } else { 0.0 };
    values
        .into_iter()
        .map(|x| (x / (2.0 * APART)).round() * 2.0 * APART + shift)
        .collect()
}

#[test]
fn grad_binary_ops_with_broadcasting() {
    for &op in BinaryOp::ALL {
        if op.derivative() == Derivative::Unavailable {
            continue;
        }
        let (da, db) = op.domain();
        for (i, (sa, sb)) in [
            (vec![3, 4], vec![3, 4]),
            (vec![2, 3, 4], vec![4]),
            (vec![3, 1], vec![1, 5]),
            (vec![], vec![2, 3]),
        ]
        .into_iter()
        .enumerate()
        {
            let na: usize = sa.iter().product();
            let nb: usize = sb.iter().product();
            let (mut a, mut b) = (
                random_vec(na, da.start, da.end, 1 + i as u64),
                random_vec(nb, db.start, db.end, 2 + i as u64),
            );
            if op.derivative() == Derivative::ExceptTies {
                a = on_grid(a, false);
                b = on_grid(b, true);
            }
            check_gradients(
                &format!("{} {sa:?} {sb:?}", op.name()),
                &[(a, sa.clone()), (b, sb.clone())],
                |x| x[0].binary(&x[1], op),
                H,
                TOL,
            );
        }
    }
}

#[test]
fn grad_unary_ops() {
    for &op in UnaryOp::ALL {
        let except = match op.derivative() {
            Derivative::Unavailable => continue,
            Derivative::Except(at) => Some(at),
            Derivative::Smooth | Derivative::ExceptTies => None,
        };
        let x = sample(op.domain(), 14, 3, except);
        check_gradients(op.name(), &[(x, vec![2, 7])], |x| x[0].unary(op), H, TOL);
    }
    // The hand-written scalar forms, and powf at a negative exponent.
    let cases: [(&str, UnaryFn); 3] = [
        ("sub_scalar", |x| x.sub_scalar(3.0)),
        ("div_scalar", |x| x.div_scalar(4.0)),
        ("powf -1.5", |x| x.powf(-1.5)),
    ];
    for (name, op) in cases {
        let x = input(&[2, 7], 0.5, 2.0, 3);
        check_gradients(name, &[x], |x| op(&x[0]), H, TOL);
    }
}

#[test]
fn ops_without_a_rule_refuse_backward() {
    let dev = Device::cpu();
    let x = Tensor::var(vec![0.5, -1.0], &[2], &dev).unwrap();
    for &op in UnaryOp::ALL {
        if op.derivative() == Derivative::Unavailable {
            let y = x.unary(op).unwrap().sum_all().unwrap();
            assert!(y.backward().is_err(), "{op:?}: backward should fail");
        }
    }
    for &op in BinaryOp::ALL {
        if op.derivative() == Derivative::Unavailable {
            let y = x.binary(&x, op).unwrap().sum_all().unwrap();
            assert!(y.backward().is_err(), "{op:?}: backward should fail");
        }
    }
}

#[test]
fn grad_reductions() {
    for axis in 0..3 {
        for keep in [false, true] {
            let x = input(&[3, 4, 5], -1.0, 1.0, 4 + axis as u64);
            check_gradients(
                &format!("sum {axis} {keep}"),
                std::slice::from_ref(&x),
                |t| t[0].sum(axis, keep),
                H,
                TOL,
            );
            check_gradients(
                &format!("mean {axis} {keep}"),
                std::slice::from_ref(&x),
                |t| t[0].mean(axis, keep),
                H,
                TOL,
            );
            // max/min: distinct values 0.05 apart, so a finite difference never crosses a tie.
            let spread = (distinct(60, 5 + axis as u64), vec![3, 4, 5]);
            check_gradients(
                &format!("max {axis} {keep}"),
                std::slice::from_ref(&spread),
                |t| t[0].max(axis, keep),
                H,
                TOL,
            );
            check_gradients(
                &format!("min {axis} {keep}"),
                &[spread],
                |t| t[0].min(axis, keep),
                H,
                TOL,
            );
        }
    }
    let x = input(&[4, 3], -1.0, 1.0, 9);
    check_gradients(
        "sum_all",
        std::slice::from_ref(&x),
        |t| t[0].sum_all(),
        H,
        TOL,
    );
    check_gradients(
        "mean_all",
        std::slice::from_ref(&x),
        |t| t[0].mean_all(),
        H,
        TOL,
    );
    check_gradients(
        "max_all",
        &[(distinct(12, 8), vec![4, 3])],
        |t| t[0].max_all(),
        H,
        TOL,
    );
}

#[test]
fn grad_shape_ops() {
    let x = input(&[2, 3, 4], -1.0, 1.0, 10);
    check_gradients(
        "reshape",
        std::slice::from_ref(&x),
        |t| t[0].reshape(&[6, 4])?.exp(),
        H,
        TOL,
    );
    check_gradients(
        "transpose",
        std::slice::from_ref(&x),
        |t| t[0].transpose(0, 2),
        H,
        TOL,
    );
    check_gradients(
        "narrow",
        std::slice::from_ref(&x),
        |t| t[0].narrow(2, 1, 2),
        H,
        TOL,
    );
    check_gradients(
        "broadcast_to",
        &[input(&[3, 1], -1.0, 1.0, 11)],
        |t| t[0].broadcast_to(&[2, 3, 4]),
        H,
        TOL,
    );
    check_gradients(
        "cat",
        &[
            x,
            input(&[2, 1, 4], -1.0, 1.0, 12),
            input(&[2, 2, 4], -1.0, 1.0, 13),
        ],
        |t| Tensor::cat(&[&t[0], &t[1], &t[2]], 1),
        H,
        TOL,
    );
}

#[test]
fn grad_matmul_plain_batched_and_transposed() {
    check_gradients(
        "matmul 2d",
        &[input(&[3, 5], -1.0, 1.0, 14), input(&[5, 2], -1.0, 1.0, 15)],
        |t| t[0].matmul(&t[1]),
        H,
        TOL,
    );
    check_gradients(
        "matmul batch broadcast",
        &[
            input(&[2, 1, 3, 4], -1.0, 1.0, 16),
            input(&[3, 4, 2], -1.0, 1.0, 17),
        ],
        |t| t[0].matmul(&t[1]),
        H,
        TOL,
    );
    check_gradients(
        "matmul shared rhs",
        &[
            input(&[4, 3, 5], -1.0, 1.0, 18),
            input(&[5, 2], -1.0, 1.0, 19),
        ],
        |t| t[0].matmul(&t[1]),
        H,
        TOL,
    );
    for (ta, tb) in [(true, false), (false, true), (true, true)] {
        let a = if ta {
            input(&[2, 5, 3], -1.0, 1.0, 20)
        } else {
            input(&[2, 3, 5], -1.0, 1.0, 20)
        };
        let b = if tb {
            input(&[2, 4, 5], -1.0, 1.0, 21)
        } else {
            input(&[2, 5, 4], -1.0, 1.0, 21)
        };
        check_gradients(
            &format!("matmul_ex {ta} {tb}"),
            &[a, b],
            |t| t[0].matmul_ex(&t[1], ta, tb),
            H,
            TOL,
        );
    }
}

#[test]
fn grad_matmul_bias_and_its_values() {
    check_gradients(
        "matmul_bias",
        &[
            input(&[3, 5], -1.0, 1.0, 40),
            input(&[5, 4], -1.0, 1.0, 41),
            input(&[4], -1.0, 1.0, 42),
        ],
        |t| t[0].matmul_bias(&t[1], &t[2]),
        H,
        TOL,
    );
    // Values against matmul + add, on shapes split across threads by rows and by columns
    // (not multiples of the 16-row split), one below the threading threshold, and one
    // short product through a large weight (computed column-major, bias added in the
    // transpose).
    let dev = Device::cpu();
    for (seed, (m, k, n)) in [(3, 5, 4), (301, 40, 23), (21, 300, 700), (130, 1030, 1019)]
        .into_iter()
        .enumerate()
    {
        let seed = 50 + 3 * seed as u64;
        let x = Tensor::from_vec(random_vec(m * k, -1.0, 1.0, seed), &[m, k], &dev).unwrap();
        let w = Tensor::from_vec(random_vec(k * n, -1.0, 1.0, seed + 1), &[k, n], &dev).unwrap();
        let b = Tensor::from_vec(random_vec(n, -1.0, 1.0, seed + 2), &[n], &dev).unwrap();
        let fused = x.matmul_bias(&w, &b).unwrap().to_vec().unwrap();
        let plain = x.matmul(&w).unwrap().add(&b).unwrap().to_vec().unwrap();
        let worst = crate::common::max_abs_diff(&fused, &plain);
        assert!(
            worst <= 1e-4,
            "[{m}, {k}] @ [{k}, {n}] + [{n}]: max difference {worst}"
        );
    }
    let x = Tensor::zeros(&[2, 3], &dev).unwrap();
    let w = Tensor::zeros(&[3, 4], &dev).unwrap();
    assert!(x
        .matmul_bias(&w, &Tensor::zeros(&[5], &dev).unwrap())
        .is_err());
    assert!(x
        .matmul_bias(&x, &Tensor::zeros(&[3], &dev).unwrap())
        .is_err());
}

#[test]
fn grad_softmax_layer_norm_mse() {
    let x = input(&[3, 7], -2.0, 2.0, 22);
    check_gradients(
        "softmax",
        std::slice::from_ref(&x),
        |t| t[0].softmax(),
        H,
        TOL,
    );
    check_gradients(
        "log_softmax",
        std::slice::from_ref(&x),
        |t| t[0].log_softmax(),
        H,
        TOL,
    );
    check_gradients(
        "layer_norm",
        &[
            x.clone(),
            input(&[7], 0.5, 1.5, 23),
            input(&[7], -0.5, 0.5, 24),
        ],
        |t| t[0].layer_norm(&t[1], &t[2], 1e-5),
        H,
        1e-2,
    );
    check_gradients(
        "mse_loss",
        &[x, input(&[3, 7], -1.0, 1.0, 25)],
        |t| t[0].mse_loss(&t[1]),
        H,
        TOL,
    );
}

#[test]
fn gradients_accumulate_over_reuse_and_skip_constants() {
    let dev = Device::cpu();
    let x = Tensor::var(vec![1.0, 2.0, -3.0], &[3], &dev).unwrap();
    let c = Tensor::from_vec(vec![4.0, 5.0, 6.0], &[3], &dev).unwrap();
    // y = x*x + x*c + x  =>  dy/dx = 2x + c + 1
    let y = x
        .mul(&x)
        .unwrap()
        .add(&x.mul(&c).unwrap())
        .unwrap()
        .add(&x)
        .unwrap()
        .sum_all()
        .unwrap();
    let grads = y.backward().unwrap();
    assert_eq!(
        grads.get(&x).unwrap().to_vec().unwrap(),
        vec![7.0, 10.0, 1.0]
    );
    assert!(grads.get(&c).is_none(), "a constant gets no gradient");
    assert!(
        !c.mul(&c).unwrap().tracks_grad(),
        "no graph is recorded without vars"
    );
    let d = x.detach();
    assert!(!d.mul(&d).unwrap().tracks_grad(), "detach cuts the graph");
    assert!(
        c.sum_all().unwrap().backward().is_err(),
        "backward without vars is an error"
    );
}

#[test]
fn a_weight_used_by_three_linear_layers_gets_the_sum_of_their_gradients() {
    // loss = sum(x1 W + b) + 2 sum(x2 W + b) + 3 sum(x3 W + b), so
    // dW[i, j] = sum_r x1[r, i] + 2 sum_r x2[r, i] + 3 sum_r x3[r, i] and db[j] = n1 + 2 n2 + 3 n3.
    // The second and third terms are added onto the running sum in place (gemm with
    // accumulation); the sizes are large enough to split the product across threads.
    let dev = Device::cpu();
    let (k, n) = (300, 700);
    let rows = [37, 50, 3];
    let xs: Vec<Vec<f32>> = rows
        .iter()
        .enumerate()
        .map(|(i, &r)| random_vec(r * k, -1.0, 1.0, 70 + i as u64))
        .collect();
    let w = Tensor::var(random_vec(k * n, -1.0, 1.0, 80), &[k, n], &dev).unwrap();
    let b = Tensor::var(vec![0.5; n], &[n], &dev).unwrap();
    let mut loss: Option<Tensor> = None;
    for (i, (x, &r)) in xs.iter().zip(&rows).enumerate() {
        let x = Tensor::from_vec(x.clone(), &[r, k], &dev).unwrap();
        let term = x
            .matmul_bias(&w, &b)
            .unwrap()
            .sum_all()
            .unwrap()
            .mul_scalar((i + 1) as f32)
            .unwrap();
        loss = Some(match loss {
            Some(l) => l.add(&term).unwrap(),
            None => term,
        });
    }
    let grads = loss.unwrap().backward().unwrap();
    let dw = grads.get(&w).unwrap().to_vec().unwrap();
    let mut worst = 0.0f32;
    for i in 0..k {
        let want: f64 = xs
            .iter()
            .zip(&rows)
            .enumerate()
            .map(|(t, (x, &r))| {
                (t + 1) as f64 * (0..r).map(|row| x[row * k + i] as f64).sum::<f64>()
            })
            .sum();
        for j in 0..n {
            worst = worst.max((dw[i * n + j] - want as f32).abs());
        }
    }
    assert!(worst <= 1e-3, "dW max error {worst}");
    let want_db = (37 + 2 * 50 + 3 * 3) as f32;
    assert!(grads
        .get(&b)
        .unwrap()
        .to_vec()
        .unwrap()
        .iter()
        .all(|&d| (d - want_db).abs() <= 1e-3));
}

#[test]
fn layer_norm_values_and_gradients_match_f64_loops_on_a_large_ragged_batch() {
    // 300 rows of 131: split across threads in 64-row tasks, rows not a multiple of the
    // 8 summation lanes. Loss = sum(layer_norm(x) * c) for a fixed c, so the output
    // gradient is c.
    let (rows, cols, eps) = (300usize, 131usize, 1e-5f64);
    let dev = Device::cpu();
    let xv = random_vec(rows * cols, -2.0, 3.0, 90);
    let wv = random_vec(cols, 0.5, 1.5, 91);
    let bv = random_vec(cols, -0.5, 0.5, 92);
    let cv = random_vec(rows * cols, -1.0, 1.0, 93);
    let x = Tensor::var(xv.clone(), &[rows, cols], &dev).unwrap();
    let w = Tensor::var(wv.clone(), &[cols], &dev).unwrap();
    let b = Tensor::var(bv.clone(), &[cols], &dev).unwrap();
    let c = Tensor::from_vec(cv.clone(), &[rows, cols], &dev).unwrap();
    let y = x.layer_norm(&w, &b, eps as f32).unwrap();
    let grads = y.mul(&c).unwrap().sum_all().unwrap().backward().unwrap();
    let (y, dx) = (
        y.to_vec().unwrap(),
        grads.get(&x).unwrap().to_vec().unwrap(),
    );
    let (dw, db) = (
        grads.get(&w).unwrap().to_vec().unwrap(),
        grads.get(&b).unwrap().to_vec().unwrap(),
    );
    let mut want_dw = vec![0.0f64; cols];
    let mut want_db = vec![0.0f64; cols];
    let close = |got: f32, want: f64, what: &str| {
        assert!(
            (got as f64 - want).abs() <= 1e-4 * (1.0 + want.abs()),
            "{what}: {got} vs {want}"
        );
    };
    for r in 0..rows {
        let xr: Vec<f64> = xv[r * cols..(r + 1) * cols]
            .iter()
            .map(|&v| v as f64)
            .collect();
        let mean = xr.iter().sum::<f64>() / cols as f64;
        let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / cols as f64;
        let rstd = 1.0 / (var + eps).sqrt();
        let xhat: Vec<f64> = xr.iter().map(|v| (v - mean) * rstd).collect();
        let g: Vec<f64> = cv[r * cols..(r + 1) * cols]
            .iter()
            .map(|&v| v as f64)
            .collect();
        let dxhat: Vec<f64> = (0..cols).map(|j| g[j] * wv[j] as f64).collect();
        let a = dxhat.iter().sum::<f64>() / cols as f64;
        let cc = (0..cols).map(|j| dxhat[j] * xhat[j]).sum::<f64>() / cols as f64;
        for j in 0..cols {
            close(y[r * cols + j], xhat[j] * wv[j] as f64 + bv[j] as f64, "y");
            close(dx[r * cols + j], (dxhat[j] - a - xhat[j] * cc) * rstd, "dx");
            want_dw[j] += g[j] * xhat[j];
            want_db[j] += g[j];
        }
    }
    for j in 0..cols {
        close(dw[j], want_dw[j], "dweight");
        close(db[j], want_db[j], "dbias");
    }
}
