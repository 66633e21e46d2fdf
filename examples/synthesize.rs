//! Maps human demonstrations to robot trajectories with a trained CycleVAE, writes them as
//! a robot MCAP dataset, and optionally executes each in the simulator.
//!
//! cargo run --release --example synthesize -- --checkpoint runs/latest/cyclevae/full/checkpoint.safetensors \
//!     --human runs/latest/data/paired_human.mcap --out robot_generated.mcap [--simulate]

use std::time::Instant;
use xembody::checkpoint::Checkpoint;
use xembody::cli::Args;
use xembody::data::dataset::Dataset;
use xembody::data::mcap::{read_dataset, write_dataset};
use xembody::model::CycleVae;
use xembody::sim::{Ball, Episode, EpisodeOptions};
use xembody::Result;

const FLAGS: &[(&str, &str)] = &[
    (
        "checkpoint",
        "CycleVAE checkpoint (default runs/latest/cyclevae/full/checkpoint.safetensors)",
    ),
    (
        "human",
        "human demonstrations MCAP (default runs/latest/data/paired_human.mcap)",
    ),
    ("out", "robot MCAP to write (default robot_generated.mcap)"),
    (
        "simulate",
        "execute every generated trajectory and print the outcome",
    ),
    (
        "device",
        "cpu | gpu | gpu-soft | auto (default: XEMBODY_DEVICE, else auto)",
    ),
];

fn main() {
    if let Err(e) = run() {
        eprintln!("synthesize failed: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::from_env(FLAGS)?;
    if args.help_requested() {
        return Ok(());
    }
    let device = args.device()?;
    let ck = Checkpoint::load(&args.path(
        "checkpoint",
        "runs/latest/cyclevae/full/checkpoint.safetensors",
    )?)?;
    let model = CycleVae::from_checkpoint(&ck, &device)?;
    let human = read_dataset(&args.path("human", "runs/latest/data/paired_human.mcap")?)?;
    let t = Instant::now();
    let robots = model.human_to_robot(human.trajectories())?;
    let secs = t.elapsed().as_secs_f64();
    println!(
        "mapped {} demonstrations in {:.3} s ({:.2} ms per trajectory, {})",
        robots.len(),
        secs,
        1e3 * secs / robots.len() as f64,
        device.describe()
    );
    // The generated trajectories keep the demonstrations' metadata (task, ball), not
    // their success: that is only known after execution.
    let info = human
        .info()
        .iter()
        .map(|i| xembody::data::dataset::ItemInfo {
            success: false,
            ..i.clone()
        })
        .collect();
    let out = args.path("out", "robot_generated.mcap")?;
    write_dataset(&out, &Dataset::new(robots.clone(), info)?)?;
    println!("wrote {}", out.display());
    if args.flag("simulate") {
        let mut successes = 0;
        for (i, (traj, meta)) in robots.iter().zip(human.info()).enumerate() {
            let ball = meta.ball.unwrap_or(Ball::Tennis);
            let outcome = Episode::run(traj, ball, &EpisodeOptions::default())?;
            successes += outcome.success as usize;
            println!(
                "trial {i} ({} ball): {}",
                ball.name(),
                if outcome.success {
                    "success".to_string()
                } else {
                    format!("failed: {:?}", outcome.failure)
                }
            );
        }
        println!(
            "success ratio {:.1} % ({successes}/{})",
            100.0 * successes as f64 / robots.len() as f64,
            robots.len()
        );
    }
    Ok(())
}
