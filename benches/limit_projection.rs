//! Limit projection speed: time of `sim::limit_projection::project` per trajectory on one
//! thread, on expert plans with 1 mrad of white frame-to-frame noise on every joint (the
//! size of the decoders' jitter: their projected change is 0.4-0.6 mrad RMS), and beside
//! it the time of one full limit check, which every projection round runs.
//!
//! cargo bench --bench limit_projection [-- COUNT]   (default 16 trajectories)

use std::time::Instant;
use xembody::data::{TaskParams, Trajectory};
use xembody::rng::Rng;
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
         one limit check: median {:.2} ms",
        median(project_ms.clone()),
        project_ms.iter().cloned().fold(0.0, f64::max),
        rounds as f64 / count as f64,
        iterations as f64 / count as f64,
        median(change),
        median(check_ms),
    );
    Ok(())
}
