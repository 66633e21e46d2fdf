//! Limit projection speed: time of `sim::limit_projection::project` per trajectory on one
//! thread, on expert plans with 1 mrad of white frame-to-frame noise on every joint (the
//! size of the decoders' jitter: their projected change is 0.4-0.6 mrad RMS), and beside
//! it the time of one full limit check, which every projection round runs.
//!
//! It also prints a hash of the bits of every projected trajectory, so that two builds
//! can be checked to project to the same values (a speed-up that keeps them prints the
//! same hash).
//!
//! cargo bench --bench limit_projection [-- COUNT]   (default 16 trajectories)

use std::time::Instant;
use xembody::data::{TaskParams, Trajectory};
use xembody::rng::Rng;
use xembody::sim::cholesky::Cholesky;
use xembody::sim::expert::plan;
use xembody::sim::limit_projection::{project, ProjectionOptions};
use xembody::sim::{limits, Ball, Panda, DOF};
use xembody::Result;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `traj` with independent N(0, sigma^2) added to every joint angle of every frame.
fn jittered(traj: &Trajectory, sigma: f64, rng: &mut Rng) -> Trajectory {
    let mut out = traj.clone();
    let dim = out.dim();
    for frame in out.values.chunks_mut(dim) {
        for q in frame.iter_mut().take(DOF) {
            *q += (sigma * rng.normal()) as f32;
        }
    }
    out
}

/// FNV-1a over the bits of every value of `traj`, continuing from `h`.
fn bits_hash(h: u64, traj: &Trajectory) -> u64 {
    traj.values.iter().fold(h, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Median time of one factor and one solve of a 128 x 128 symmetric positive definite
/// matrix (the size of a 128-frame trajectory's normal matrix), us: medians of 31 runs of
/// 20 factors and 2,000 solves each, so that a busy moment moves few runs.
fn cholesky_us() -> Result<(f64, f64)> {
    let n = 128;
    let b: Vec<f64> = (0..n * n).map(|k| (0.37 * k as f64).sin()).collect();
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let dot: f64 = (0..n).map(|k| b[k * n + i] * b[k * n + j]).sum();
            m[i * n + j] = dot / n as f64 + f64::from(u8::from(i == j));
        }
    }
    let (mut factor_us, mut solve_us) = (vec![], vec![]);
    let start: Vec<f64> = (0..n).map(|i| (0.9 * i as f64).cos()).collect();
    let mut rhs = start.clone();
    for _ in 0..31 {
        let t = Instant::now();
        let mut factor = Cholesky::factor(&m, n, "bench matrix")?;
        for _ in 1..20 {
            factor = std::hint::black_box(Cholesky::factor(&m, n, "bench matrix")?);
        }
        factor_us.push(1e6 * t.elapsed().as_secs_f64() / 20.0);
        let t = Instant::now();
        for _ in 0..2000 {
            // From the same right-hand side each time: repeated solves would shrink it
            // towards subnormal numbers, which are slow.
            rhs.copy_from_slice(&start);
            factor.solve_in_place(std::hint::black_box(&mut rhs))?;
        }
        solve_us.push(1e6 * t.elapsed().as_secs_f64() / 2000.0);
    }
    Ok((median(factor_us), median(solve_us)))
}

fn main() -> Result<()> {
    let count: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(16);
    let panda = Panda::shipped()?;
    let options = ProjectionOptions::default();
    let mut rng = Rng::new(17);
    let (mut project_ms, mut check_ms, mut rounds, mut feasible) = (vec![], vec![], 0, 0);
    let mut iterations = 0;
    let mut change = vec![];
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for i in 0..count {
        let ball = if i % 2 == 0 {
            Ball::Light
        } else {
            Ball::Tennis
        };
        let task = TaskParams::sample(&mut Rng::for_item(3, i as u64), ball);
        let expert = plan(panda, &task)?.trajectory;
        let noisy = jittered(&expert, 1e-3, &mut rng);
        let t = Instant::now();
        let report = limits::check(&noisy, ball)?;
        check_ms.push(1e3 * t.elapsed().as_secs_f64());
        let t = Instant::now();
        let p = project(&noisy, ball, &options)?;
        project_ms.push(1e3 * t.elapsed().as_secs_f64());
        hash = bits_hash(hash, &p.trajectory);
        rounds += p.rounds;
        iterations += p.iterations;
        feasible += usize::from(p.report.ok());
        change.push(1e3 * p.change_rms);
        if i == 0 {
            println!("first input: {} violations", report.violations.len());
        }
    }
    println!(
        "limit projection, {count} jittered expert plans (cpu, 1 thread): median {:.1} ms per trajectory \
         (max {:.1}), {:.2} rounds and {:.0} ADMM iterations on average, {feasible}/{count} feasible, median change {:.2} mrad; \
         one limit check: median {:.2} ms; bits {hash:016x}",
        median(project_ms.clone()),
        project_ms.iter().cloned().fold(0.0, f64::max),
        rounds as f64 / count as f64,
        iterations as f64 / count as f64,
        median(change),
        median(check_ms),
    );
    let (factor_us, solve_us) = cholesky_us()?;
    println!(
        "Cholesky of a 128 x 128 normal matrix: factor median {factor_us:.1} us, solve median {solve_us:.2} us"
    );
    Ok(())
}
