//! `xembody export-lerobot`: a robot MCAP dataset (generated, expert or synthesized)
//! written as a LeRobot v3.0 dataset folder (see `data::lerobot`).

use super::Run;
use crate::data::lerobot::export_lerobot;
use crate::data::mcap::read_dataset;
use crate::error::Result;
use clap::Parser;
use std::path::PathBuf;

/// Arguments of `export-lerobot`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Writes a robot MCAP dataset as a LeRobot v3.0 dataset (Parquet, no video): state = 7 joints + 2 synergies, action = the next frame's"
)]
pub struct ExportLeRobotArgs {
    /// The robot dataset (an MCAP written by generate-data, synthesize, generate-demos
    /// --to-robot, ...).
    #[arg(long)]
    pub mcap: PathBuf,
    /// The dataset folder to create (must not exist, or be empty).
    #[arg(long)]
    pub out: PathBuf,
}

impl Run for ExportLeRobotArgs {
    fn run(self) -> Result<()> {
        crate::fsutil::refuse_overwrite(&self.out, &[&self.mcap])?;
        let dataset = read_dataset(&self.mcap)?;
        let summary = export_lerobot(&dataset, &self.out)?;
        println!(
            "{}: {} episodes, {} frames at {} fps, {} tasks",
            self.out.display(),
            summary.episodes,
            summary.frames,
            summary.fps,
            summary.tasks.len()
        );
        for f in &summary.files {
            println!("  {}", f.display());
        }
        Ok(())
    }
}
