//! CPU matmul throughput (GFLOP/s) on 1 and 2 threads for square sizes and the default
//! CycleVAE and behavior-transformer layer shapes (forward and the two transposed
//! products of backward), against the `gemm` crate on the same operands in the same
//! process (interleaved rep by rep, so a change of the machine's load hits both), beside
//! NumPy's `a @ b` on the same shapes and thread counts when `$PYTHON` (default python3)
//! has numpy; and the per-op overhead of a 1,000-float add.
//!
//! cargo bench --bench cpu_matmul

use std::process::Command;
use std::time::Instant;
use xembody::{Device, Tensor};

/// A product: label, (m, k, n), transposition flags.
struct Case {
    label: String,
    m: usize,
    k: usize,
    n: usize,
    lhs_t: bool,
    rhs_t: bool,
}

fn cases() -> Vec<Case> {
    let mut v: Vec<Case> = [128, 256, 512, 1024, 2048]
        .into_iter()
        .map(|s| Case {
            label: format!("square {s}"),
            m: s,
            k: s,
            n: s,
            lhs_t: false,
            rhs_t: false,
        })
        .collect();
    // Default CycleVAE encoder layers at batch 128: 3968 = 128 steps x 31 human channels.
    for (k, n) in [(3968, 1024), (1024, 512)] {
        v.push(Case {
            label: format!("fwd 128x{k} @ {k}x{n}"),
            m: 128,
            k,
            n,
            lhs_t: false,
            rhs_t: false,
        });
        v.push(Case {
            label: format!("dW {k}x128 @ 128x{n} (lhs^T)"),
            m: k,
            k: 128,
            n,
            lhs_t: true,
            rhs_t: false,
        });
        v.push(Case {
            label: format!("dX 128x{n} @ {n}x{k} (rhs^T)"),
            m: 128,
            k: n,
            n: k,
            lhs_t: false,
            rhs_t: true,
        });
    }
    // Behavior-transformer layers at batch 64 x 127 = 8128 rows, d_model 128, MLP 512:
    // forward, and the two products of backward for each weight shape.
    for (k, n) in [(128, 128), (128, 384), (128, 512), (512, 128)] {
        v.push(Case {
            label: format!("bt fwd 8128x{k} @ {k}x{n}"),
            m: 8128,
            k,
            n,
            lhs_t: false,
            rhs_t: false,
        });
        v.push(Case {
            label: format!("bt dW {k}x8128 @ 8128x{n} (lhs^T)"),
            m: k,
            k: 8128,
            n,
            lhs_t: true,
            rhs_t: false,
        });
        v.push(Case {
            label: format!("bt dX 8128x{n} @ {n}x{k} (rhs^T)"),
            m: 8128,
            k: n,
            n: k,
            lhs_t: false,
            rhs_t: true,
        });
    }
    v
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    xs[xs.len() / 2]
}

/// GFLOP/s of xembody's matmul and of the `gemm` crate (a row-major output, its own
/// rayon split over `threads`) on the same operands, timed alternately.
fn gflops(case: &Case, threads: usize) -> (f64, f64) {
    let dev = Device::cpu();
    let (m, k, n) = (case.m, case.k, case.n);
    let a_shape = if case.lhs_t { [k, m] } else { [m, k] };
    let b_shape = if case.rhs_t { [n, k] } else { [k, n] };
    let a = Tensor::full(0.5, &a_shape, &dev).expect("alloc a");
    let b = Tensor::full(0.25, &b_shape, &dev).expect("alloc b");
    let (a_host, b_host) = (a.to_vec().expect("read a"), b.to_vec().expect("read b"));
    let mut c_host = vec![0.0f32; m * n];
    // Strides of op(a) [m, k] and op(b) [k, n] in their buffers.
    let (a_rs, a_cs) = if case.lhs_t { (1, m) } else { (k, 1) };
    let (b_rs, b_cs) = if case.rhs_t { (1, k) } else { (n, 1) };
    let reference = |c: &mut [f32]| {
        // SAFETY: a_host, b_host and c hold exactly the [m, k], [k, n] and [m, n] views
        // addressed by these strides; c is not read (read_dst = false).
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a_host.as_ptr(),
                a_cs as isize,
                a_rs as isize,
                b_host.as_ptr(),
                b_cs as isize,
                b_rs as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::Rayon(threads),
            );
        }
    };
    let flops = 2.0 * (m * n * k) as f64;
    let reps = (2e10 / flops).clamp(5.0, 50.0) as usize;
    let _ = a.matmul_ex(&b, case.lhs_t, case.rhs_t).expect("warm up");
    reference(&mut c_host);
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for _ in 0..reps {
        let t = Instant::now();
        let c = a.matmul_ex(&b, case.lhs_t, case.rhs_t).expect("matmul");
        std::hint::black_box(&c);
        ours.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        reference(&mut c_host);
        std::hint::black_box(&c_host);
        theirs.push(t.elapsed().as_secs_f64());
    }
    (flops / median(ours) / 1e9, flops / median(theirs) / 1e9)
}

/// NumPy GFLOP/s for each case (non-transposed shapes of the same m, k, n), if available.
fn numpy(threads: usize, cases: &[Case]) -> Option<Vec<f64>> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/numpy_matmul.py");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let mut cmd = Command::new(python);
    cmd.arg(script).arg(threads.to_string());
    for c in cases {
        cmd.args([c.m.to_string(), c.k.to_string(), c.n.to_string()]);
    }
    let out = cmd.output().ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8(out.stdout).ok()?;
    let values: Vec<f64> = text
        .lines()
        .filter_map(|l| l.split_whitespace().nth(3)?.parse().ok())
        .collect();
    (values.len() == cases.len()).then_some(values)
}

fn per_op_overhead_us(dev: &Device) -> f64 {
    let a = Tensor::full(1.0, &[1000], dev).expect("alloc");
    let b = Tensor::full(2.0, &[1000], dev).expect("alloc");
    let reps = 20_000;
    let mut samples = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let mut c = a.clone();
        for _ in 0..reps {
            c = c.add(&b).expect("add");
        }
        std::hint::black_box(c.to_vec().expect("read"));
        samples.push(t.elapsed().as_secs_f64() * 1e6 / reps as f64);
    }
    median(samples)
}

fn main() {
    let cases = cases();
    let cpu_name = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown cpu".into());
    println!("cpu matmul, f32, median GFLOP/s ({cpu_name})");
    let mut results = Vec::new();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        let pairs: Vec<(f64, f64)> =
            pool.install(|| cases.iter().map(|c| gflops(c, threads)).collect());
        let reference = numpy(threads, &cases);
        results.push((threads, pairs, reference));
    }
    let mut header = String::from("| shape |");
    for (threads, _, _) in &results {
        header += &format!(
            " xembody {threads} thr | gemm crate {threads} thr | ratio | numpy {threads} thr | ratio |"
        );
    }
    println!("{header}");
    println!("|---|{}", "---|---|---|---|---|".repeat(results.len()));
    for (i, c) in cases.iter().enumerate() {
        let mut row = format!("| {} |", c.label);
        for (_, pairs, reference) in &results {
            let (ours, gemm) = pairs[i];
            row += &format!(" {ours:.1} | {gemm:.1} | {:.2} |", ours / gemm);
            match reference {
                Some(r) => row += &format!(" {:.1} | {:.2} |", r[i], ours / r[i]),
                None => row += " n/a | n/a |",
            }
        }
        println!("{row}");
    }
    if results.iter().any(|r| r.2.is_none()) {
        println!("(numpy reference unavailable: set PYTHON to an interpreter with numpy)");
    }
    let dev = Device::cpu();
    println!(
        "per-op overhead, add of 1000 floats: {:.2} us/op ({})",
        per_op_overhead_us(&dev),
        dev.describe()
    );
}
