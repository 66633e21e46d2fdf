//! Replays a robot trajectory in the simulated Panda + SoftHand, prints the outcome and
//! writes a picture of the episode.
//!
//! cargo run --release --example simulate -- [--seed N] [--ball light|tennis]
//!     [--mcap FILE.mcap [--episode K]] [--out FILE.png]
//!
//! Without --mcap the trajectory is the scripted expert's for a task drawn from the seed;
//! with --mcap it is episode K (default 0) of a robot dataset written by `write_dataset`
//! (the ball is the episode's, unless --ball is given).

use std::path::PathBuf;
use xembody::data::mcap::read_dataset;
use xembody::data::TaskParams;
use xembody::rng::Rng;
use xembody::sim::render::render_episode;
use xembody::sim::{expert, Ball, Episode, EpisodeOptions, Panda};
use xembody::{Error, Result};

struct Args {
    seed: u64,
    ball: Option<Ball>,
    mcap: Option<PathBuf>,
    episode: usize,
    out: PathBuf,
}

fn parse_args() -> Result<Args> {
    let mut args = Args {
        seed: 1,
        ball: None,
        mcap: None,
        episode: 0,
        out: PathBuf::from("episode.png"),
    };
    let list: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < list.len() {
        let value = list
            .get(i + 1)
            .cloned()
            .ok_or_else(|| Error::invalid("argument", format!("{} needs a value", list[i])))?;
        match list[i].as_str() {
            "--seed" => {
                args.seed = value
                    .parse()
                    .map_err(|_| Error::invalid("--seed", value.clone()))?
            }
            "--episode" => {
                args.episode = value
                    .parse()
                    .map_err(|_| Error::invalid("--episode", value.clone()))?
            }
            "--ball" => {
                args.ball = Some(match value.as_str() {
                    "light" => Ball::Light,
                    "tennis" => Ball::Tennis,
                    other => {
                        return Err(Error::invalid("--ball", format!("{other} (light|tennis)")))
                    }
                })
            }
            "--mcap" => args.mcap = Some(value.into()),
            "--out" => args.out = value.into(),
            other => return Err(Error::invalid("argument", format!("unknown {other}"))),
        }
        i += 2;
    }
    Ok(args)
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let panda = Panda::shipped()?;
    let (trajectory, ball) = match &args.mcap {
        Some(path) => {
            let dataset = read_dataset(path)?;
            let traj = dataset.trajectories().get(args.episode).ok_or_else(|| {
                Error::invalid(
                    "--episode",
                    format!("{} has {} episodes", path.display(), dataset.len()),
                )
            })?;
            let ball = args
                .ball
                .or(dataset.info()[args.episode].ball)
                .unwrap_or(Ball::Tennis);
            println!(
                "replaying episode {} of {} ({} ball)",
                args.episode,
                path.display(),
                ball.name()
            );
            (traj.clone(), ball)
        }
        None => {
            let ball = args.ball.unwrap_or(Ball::Tennis);
            let task = TaskParams::sample(&mut Rng::new(args.seed), ball);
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
            (plan.trajectory, ball)
        }
    };
    let t0 = std::time::Instant::now();
    let outcome = Episode::run_with(panda, &trajectory, ball, &EpisodeOptions::default())?;
    let wall = t0.elapsed().as_secs_f64();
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
    render_episode(&args.out, panda, &outcome)?;
    println!("picture: {}", args.out.display());
    Ok(())
}
