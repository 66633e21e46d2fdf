//! `xembody diagnose`: a trained CycleVAE on the paired tasks of a data folder. Executes
//! the expert robot trajectories, the robot VAE's own reconstruction of them, and
//! human->robot of the paired human demonstrations in the simulator, and prints success
//! counts and failure reasons, open loop and with the platform's adaptive catch
//! ([`Execution::AdaptiveCatch`]), and joint RMSE against the expert for each; then the latent
//! MMD^2 between M_HR(mu_H) and mu_R on training trajectories, for this checkpoint and
//! optionally a second one (for example the unaligned model: "before alignment").
//!
//! With `--behavior`, two more rows come from a behavior transformer checkpoint, made by
//! the pipeline's own methods ([`BehaviorDemosMethod`], [`NoHumanMethod`]): Table II's
//! continued demonstrations and the no-human path, each also projected into the limits.
//!
//! The robot VAE's reconstruction separates the two ways the mapping can fail: a decoder
//! that cannot reproduce a toss sharply enough to succeed, and a mapping that lands in the
//! wrong place of the robot latent space. Each of the two rows is repeated after moving
//! its trajectories into the Panda's limits with their timing kept
//! ([`limit_projection`]), which separates a trajectory that breaks a limit by a little
//! from one that would not toss even inside the limits.

use super::{DeviceArg, Run};
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::eval::metrics::joint_rmse;
use crate::eval::mmd::mmd;
use crate::eval::Execution;
use crate::model::{BehaviorTransformer, CycleVae};
use crate::pipeline::config::DEFAULT_SEED;
use crate::pipeline::methods::{BehaviorDemosMethod, NoHumanMethod, BEHAVIOR_PREFIX};
use crate::pipeline::{Datasets, Method, PairedTasks};
use crate::sim::limit_projection::{self, ProjectionOptions};
use crate::sim::{Ball, Episode, EpisodeOptions};
use crate::tensor::Device;
use clap::Parser;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `diagnose`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Diagnoses a trained CycleVAE on the paired tasks of a data folder: the expert, the robot VAE's reconstruction and human->robot executed in the simulator, then the latent MMD^2"
)]
pub struct DiagnoseArgs {
    /// CycleVAE checkpoint (file, or its training folder).
    #[arg(
        long,
        default_value = "runs/latest/cyclevae/full/checkpoint.safetensors"
    )]
    pub checkpoint: PathBuf,
    /// Folder with human.mcap, robot.mcap, paired_human.mcap, paired_robot.mcap.
    #[arg(long, default_value = "runs/latest/data")]
    pub data: PathBuf,
    /// Paired tasks to execute, from the first.
    #[arg(long, default_value_t = 100)]
    pub count: usize,
    /// Training trajectories per embodiment for the MMD, 0 to skip.
    #[arg(long, default_value_t = 400)]
    pub mmd_count: usize,
    /// A second CycleVAE checkpoint whose MMD is printed beside.
    #[arg(long)]
    pub before: Option<PathBuf>,
    /// Behavior transformer checkpoint: adds its Table II and no-human rows.
    #[arg(long)]
    pub behavior: Option<PathBuf>,
    /// Seed of the behavior rows (the pipeline's default seed unless given).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Where the models run.
    #[command(flatten)]
    pub device: DeviceArg,
}

impl Run for DiagnoseArgs {
    fn run(self) -> Result<()> {
        use crate::limits::{positive_at_most, MAX_GENERATED};
        positive_at_most("--count", self.count, MAX_GENERATED, "MAX_GENERATED")?;
        positive_at_most(
            "--mmd-count",
            self.mmd_count,
            MAX_GENERATED,
            "MAX_GENERATED",
        )?;
        let device = self.device.device()?;
        let model = CycleVae::load(&self.checkpoint, &device)?;
        let data = Datasets::read(&self.data)?;
        let tasks = PairedTasks::first(&data.paired_human, &data.paired_robot, self.count)?;
        let n = tasks.len();
        println!(
            "{}: {n} paired tasks from {} ({})",
            self.checkpoint.display(),
            self.data.display(),
            device.describe()
        );
        let t = Instant::now();
        let mapped = model.human_to_robot(&tasks.demos)?;
        let per_traj_ms = 1e3 * t.elapsed().as_secs_f64() / n.max(1) as f64;
        let reconstructed = model.reconstruct(&tasks.experts)?;
        let projected_reconstruction = projected(&reconstructed, &tasks.balls)?;
        let projected_mapped = projected(&mapped, &tasks.balls)?;
        let mut rows: Vec<(String, Vec<Trajectory>)> = vec![
            ("expert".into(), tasks.experts.clone()),
            (
                "robot VAE reconstruction of the expert".into(),
                reconstructed,
            ),
            (
                format!(
                    "the same, projected into the limits ({})",
                    projected_reconstruction.1
                ),
                projected_reconstruction.0,
            ),
            ("human -> robot".into(), mapped),
            (
                format!(
                    "human -> robot, projected into the limits ({})",
                    projected_mapped.1
                ),
                projected_mapped.0,
            ),
        ];
        if let Some(path) = &self.behavior {
            let bt = BehaviorTransformer::load(path, &device)?;
            let dev = device.describe();
            let continued = BehaviorDemosMethod::new(&model, &bt, self.seed, dev.clone());
            let no_human = NoHumanMethod::new(&model, &bt, &data.robot, self.seed, dev);
            let behavior_rows = [
                behavior_row(
                    &continued,
                    &tasks,
                    &format!(
                        "behavior transformer ({BEHAVIOR_PREFIX}-frame prefix, mean) -> human -> robot"
                    ),
                )?,
                behavior_row(
                    &no_human,
                    &tasks,
                    "no human: robot start -> transformer -> robot",
                )?,
            ];
            for (label, trajectories) in behavior_rows {
                let (inside, note) = projected(&trajectories, &tasks.balls)?;
                rows.push((label, trajectories));
                rows.push((
                    format!("the same, projected into the limits ({note})"),
                    inside,
                ));
            }
        }

        println!("\n| robot trajectories | open loop: success | failures | adaptive catch: success | failures | joint RMSE vs expert, rad |");
        println!("|---|---|---|---|---|---|");
        for (label, trajectories) in &rows {
            let open = execute(trajectories, &tasks.balls, Execution::OpenLoop)?;
            let adaptive = execute(trajectories, &tasks.balls, Execution::AdaptiveCatch)?;
            let rmse = mean_rmse(trajectories, &tasks.experts)?;
            println!(
                "| {label} | {}/{n} | {} | {}/{n} | {} | {rmse:.4} |",
                open.successes,
                open.failures_text(),
                adaptive.successes,
                adaptive.failures_text()
            );
        }
        println!("\nhuman_to_robot: {per_traj_ms:.3} ms per trajectory (batch of {n})");
        if self.mmd_count > 0 {
            self.print_mmd(model, &data, &device)?;
        }
        Ok(())
    }
}

impl DiagnoseArgs {
    /// MMD^2 of this checkpoint's latents (and of --before's) on training trajectories.
    fn print_mmd(&self, model: CycleVae, data: &Datasets, device: &Device) -> Result<()> {
        let h = &data.human.trajectories()[..self.mmd_count.min(data.human.len())];
        let r = &data.robot.trajectories()[..self.mmd_count.min(data.robot.len())];
        let mut models = vec![("this checkpoint".to_string(), model)];
        if let Some(before) = &self.before {
            let m = CycleVae::load(before, device)?;
            models.push((before.display().to_string(), m));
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
        Ok(())
    }
}

/// One behavior row: the method's trajectories for every task, labelled with its
/// generation time per trajectory.
fn behavior_row(
    method: &dyn Method,
    tasks: &PairedTasks,
    label: &str,
) -> Result<(String, Vec<Trajectory>)> {
    let trials = method.generate(tasks)?;
    let ms = 1e3 * trials.iter().map(|t| t.gen_seconds).sum::<f64>() / trials.len().max(1) as f64;
    let trajectories = trials
        .into_iter()
        .map(|t| t.trajectory.map_err(|e| Error::invalid(label, e.reason)))
        .collect::<Result<_>>()?;
    Ok((format!("{label}, {ms:.1} ms each"), trajectories))
}

/// Every trajectory moved into the limits with its timing kept ([`limit_projection`]), with
/// a note on how far they moved and how many the projection could not make feasible.
fn projected(trajectories: &[Trajectory], balls: &[Ball]) -> Result<(Vec<Trajectory>, String)> {
    let options = ProjectionOptions::default();
    let projections = trajectories
        .par_iter()
        .zip(balls)
        .map(|(t, &ball)| limit_projection::project(t, ball, &options))
        .collect::<Result<Vec<_>>>()?;
    let mut change: Vec<f64> = projections.iter().map(|p| p.change_rms).collect();
    change.sort_by(f64::total_cmp);
    let infeasible = projections.iter().filter(|p| !p.report.ok()).count();
    let note = format!(
        "median joint change {:.4} rad RMS, {infeasible} still outside",
        change.get(change.len() / 2).copied().unwrap_or(0.0)
    );
    Ok((
        projections.into_iter().map(|p| p.trajectory).collect(),
        note,
    ))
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

/// Runs every trajectory in the simulator with its task's ball under `execution` (in
/// parallel; trial i's camera noise, with the adaptive catch, is the pipeline's).
fn execute(trajectories: &[Trajectory], balls: &[Ball], execution: Execution) -> Result<Executed> {
    let base = EpisodeOptions::default();
    let outcomes = trajectories
        .par_iter()
        .zip(balls)
        .enumerate()
        .map(|(i, (t, &ball))| Episode::run(t, ball, &execution.episode_options(&base, ball, i)?))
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
