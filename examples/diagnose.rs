//! Diagnoses a trained CycleVAE on the paired tasks of a data folder: executes the expert
//! robot trajectories, the robot VAE's own reconstruction of them, and human->robot of
//! the paired human demonstrations in the simulator, and prints success counts, failure
//! reasons and joint RMSE against the expert for each; then the latent MMD^2 between
//! M_HR(mu_H) and mu_R on training trajectories, for this checkpoint and optionally for a
//! second one (for example the unaligned lambda1 = lambda2 = 0 model: "before alignment").
//!
//! With `--behavior`, two more rows come from a behavior transformer checkpoint: each
//! paired demonstration's first frames continued by the transformer (its mean) and mapped
//! human->robot (the paper's Table II), and the no-human path from each task's initial
//! robot state (given to the CycleVAE as a robot-dataset toss from that state, see
//! `xembody::model::robot_context`; robot->human, transformer, human->robot).
//!
//! The robot VAE's reconstruction separates the two ways the mapping can fail: a decoder
//! that cannot reproduce a toss sharply enough to succeed, and a mapping that lands in the
//! wrong place of the robot latent space.
//!
//! cargo run --release --example diagnose -- --checkpoint runs/latest/cyclevae/full/checkpoint.safetensors \
//!     --data runs/latest/data [--count 100] [--before runs/latest/cyclevae/unaligned/checkpoint.safetensors] \
//!     [--behavior runs/latest/behavior/checkpoint.safetensors]

use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;
use xembody::checkpoint::Checkpoint;
use xembody::cli::Args;
use xembody::data::mcap::read_dataset;
use xembody::data::{Dataset, Trajectory};
use xembody::eval::metrics::joint_rmse;
use xembody::eval::mmd::mmd;
use xembody::model::{
    robot_contexts, synthesize_batch, BehaviorTransformer, CycleVae, Sampling, SynthesisOptions,
    DEFAULT_CONTEXT_POOL,
};
use xembody::pipeline::methods::BEHAVIOR_PREFIX;
use xembody::sim::{Ball, Episode, EpisodeOptions};
use xembody::{Device, Error, Result};

const FLAGS: &[(&str, &str)] = &[
    (
        "checkpoint",
        "CycleVAE checkpoint (default runs/latest/cyclevae/full/checkpoint.safetensors)",
    ),
    (
        "data",
        "folder with human.mcap, robot.mcap, paired_human.mcap, paired_robot.mcap (default runs/latest/data)",
    ),
    ("count", "paired tasks to execute, from the first (default 100)"),
    (
        "mmd-count",
        "training trajectories per embodiment for the MMD, 0 to skip (default 400)",
    ),
    (
        "before",
        "a second checkpoint whose MMD is printed beside (default: none)",
    ),
    (
        "behavior",
        "behavior transformer checkpoint: adds its Table II and no-human rows (default: none)",
    ),
    (
        "device",
        "cpu | gpu | gpu-soft | auto (default: XEMBODY_DEVICE, else auto)",
    ),
];

fn main() {
    if let Err(e) = run() {
        eprintln!("diagnose failed: {e}");
        std::process::exit(1);
    }
}

fn load(path: &Path, device: &Device) -> Result<CycleVae> {
    CycleVae::from_checkpoint(&Checkpoint::load(path)?, device)
}

fn run() -> Result<()> {
    let args = Args::from_env(FLAGS)?;
    if args.help_requested() {
        return Ok(());
    }
    let device = args.device()?;
    let ck_path = args.path(
        "checkpoint",
        "runs/latest/cyclevae/full/checkpoint.safetensors",
    )?;
    let model = load(&ck_path, &device)?;
    let data = args.path("data", "runs/latest/data")?;
    let count: usize = args.get("count", 100)?;
    let paired_human = read_dataset(&data.join("paired_human.mcap"))?;
    let paired_robot = read_dataset(&data.join("paired_robot.mcap"))?;
    if paired_human.len() != paired_robot.len() {
        return Err(Error::invalid(
            data.display().to_string(),
            format!(
                "paired_human.mcap has {} demonstrations but paired_robot.mcap {} trajectories",
                paired_human.len(),
                paired_robot.len()
            ),
        ));
    }
    let n = count.min(paired_robot.len());
    let experts = &paired_robot.trajectories()[..n];
    let humans = &paired_human.trajectories()[..n];
    let balls: Vec<Ball> = paired_robot.info()[..n]
        .iter()
        .map(|i| i.ball.unwrap_or(Ball::Tennis))
        .collect();
    println!(
        "{}: {n} paired tasks from {} ({})",
        ck_path.display(),
        data.display(),
        device.describe()
    );

    let t = Instant::now();
    let mapped = model.human_to_robot(humans)?;
    let per_traj_ms = 1e3 * t.elapsed().as_secs_f64() / n.max(1) as f64;
    let reconstructed = model.reconstruct(experts)?;
    let mut rows: Vec<(String, Vec<Trajectory>)> = vec![
        ("expert".into(), experts.to_vec()),
        (
            "robot VAE reconstruction of the expert".into(),
            reconstructed,
        ),
        ("human -> robot".into(), mapped),
    ];
    if let Some(path) = args.opt::<String>("behavior")? {
        let bt =
            BehaviorTransformer::from_checkpoint(&Checkpoint::load(Path::new(&path))?, &device)?;
        let robot_data = read_dataset(&data.join("robot.mcap"))?;
        rows.extend(behavior_rows(&model, &bt, humans, experts, &robot_data)?);
    }

    println!("\n| robot trajectories | success | failures | joint RMSE vs expert, rad |");
    println!("|---|---|---|---|");
    for (label, trajectories) in &rows {
        let row = execute(trajectories, &balls)?;
        let rmse = mean_rmse(trajectories, experts)?;
        println!(
            "| {label} | {}/{n} | {} | {rmse:.4} |",
            row.successes,
            row.failures_text()
        );
    }
    println!("\nhuman_to_robot: {per_traj_ms:.3} ms per trajectory (batch of {n})");

    let mmd_count: usize = args.get("mmd-count", 400)?;
    if mmd_count > 0 {
        let human = read_dataset(&data.join("human.mcap"))?;
        let robot = read_dataset(&data.join("robot.mcap"))?;
        let h = &human.trajectories()[..mmd_count.min(human.len())];
        let r = &robot.trajectories()[..mmd_count.min(robot.len())];
        let mut models = vec![("this checkpoint".to_string(), model)];
        if let Some(before) = args.opt::<String>("before")? {
            let m = load(Path::new(&before), &device)?;
            models.push((before, m));
        }
        println!(
            "\nMMD^2 between M_HR(mu_H) and mu_R ({} human, {} robot training trajectories, Gaussian kernel, median-heuristic bandwidth):",
            h.len(),
            r.len()
        );
        for (label, m) in &models {
            let result = mmd(&m.human_latents(h, true)?, &m.robot_latents(r)?, None)?;
            println!(
                "  {label}: {:.4} (bandwidth {:.2})",
                result.mmd2, result.bandwidth
            );
        }
    }
    Ok(())
}

/// The behavior transformer's two rows: the paired demos' first [`BEHAVIOR_PREFIX`] frames
/// continued (mean) then mapped human->robot; and the no-human path from each expert's
/// first frame. Labels carry the generation time per trajectory.
fn behavior_rows(
    model: &CycleVae,
    bt: &BehaviorTransformer,
    humans: &[Trajectory],
    experts: &[Trajectory],
    robot_data: &Dataset,
) -> Result<Vec<(String, Vec<Trajectory>)>> {
    let n = experts.len().max(1) as f64;
    let t = Instant::now();
    let prefixes = humans
        .iter()
        .map(|d| d.first_frames(BEHAVIOR_PREFIX))
        .collect::<Result<Vec<_>>>()?;
    let demos = bt.generate(
        &prefixes,
        xembody::data::STEPS - BEHAVIOR_PREFIX,
        Sampling::Mean,
        0,
    )?;
    let continued = model.human_to_robot(&demos)?;
    let continued_ms = 1e3 * t.elapsed().as_secs_f64() / n;
    let t = Instant::now();
    let first_frames = experts
        .iter()
        .map(|e| e.first_frames(1))
        .collect::<Result<Vec<_>>>()?;
    let starts = robot_contexts(&first_frames, robot_data, DEFAULT_CONTEXT_POOL, 0)?;
    let options = SynthesisOptions {
        sampling: Sampling::Mean,
        ..SynthesisOptions::default()
    };
    let no_human: Vec<Trajectory> = synthesize_batch(model, bt, &starts, &options, 0)?
        .into_iter()
        .map(|s| s.robot)
        .collect();
    let no_human_ms = 1e3 * t.elapsed().as_secs_f64() / n;
    Ok(vec![
        (
            format!("behavior transformer ({BEHAVIOR_PREFIX}-frame prefix, mean) -> human -> robot, {continued_ms:.1} ms each"),
            continued,
        ),
        (
            format!("no human: robot start -> transformer -> robot, {no_human_ms:.1} ms each"),
            no_human,
        ),
    ])
}

/// Successes and failure reasons of one set of executed trajectories.
struct Executed {
    successes: usize,
    failures: BTreeMap<&'static str, usize>,
}

impl Executed {
    fn failures_text(&self) -> String {
        if self.failures.is_empty() {
            return "none".to_string();
        }
        self.failures
            .iter()
            .map(|(reason, k)| format!("{reason} {k}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Runs every trajectory in the simulator with its task's ball (in parallel).
fn execute(trajectories: &[Trajectory], balls: &[Ball]) -> Result<Executed> {
    let options = EpisodeOptions::default();
    let outcomes = trajectories
        .par_iter()
        .zip(balls)
        .map(|(t, &ball)| Episode::run(t, ball, &options))
        .collect::<Result<Vec<_>>>()?;
    let mut executed = Executed {
        successes: 0,
        failures: BTreeMap::new(),
    };
    for outcome in outcomes {
        match outcome.failure {
            None if outcome.success => executed.successes += 1,
            None => *executed.failures.entry("unclassified").or_default() += 1,
            Some(f) => *executed.failures.entry(f.name()).or_default() += 1,
        }
    }
    Ok(executed)
}

/// Mean over tasks of the joint RMSE between each trajectory and its expert.
fn mean_rmse(trajectories: &[Trajectory], experts: &[Trajectory]) -> Result<f64> {
    let mut sum = 0.0;
    for (t, e) in trajectories.iter().zip(experts) {
        sum += joint_rmse(t, e)?;
    }
    Ok(sum / experts.len().max(1) as f64)
}
