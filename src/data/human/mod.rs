//! Synthetic human demonstrations of the toss-and-catch task.
//!
//! A right arm with two fingers ([`arm`]), segment lengths from adult anthropometry
//! ([`anthropometry`]), minimum-jerk movements ([`min_jerk`]), observed by a depth-camera
//! tracker in a varying frame with millimetre noise ([`camera`]); [`demo`] puts them
//! together. [`generate`] makes an unpaired dataset in parallel, [`generate_paired`] the
//! human side of given tasks (the robot expert makes the other side).

pub mod anthropometry;
pub mod arm;
pub mod body_frame;
pub mod camera;
pub mod demo;
pub mod min_jerk;

pub use camera::CameraModel;
pub use demo::{simulate_demo, DemoEvents, HumanDemo, GRAVITY};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::time::Instant;

use super::dataset::{Dataset, ItemInfo};
use super::trajectory::Trajectory;
use crate::error::Result;
use crate::rng::Rng;
use crate::task::Ball;
use crate::task::TaskParams;

/// Options of a human-demonstration run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HumanOptions {
    /// Camera placement spread and tracker noise.
    pub camera: CameraModel,
    /// Show a progress bar on stderr (it hides itself when stderr is not a terminal).
    pub progress: bool,
}

impl Default for HumanOptions {
    fn default() -> Self {
        Self {
            camera: CameraModel::default(),
            progress: true,
        }
    }
}

/// One demonstration of `task` with the default camera model; `rng` draws the person,
/// the camera and the motion.
pub fn generate_one(task: &TaskParams, rng: &mut Rng) -> Result<Trajectory> {
    Ok(simulate_demo(task, &CameraModel::default(), rng)?.trajectory)
}

/// The task of item `index` in an unpaired run seeded with `seed`: ball chosen uniformly,
/// parameters from [`TaskParams::sample`], drawn from the item's own stream.
pub fn sample_task(rng: &mut Rng) -> TaskParams {
    let ball = Ball::ALL[rng.below(Ball::ALL.len())];
    TaskParams::sample(rng, ball)
}

/// `n` demonstrations of independently drawn tasks, in parallel.
///
/// Item `i` uses only `Rng::for_item(seed, i)` (task first, then the demonstration), so
/// the dataset is the same for any number of threads.
pub fn generate(n: usize, seed: u64, options: &HumanOptions) -> Result<Dataset> {
    generate_range(0..n, seed, options)
}

/// Items `range` of [`generate`]'s run of the same seed (a shard of it), each tagged with
/// its index in the whole run.
pub fn generate_range(
    range: std::ops::Range<usize>,
    seed: u64,
    options: &HumanOptions,
) -> Result<Dataset> {
    run(range, seed, options, "human demos", |_, rng| {
        let task = sample_task(rng);
        (
            task,
            simulate_demo(&task, &options.camera, rng).map(|d| d.trajectory),
        )
    })
}

/// The human demonstration of each of `tasks` (a paired set, for evaluation), in parallel;
/// item `i` draws from `Rng::for_item(seed, i)`.
pub fn generate_paired(tasks: &[TaskParams], seed: u64, options: &HumanOptions) -> Result<Dataset> {
    run(
        0..tasks.len(),
        seed,
        options,
        "paired human demos",
        |i, rng| {
            let task = tasks[i];
            (
                task,
                simulate_demo(&task, &options.camera, rng).map(|d| d.trajectory),
            )
        },
    )
}

fn run(
    range: std::ops::Range<usize>,
    seed: u64,
    options: &HumanOptions,
    what: &str,
    make: impl Fn(usize, &mut Rng) -> (TaskParams, Result<Trajectory>) + Sync,
) -> Result<Dataset> {
    let n = range.len();
    let bar = if options.progress {
        ProgressBar::new(n as u64)
    } else {
        ProgressBar::hidden()
    };
    // The template is a constant, so a parse failure is a programming error; fall back to
    // the default style rather than fail a run over cosmetics.
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({per_sec}, eta {eta})")
    {
        bar.set_style(style);
    }
    bar.set_message(what.to_string());
    let start = Instant::now();
    let items: Vec<(Trajectory, ItemInfo)> = range
        .into_par_iter()
        .map(|i| {
            let mut rng = Rng::for_item(seed, i as u64);
            let (task, trajectory) = make(i, &mut rng);
            bar.inc(1);
            Ok((trajectory?, ItemInfo::generated(i as u64, seed, task, true)))
        })
        .collect::<Result<_>>()?;
    let secs = start.elapsed().as_secs_f64();
    bar.finish_with_message(format!(
        "{n} {what} in {secs:.2} s ({:.0} trajectories/s, cpu, {} threads)",
        n as f64 / secs.max(1e-9),
        rayon::current_num_threads()
    ));
    let (trajectories, info) = items.into_iter().unzip();
    Dataset::new(trajectories, info)
}
