//! The `xembody` command line: one subcommand per job (`xembody --help`), built with clap.
//! The examples of the same names are thin wrappers around the same argument structs
//! ([`main_of`]), so a flag and its default are stated once, here.

pub mod completions;
pub mod device;
pub mod diagnose;
pub mod expert_generate;
pub mod export_lerobot;
pub mod generate_data;
pub mod generate_demos;
mod headless_vulkan;
pub mod import_human;
pub mod pipeline;
pub mod simulate;
pub mod synthesize;
pub mod train_behavior;
pub mod train_cyclevae;

pub use device::DeviceArg;

use crate::error::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// A command of the `xembody` binary.
pub trait Run {
    /// Runs the command with its parsed arguments.
    fn run(self) -> Result<()>;
}

/// Cross-embodiment motion transfer: data, models, the simulator and the main job.
#[derive(Debug, Parser)]
#[command(name = "xembody", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands of `xembody`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The main job: data, every model, every method in the simulator, report.md,
    /// results.csv and pictures in one run folder.
    Pipeline(pipeline::PipelineArgs),
    /// Writes the datasets as MCAP: unpaired human and robot sets and a paired set.
    GenerateData(generate_data::GenerateDataArgs),
    /// Trains a CycleVAE on unpaired human and robot MCAP datasets.
    TrainCyclevae(train_cyclevae::TrainCycleVaeArgs),
    /// Trains the human behavior transformer on a human MCAP dataset.
    TrainBehavior(train_behavior::TrainBehaviorArgs),
    /// Maps human demonstrations to robot trajectories with a trained CycleVAE.
    Synthesize(synthesize::SynthesizeArgs),
    /// Generates human demonstrations with a behavior transformer (or robot ones without
    /// a human, with --to-robot).
    GenerateDemos(generate_demos::GenerateDemosArgs),
    /// Imports a human recording (MediaPipe or 3D keypoints, depth, ball detections) as
    /// toss demonstrations in a human MCAP dataset.
    ImportHuman(import_human::ImportHumanArgs),
    /// Replays a robot trajectory in the simulated Panda and pictures the episode.
    Simulate(simulate::SimulateArgs),
    /// Executes a trained CycleVAE's paired tasks several ways and prints what fails.
    Diagnose(diagnose::DiagnoseArgs),
    /// The scripted robot expert's acceptance rate and speed.
    ExpertGenerate(expert_generate::ExpertGenerateArgs),
    /// Writes a robot MCAP dataset as a LeRobot v3.0 dataset (Parquet, no video).
    ExportLerobot(export_lerobot::ExportLeRobotArgs),
    /// Prints a shell completion script for xembody.
    Completions(completions::CompletionsArgs),
}

impl Run for Command {
    fn run(self) -> Result<()> {
        match self {
            Command::Pipeline(a) => a.run(),
            Command::GenerateData(a) => a.run(),
            Command::TrainCyclevae(a) => a.run(),
            Command::TrainBehavior(a) => a.run(),
            Command::Synthesize(a) => a.run(),
            Command::GenerateDemos(a) => a.run(),
            Command::Simulate(a) => a.run(),
            Command::ImportHuman(a) => a.run(),
            Command::Diagnose(a) => a.run(),
            Command::ExpertGenerate(a) => a.run(),
            Command::ExportLerobot(a) => a.run(),
            Command::Completions(a) => a.run(),
        }
    }
}

/// The `xembody` binary: parses the process arguments and runs the subcommand.
pub fn main() -> ExitCode {
    headless_vulkan::quiet_device_select_without_display();
    let cli = Cli::parse();
    finish("xembody", cli.command.run())
}

/// An example's `main`: parses the process arguments as the command `A` (its usage named
/// `name`) and runs it.
pub fn main_of<A: Parser + Run>(name: &'static str) -> ExitCode {
    headless_vulkan::quiet_device_select_without_display();
    let matches = A::command().name(name).bin_name(name).get_matches();
    let args = A::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    finish(name, args.run())
}

/// The exit status of a program named `name` that ended in `result`: an error is printed
/// as one readable line (what, where, why; every variant's message already includes its
/// cause), and with `RUST_BACKTRACE` set, also in its full debug form.
pub fn finish(name: &str, result: Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name} failed: {e}");
            if std::env::var_os("RUST_BACKTRACE").is_some_and(|v| v != "0") {
                eprintln!("detail: {e:?}");
            }
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn no_command_writes_over_its_own_input() {
        let dir = std::env::temp_dir().join(format!("xembody-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("human.mcap");
        let same = format!("{}/./human.mcap", dir.display());
        let checkpoint = dir.join("checkpoint.safetensors");
        let folder = dir.to_str().unwrap();
        let runs = [
            vec![
                "xembody",
                "synthesize",
                "--human",
                data.to_str().unwrap(),
                "--out",
                &same,
            ],
            // The run folder's checkpoint is the dataset.
            vec![
                "xembody",
                "train-behavior",
                "--human",
                checkpoint.to_str().unwrap(),
                "--out",
                folder,
            ],
        ];
        for args in runs {
            let cli = Cli::try_parse_from(args.clone()).unwrap();
            let err = cli.command.run().unwrap_err().to_string();
            assert!(err.contains("also an input"), "{args:?}: {err}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn meaningless_values_are_refused() {
        for cmd in ["train-cyclevae", "train-behavior"] {
            let cli = Cli::try_parse_from(["xembody", cmd, "--steps", "0"]).unwrap();
            let err = cli.command.run().unwrap_err().to_string();
            assert!(
                err.contains("--steps") && err.contains("untrained"),
                "{cmd}: {err}"
            );
        }
        for (name, config) in [
            (
                "kl_weight",
                crate::model::CycleVaeConfig {
                    kl_weight: -5.0,
                    ..Default::default()
                },
            ),
            (
                "lambda_align",
                crate::model::CycleVaeConfig {
                    lambda_align: f32::NAN,
                    ..Default::default()
                },
            ),
        ] {
            let err = config.validate().unwrap_err().to_string();
            assert!(err.contains(name), "{err}");
        }
    }

    #[test]
    fn subcommands_parse_with_their_defaults() {
        // --device cpu: the defaults under test do not depend on the machine's adapters
        // (without it the device comes from XEMBODY_DEVICE, which may name a GPU).
        let cli = Cli::try_parse_from([
            "xembody", "pipeline", "--tiny", "--out", "/tmp/x", "--device", "cpu",
        ])
        .unwrap();
        let Command::Pipeline(p) = cli.command else {
            panic!("not the pipeline: {cli:?}");
        };
        let cfg = p.config().unwrap();
        assert_eq!(cfg.scale, crate::pipeline::Scale::Tiny);
        assert_eq!(cfg.out, std::path::PathBuf::from("/tmp/x"));
        assert_eq!(cfg.seed, crate::pipeline::config::DEFAULT_SEED);
        assert!(Cli::try_parse_from(["xembody", "pipeline", "--tiny", "--paper"]).is_err());
        assert!(Cli::try_parse_from(["xembody", "pipeline", "--step", "3"]).is_err());
        let cli = Cli::try_parse_from(["xembody", "simulate", "--ball", "light"]).unwrap();
        let Command::Simulate(s) = cli.command else {
            panic!("not simulate: {cli:?}");
        };
        assert_eq!((s.seed, s.episode), (1, 0));
        assert_eq!(s.ball, Some(simulate::BallArg::Light));
    }
}
