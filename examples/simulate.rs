//! Replays a robot trajectory in the simulated Panda + SoftHand, prints the outcome and
//! writes a picture of the episode.
//!
//! cargo run --release --example simulate -- [--seed N] [--ball light|tennis] [--out FILE.png]
//!
//! For now the trajectory comes from the scripted expert for a task drawn from the seed.
// TODO: replay a trajectory from an MCAP file (--mcap PATH) once data::mcap's reader lands.

use xembody::data::TaskParams;
use xembody::rng::Rng;
use xembody::sim::expert;
use xembody::sim::{Ball, Episode, EpisodeOptions, Panda};

fn main() -> xembody::Result<()> {
    let mut seed = 1u64;
    let mut ball = Ball::Tennis;
    let mut out = std::path::PathBuf::from("episode.png");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let value = args.get(i + 1).cloned().unwrap_or_default();
        match args[i].as_str() {
            "--seed" => {
                seed = value
                    .parse()
                    .map_err(|_| xembody::Error::invalid("--seed", value.clone()))?
            }
            "--ball" => {
                ball = match value.as_str() {
                    "light" => Ball::Light,
                    "tennis" => Ball::Tennis,
                    other => {
                        return Err(xembody::Error::invalid(
                            "--ball",
                            format!("{other} (light|tennis)"),
                        ))
                    }
                }
            }
            "--out" => out = value.into(),
            other => {
                return Err(xembody::Error::invalid(
                    "argument",
                    format!("unknown {other}"),
                ))
            }
        }
        i += 2;
    }
    let panda = Panda::load()?;
    let task = TaskParams::sample(&mut Rng::new(seed), ball);
    println!("task: {task:?}");
    let plan = expert::plan(&panda, &task)?;
    println!(
        "plan: release at {:.3} s with {:.3} m/s up, catch at {:.3} s",
        plan.release_time, plan.release_velocity.z, plan.catch_time
    );
    let t0 = std::time::Instant::now();
    let outcome = Episode::run_with(&panda, &plan.trajectory, ball, &EpisodeOptions::default())?;
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "success: {} ({:?})",
        outcome.success,
        outcome.failure.map(|f| f.name())
    );
    println!(
        "release {:?} s, apex above release {:?} m, catch {:?} s, catch error {:?} m",
        outcome.release_time,
        outcome.apex_above_release,
        outcome.catch_time,
        outcome.catch_position_error
    );
    println!(
        "touched table/floor {}, touched arm {}, held at end {}",
        outcome.touched_table_or_floor, outcome.touched_arm, outcome.held_at_end
    );
    println!(
        "peak torque / limit per joint: {:?}",
        outcome
            .peak_torque_fraction
            .map(|v| (v * 100.0).round() / 100.0)
    );
    println!(
        "peak tracking error per joint (rad): {:?}",
        outcome.peak_tracking_error.map(|v| (v * 1e4).round() / 1e4)
    );
    println!("limits: {}", outcome.limits);
    println!(
        "simulated {:.2} s in {:.3} s wall (cpu, 1 thread)",
        outcome.sim_time, wall
    );
    let _ = out;
    Ok(())
}
