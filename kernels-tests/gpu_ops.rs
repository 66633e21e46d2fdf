//! Every tensor op on the GPU against the CPU backend, forward values and gradients, on
//! random data and shapes that are not multiples of the tile sizes (1, primes, ragged).

use crate::common::{compare_on_gpu, gpu_or_skip, random_vec, GpuCase};
use xembody::backend::{BinaryOp, Derivative, UnaryOp};
use xembody::{Result, Tensor};

fn inp(shape: &[usize], lo: f32, hi: f32, seed: u64) -> (Vec<f32>, Vec<usize>) {
    (
        random_vec(shape.iter().product(), lo, hi, seed),
        shape.to_vec(),
    )
}

fn case(
    name: impl Into<String>,
    inputs: Vec<(Vec<f32>, Vec<usize>)>,
    tol: (f32, f32),
    f: impl Fn(&[Tensor]) -> Result<Tensor> + 'static,
) -> GpuCase {
    GpuCase {
        name: name.into(),
        inputs,
        f: Box::new(f),
        tol,
        grads: true,
    }
}

const EW: (f32, f32) = (1e-5, 1e-5);

/// Every op of the op table's `ALL` lists at its declared domain (and powf at a negative
/// exponent); gradients too where the op has a backward rule.
fn elementwise_cases(out: &mut Vec<GpuCase>) {
    let extra = [UnaryOp::Powf(-1.5)];
    for &op in UnaryOp::ALL.iter().chain(&extra) {
        let d = op.domain();
        // Transcendentals differ by a few ulps between backends; gradients pass through
        // several kernels, hence the floor under the op's own tolerance.
        let (abs, rel) = op.gpu_tolerance();
        for shape in [vec![1], vec![7, 13], vec![257, 3]] {
            let mut c = case(
                format!("{op:?} {shape:?}"),
                vec![inp(&shape, d.start, d.end, 1)],
                (abs.max(2e-5), rel.max(2e-5)),
                move |t| t[0].unary(op),
            );
            c.grads = op.derivative() != Derivative::Unavailable;
            out.push(c);
        }
    }
    for &op in BinaryOp::ALL {
        let (da, db) = op.domain();
        let (abs, rel) = op.gpu_tolerance();
        for (sa, sb) in [
            (vec![7, 13], vec![7, 13]),
            (vec![5, 1, 13], vec![3, 1]),
            (vec![1], vec![4, 129]),
            (vec![2, 3, 5, 7], vec![5, 1]),
            (vec![100_003], vec![100_003]),
        ] {
            let mut c = case(
                format!("{op:?} {sa:?} {sb:?}"),
                vec![inp(&sa, da.start, da.end, 2), inp(&sb, db.start, db.end, 3)],
                (abs.max(EW.0), rel.max(EW.1)),
                move |t| t[0].binary(&t[1], op),
            );
            c.grads = op.derivative() != Derivative::Unavailable;
            out.push(c);
        }
    }
}

fn reduction_cases(out: &mut Vec<GpuCase>) {
    for shape in [vec![3, 17, 5], vec![1, 1, 1], vec![2, 1031, 3]] {
        for axis in 0..3 {
            for keep in [false, true] {
                let tol = (1e-4, 1e-4);
                out.push(case(
                    format!("sum {shape:?} axis {axis} keep {keep}"),
                    vec![inp(&shape, -1.0, 1.0, 4)],
                    tol,
                    move |t| t[0].sum(axis, keep),
                ));
                out.push(case(
                    format!("max {shape:?} axis {axis}"),
                    vec![inp(&shape, -1.0, 1.0, 5)],
                    EW,
                    move |t| t[0].max(axis, keep),
                ));
                out.push(case(
                    format!("min {shape:?} axis {axis}"),
                    vec![inp(&shape, -1.0, 1.0, 6)],
                    EW,
                    move |t| t[0].min(axis, keep),
                ));
            }
        }
    }
    for n in [1, 255, 256, 257, 100_003] {
        out.push(case(
            format!("sum_all [{n}]"),
            vec![inp(&[n], -1.0, 1.0, 7)],
            (1e-3, 1e-4),
            |t| t[0].sum_all(),
        ));
        out.push(case(
            format!("max_all [{n}]"),
            vec![inp(&[n], -1.0, 1.0, 8)],
            EW,
            |t| t[0].max_all(),
        ));
    }
}

fn matmul_cases(out: &mut Vec<GpuCase>) {
    let tol = (1e-4, 1e-4);
    for &(m, k, n) in &[
        (1, 1, 1),
        (1, 7, 1),
        (17, 33, 65),
        (64, 64, 64),
        (130, 70, 190),
        (3, 257, 5),
    ] {
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            let a = if ta { [k, m] } else { [m, k] };
            let b = if tb { [n, k] } else { [k, n] };
            out.push(case(
                format!("matmul {m}x{k}x{n} ta {ta} tb {tb}"),
                vec![inp(&a, -1.0, 1.0, 9), inp(&b, -1.0, 1.0, 10)],
                tol,
                move |t| t[0].matmul_ex(&t[1], ta, tb),
            ));
        }
    }
    out.push(case(
        "matmul batch broadcast [2,1,13,7]@[3,7,9]",
        vec![
            inp(&[2, 1, 13, 7], -1.0, 1.0, 11),
            inp(&[3, 7, 9], -1.0, 1.0, 12),
        ],
        tol,
        |t| t[0].matmul(&t[1]),
    ));
    out.push(case(
        "matmul shared rhs [5,31,17]@[17,3]",
        vec![
            inp(&[5, 31, 17], -1.0, 1.0, 13),
            inp(&[17, 3], -1.0, 1.0, 14),
        ],
        tol,
        |t| t[0].matmul(&t[1]),
    ));
}

fn layout_and_row_cases(out: &mut Vec<GpuCase>) {
    let x = inp(&[3, 7, 11], -2.0, 2.0, 15);
    out.push(case("transpose 0 2", vec![x.clone()], EW, |t| {
        t[0].transpose(0, 2)
    }));
    out.push(case("transpose 1 2", vec![x.clone()], EW, |t| {
        t[0].transpose(1, 2)
    }));
    out.push(case("narrow", vec![x.clone()], EW, |t| {
        t[0].narrow(1, 2, 4)
    }));
    out.push(case(
        "broadcast_to",
        vec![inp(&[7, 1], -1.0, 1.0, 16)],
        EW,
        |t| t[0].broadcast_to(&[3, 7, 11]),
    ));
    out.push(case(
        "cat axis 1",
        vec![x.clone(), inp(&[3, 2, 11], -1.0, 1.0, 17)],
        EW,
        |t| Tensor::cat(&[&t[0], &t[1]], 1),
    ));
    out.push(case(
        "cat axis 2",
        vec![x, inp(&[3, 7, 1], -1.0, 1.0, 18)],
        EW,
        |t| Tensor::cat(&[&t[0], &t[1]], 2),
    ));
    for shape in [vec![1, 1], vec![13, 129], vec![3, 1031]] {
        out.push(case(
            format!("softmax {shape:?}"),
            vec![inp(&shape, -4.0, 4.0, 19)],
            (1e-6, 1e-4),
            |t| t[0].softmax(),
        ));
        out.push(case(
            format!("log_softmax {shape:?}"),
            vec![inp(&shape, -4.0, 4.0, 20)],
            (1e-5, 1e-5),
            |t| t[0].log_softmax(),
        ));
    }
    for cols in [1, 67, 513] {
        out.push(case(
            format!("layer_norm [9, {cols}]"),
            vec![
                inp(&[9, cols], -2.0, 2.0, 21),
                inp(&[cols], 0.5, 1.5, 22),
                inp(&[cols], -0.5, 0.5, 23),
            ],
            (1e-4, 1e-4),
            |t| t[0].layer_norm(&t[1], &t[2], 1e-5),
        ));
    }
    out.push(case(
        "mse_loss",
        vec![inp(&[31, 7], -1.0, 1.0, 24), inp(&[31, 7], -1.0, 1.0, 25)],
        (1e-5, 1e-5),
        |t| t[0].mse_loss(&t[1]),
    ));
}

#[test]
fn gpu_ops_match_the_cpu_reference() {
    let Some(gpu) = gpu_or_skip("gpu_ops") else {
        return;
    };
    let mut cases = Vec::new();
    elementwise_cases(&mut cases);
    reduction_cases(&mut cases);
    matmul_cases(&mut cases);
    layout_and_row_cases(&mut cases);
    let (failures, worst) = compare_on_gpu(&cases, &gpu);
    let max = worst.iter().map(|(_, e)| *e).fold(0.0f32, f32::max);
    println!("gpu_ops: {} kernel cases (forward + gradients) run on {}; largest forward |gpu - cpu| = {max:.3e}", cases.len(), gpu.describe());
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
