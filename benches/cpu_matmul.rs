//! CPU matmul throughput (GFLOP/s) on 1 and 2 threads for square sizes and the default
//! CycleVAE and behavior-transformer layer shapes (forward and the two transposed
//! products of backward), beside NumPy's `a @ b` on the same shapes and thread counts
//! when python3 with numpy is available; and the per-op overhead of a 1,000-float add.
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

fn gflops(case: &Case) -> f64 {
    let dev = Device::cpu();
    let (m, k, n) = (case.m, case.k, case.n);
    let a_shape = if case.lhs_t { [k, m] } else { [m, k] };
    let b_shape = if case.rhs_t { [n, k] } else { [k, n] };
    let a = Tensor::full(0.5, &a_shape, &dev).expect("alloc a");
    let b = Tensor::full(0.25, &b_shape, &dev).expect("alloc b");
    let flops = 2.0 * (m * n * k) as f64;
    let reps = (2e10 / flops).clamp(3.0, 50.0) as usize;
    let _ = a.matmul_ex(&b, case.lhs_t, case.rhs_t).expect("warm up");
    let times: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            let c = a.matmul_ex(&b, case.lhs_t, case.rhs_t).expect("matmul");
            std::hint::black_box(&c);
            t.elapsed().as_secs_f64()
        })
        .collect();
    flops / median(times) / 1e9
}

/// NumPy GFLOP/s for each case (non-transposed shapes of the same m, k, n), if available.
fn numpy(threads: usize, cases: &[Case]) -> Option<Vec<f64>> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/numpy_matmul.py");
    let mut cmd = Command::new("python3");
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
        let ours: Vec<f64> = pool.install(|| cases.iter().map(gflops).collect());
        let reference = numpy(threads, &cases);
        results.push((threads, ours, reference));
    }
    println!(
        "| shape | xembody 1 thr | numpy 1 thr | ratio | xembody 2 thr | numpy 2 thr | ratio |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (i, c) in cases.iter().enumerate() {
        let mut row = format!("| {} |", c.label);
        for (_, ours, reference) in &results {
            match reference {
                Some(r) => {
                    row += &format!(" {:.1} | {:.1} | {:.2} |", ours[i], r[i], ours[i] / r[i])
                }
                None => row += &format!(" {:.1} | n/a | n/a |", ours[i]),
            }
        }
        println!("{row}");
    }
    if results.iter().any(|r| r.2.is_none()) {
        println!("(numpy reference unavailable: pip install numpy)");
    }
    let dev = Device::cpu();
    println!(
        "per-op overhead, add of 1000 floats: {:.2} us/op ({})",
        per_op_overhead_us(&dev),
        dev.describe()
    );
}
