//! Does the episode's outcome depend on how many constraint-solver iterations (rapier
//! substeps) each 1 ms tick gets? The same trajectories (the scripted expert on sampled
//! tasks, as planned and under perturbations harsh enough that some tosses fail, open
//! loop and with the adaptive catch) run at 8, 4, 2 and 1 iterations; each count is
//! compared trial by trial with 8: same success and failure reason, and the largest change
//! of the release time, the catch time and the catch position error.
//!
//! cargo run --release --example solver_convergence -- [TASKS_PER_BALL] [SEED]
use clap::Parser;
use rayon::prelude::*;
use std::time::Instant;
use xembody::data::{TaskParams, Trajectory};
use xembody::platform::AdaptiveCatch;
use xembody::rng::Rng;
use xembody::sim::expert::plan;
use xembody::sim::perturbation::Perturbation;
use xembody::sim::{Ball, Episode, EpisodeOptions, EpisodeOutcome, Panda};
use xembody::Result;

/// Iteration counts compared; the first is the reference.
const ITERATIONS: [usize; 4] = [8, 4, 2, 1];

/// What is compared of one episode.
#[derive(Clone, Debug)]
struct Summary {
    failure: Option<&'static str>,
    release: Option<f64>,
    catch: Option<f64>,
    catch_error: Option<f64>,
}

impl Summary {
    fn of(out: &EpisodeOutcome) -> Summary {
        Summary {
            failure: out.failure.map(|f| f.name()),
            release: out.release_time,
            catch: out.catch_time,
            catch_error: out.catch_position_error,
        }
    }
}

/// Largest |a - b| over the trials where both have the value.
fn max_change(a: &[Summary], b: &[Summary], field: fn(&Summary) -> Option<f64>) -> f64 {
    a.iter()
        .zip(b)
        .filter_map(|(x, y)| Some((field(x)? - field(y)?).abs()))
        .fold(0.0, f64::max)
}

/// Positional arguments.
#[derive(Parser)]
#[command(
    about = "Compares 8, 4, 2 and 1 constraint-solver iterations per tick on the same expert tosses"
)]
struct Args {
    /// Sampled tasks per ball.
    #[arg(default_value_t = 20)]
    tasks_per_ball: u64,
    /// Seed of the task sampling (and of the camera noise).
    #[arg(default_value_t = 11)]
    seed: u64,
}

fn main() -> std::process::ExitCode {
    xembody::cli::finish("solver_convergence", run())
}

fn run() -> Result<()> {
    let Args {
        tasks_per_ball: n,
        seed,
    } = Args::parse();
    let panda = Panda::shipped()?;
    let perturbations = [
        Perturbation::AsPlanned,
        Perturbation::MovingAverage(11),
        Perturbation::JointOffset(0.12),
        Perturbation::Delay(10),
    ];
    // Every trial: (ball, trajectory, adaptive catch seed or None).
    let mut trials: Vec<(Ball, Trajectory, Option<u64>)> = Vec::new();
    for ball in Ball::ALL {
        for j in 0..n {
            let task = TaskParams::sample(&mut Rng::for_item(seed, j), ball);
            let Ok(planned) = plan(panda, &task) else {
                continue;
            };
            for perturbation in perturbations {
                let t = perturbation.apply(&planned.trajectory)?;
                trials.push((ball, t.clone(), None));
                trials.push((ball, t, Some(seed ^ (j << 8))));
            }
        }
    }
    println!(
        "{} trials: {n} tasks per ball x {} perturbations ({}) x open loop / adaptive catch",
        trials.len(),
        perturbations.len(),
        perturbations.map(|p| p.name()).join(", ")
    );
    println!("| iterations per tick | successes | same outcome as 8 | max change of release time, ms | of catch time, ms | of catch error, mm | wall per episode, ms (cpu, 1 thread) |");
    println!("|---|---|---|---|---|---|---|");
    let mut reference: Option<Vec<Summary>> = None;
    for iterations in ITERATIONS {
        let started = Instant::now();
        let runs: Vec<Summary> = trials
            .par_iter()
            .map(|(ball, t, adaptive)| -> Result<Summary> {
                let options = EpisodeOptions {
                    solver_iterations: iterations,
                    adaptive_catch: adaptive.map(AdaptiveCatch::bench).transpose()?,
                    ..EpisodeOptions::default()
                };
                Ok(Summary::of(&Episode::run_with(panda, t, *ball, &options)?))
            })
            .collect::<Result<_>>()?;
        let per_episode = started.elapsed().as_secs_f64() * rayon::current_num_threads() as f64
            / runs.len() as f64;
        let reference = reference.get_or_insert_with(|| runs.clone());
        let successes = runs.iter().filter(|r| r.failure.is_none()).count();
        let same = runs
            .iter()
            .zip(reference.iter())
            .filter(|(a, b)| a.failure == b.failure)
            .count();
        println!(
            "| {iterations} | {successes}/{} | {same}/{} | {:.1} | {:.1} | {:.1} | {:.0} |",
            runs.len(),
            runs.len(),
            1e3 * max_change(&runs, reference, |s| s.release),
            1e3 * max_change(&runs, reference, |s| s.catch),
            1e3 * max_change(&runs, reference, |s| s.catch_error),
            1e3 * per_episode
        );
    }
    Ok(())
}
