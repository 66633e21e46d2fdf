//! `xembody synthesize`: human demonstrations mapped to robot trajectories by a trained
//! CycleVAE, written as a robot MCAP dataset and optionally executed in the simulator.

use super::{DeviceArg, Run};
use crate::data::dataset::{Dataset, ItemInfo};
use crate::data::mcap::write_dataset;
use crate::error::Result;
use crate::model::CycleVae;
use crate::sim::{Ball, Episode, EpisodeOptions};
use clap::Parser;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `synthesize`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Maps human demonstrations to robot trajectories with a trained CycleVAE, writes them as a robot MCAP dataset, and optionally executes each in the simulator"
)]
pub struct SynthesizeArgs {
    /// CycleVAE checkpoint (file, or its training folder).
    #[arg(
        long,
        default_value = "runs/latest/cyclevae/full/checkpoint.safetensors"
    )]
    pub checkpoint: PathBuf,
    /// Human demonstrations MCAP.
    #[arg(long, default_value = "runs/latest/data/paired_human.mcap")]
    pub human: PathBuf,
    /// Robot MCAP to write.
    #[arg(long, default_value = "robot_generated.mcap")]
    pub out: PathBuf,
    /// Execute every generated trajectory and print the outcome.
    #[arg(long)]
    pub simulate: bool,
    /// Project every generated trajectory onto the Panda's limits with its timing kept
    /// (`sim::limit_projection`, as the pipeline's "+ projection" rows) before writing it.
    #[arg(long)]
    pub project: bool,
    /// Where the model generates.
    #[command(flatten)]
    pub device: DeviceArg,
}

impl Run for SynthesizeArgs {
    fn run(self) -> Result<()> {
        crate::fsutil::refuse_overwrite(&self.out, &[&self.human, &self.checkpoint])?;
        let device = self.device.device()?;
        let model = CycleVae::load(&self.checkpoint, &device)?;
        let human = crate::data::mcap::read_dataset_of(
            &self.human,
            crate::data::Embodiment::Human,
            "--human",
        )?;
        let t = Instant::now();
        let mut robots = model.human_to_robot(human.trajectories())?;
        let secs = t.elapsed().as_secs_f64();
        println!(
            "mapped {} demonstrations in {:.3} s ({:.2} ms per trajectory, {})",
            robots.len(),
            secs,
            1e3 * secs / robots.len() as f64,
            device.describe()
        );
        if self.project {
            let t = Instant::now();
            let options = crate::sim::limit_projection::ProjectionOptions::default();
            for (traj, meta) in robots.iter_mut().zip(human.info()) {
                let ball = meta.ball.unwrap_or(Ball::Tennis);
                *traj = crate::sim::limit_projection::project(traj, ball, &options)?.trajectory;
            }
            println!(
                "projected onto the limits in {:.2} s",
                t.elapsed().as_secs_f64()
            );
        }
        // The generated trajectories keep the demonstrations' metadata (task, ball), not
        // their success: that is only known after execution.
        let info = human
            .info()
            .iter()
            .map(|i| ItemInfo {
                success: false,
                ..i.clone()
            })
            .collect();
        write_dataset(&self.out, &Dataset::new(robots.clone(), info)?)?;
        println!("wrote {}", self.out.display());
        if self.simulate {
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
}
