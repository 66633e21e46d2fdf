//! `xembody simulate`: a robot trajectory replayed in the simulated Panda + SoftHand, its
//! outcome printed and the episode pictured. Without --mcap the trajectory is the scripted
//! expert's for a task drawn from the seed; with --mcap it is episode K of a robot dataset
//! (the ball is the episode's, unless --ball is given).

use super::Run;
use crate::data::mcap::read_dataset;
use crate::data::{TaskParams, Trajectory};
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::sim::render::render_episode;
use crate::sim::write_episode_replay;
use crate::sim::{expert, Ball, Episode, EpisodeOptions, EpisodeOutcome, Panda};
use clap::{Parser, ValueEnum};
use std::path::{Path, PathBuf};

/// A ball on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BallArg {
    /// The small, light foam ball.
    Light,
    /// The tennis ball.
    Tennis,
}

impl From<BallArg> for Ball {
    fn from(b: BallArg) -> Ball {
        match b {
            BallArg::Light => Ball::Light,
            BallArg::Tennis => Ball::Tennis,
        }
    }
}

/// Arguments of `simulate`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Replays a robot trajectory in the simulated Panda + SoftHand, prints the outcome and writes a picture of the episode"
)]
pub struct SimulateArgs {
    /// Seed of the expert's task (without --mcap).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The ball [default: the episode's, else tennis].
    #[arg(long, value_enum)]
    pub ball: Option<BallArg>,
    /// A robot dataset written by `write_dataset` to replay an episode of.
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// Episode of --mcap to replay.
    #[arg(long, default_value_t = 0)]
    pub episode: usize,
    /// Picture to write.
    #[arg(long, default_value = "episode.png")]
    pub out: PathBuf,
    /// Also write the episode as a replay MCAP for Foxglove and `ros2 bag play` + rviz2
    /// (robot description, TF, joint states, ball, commanded trajectory, outcome).
    #[arg(long, value_name = "PATH")]
    pub replay: Option<PathBuf>,
}

impl SimulateArgs {
    /// The trajectory to replay and its ball.
    fn trajectory(&self, panda: &Panda) -> Result<(Trajectory, Ball)> {
        let chosen = self.ball.map(Ball::from);
        if let Some(path) = &self.mcap {
            return episode_of(path, self.episode, chosen);
        }
        let ball = chosen.unwrap_or(Ball::Tennis);
        let task = TaskParams::sample(&mut Rng::new(self.seed), ball);
        println!(
            "task: {} ball, release speed {:.3} m/s, lift {:.3} m, lateral offset {:.3} m, release at {:.0} % of the trajectory",
            ball.name(),
            task.release_speed,
            task.release_lift,
            task.lateral_offset,
            100.0 * task.release_phase
        );
        let plan = expert::plan(panda, &task)?;
        println!(
            "plan: release at {:.3} s with {:.3} m/s up, catch at {:.3} s",
            plan.release_time, plan.release_velocity.z, plan.catch_time
        );
        Ok((plan.trajectory, ball))
    }
}

/// Episode `k` of the robot dataset at `path` and its ball (`ball` if given).
fn episode_of(path: &Path, k: usize, ball: Option<Ball>) -> Result<(Trajectory, Ball)> {
    let dataset = read_dataset(path)?;
    let traj = dataset.trajectories().get(k).ok_or_else(|| {
        Error::invalid(
            "--episode",
            format!("{} has {} episodes", path.display(), dataset.len()),
        )
    })?;
    let ball = ball.or(dataset.info()[k].ball).unwrap_or(Ball::Tennis);
    println!(
        "replaying episode {k} of {} ({} ball)",
        path.display(),
        ball.name()
    );
    Ok((traj.clone(), ball))
}

impl Run for SimulateArgs {
    fn run(self) -> Result<()> {
        if let (Some(replay), Some(input)) = (&self.replay, &self.mcap) {
            crate::fsutil::refuse_overwrite(replay, &[input])?;
        }
        let panda = Panda::shipped()?;
        let (trajectory, ball) = self.trajectory(panda)?;
        let t0 = std::time::Instant::now();
        let outcome = Episode::run_with(panda, &trajectory, ball, &EpisodeOptions::default())?;
        let wall = t0.elapsed().as_secs_f64();
        print_outcome(&outcome, wall);
        render_episode(&self.out, panda, &outcome)?;
        println!("picture: {}", self.out.display());
        if let Some(path) = &self.replay {
            write_episode_replay(path, panda, &outcome)?;
            println!("replay: {}", path.display());
        }
        Ok(())
    }
}

fn print_outcome(outcome: &EpisodeOutcome, wall: f64) {
    let opt = |v: Option<f64>, unit: &str| match v {
        Some(v) => format!("{v:.3} {unit}"),
        None => "-".to_string(),
    };
    println!(
        "success: {}{}",
        outcome.success,
        outcome
            .failure
            .map(|f| format!(" ({})", f.name()))
            .unwrap_or_default()
    );
    println!(
        "release at {}, apex {} above release, catch at {}, catch error {}",
        opt(outcome.release_time, "s"),
        opt(outcome.apex_above_release, "m"),
        opt(outcome.catch_time, "s"),
        opt(outcome.catch_position_error, "m")
    );
    println!(
        "touched table/floor {}, touched arm {}, held at end {}",
        outcome.touched_table_or_floor, outcome.touched_arm, outcome.held_at_end
    );
    println!(
        "peak torque / limit per joint: {}",
        outcome
            .peak_torque_fraction
            .map(|v| format!("{:.0} %", 100.0 * v))
            .join(", ")
    );
    println!(
        "peak tracking error per joint: {}",
        outcome
            .peak_tracking_error
            .map(|v| format!("{v:.4} rad"))
            .join(", ")
    );
    println!("limits: {}", outcome.limits);
    println!(
        "simulated {:.2} s in {:.3} s wall (cpu, 1 thread)",
        outcome.sim_time, wall
    );
}
