//! Generates human demonstrations with a trained behavior transformer and writes them as
//! an MCAP dataset; with `--to-robot`, runs the no-expert path (CycleVAE robot->human
//! prefix, transformer continuation, human->robot) and writes robot trajectories instead.
//!
//! cargo run --release --example generate_demos -- --checkpoint runs/behavior/checkpoint.safetensors \
//!     --out data/generated_human.mcap [--count 1000] [--prefixes data/human.mcap]
//! cargo run --release --example generate_demos -- --checkpoint runs/behavior/checkpoint.safetensors \
//!     --to-robot --cyclevae runs/cyclevae/checkpoint.safetensors --robot data/robot.mcap \
//!     --out data/generated_robot.mcap
//!
//! The same as `xembody generate-demos` (see `--help`).

use std::process::ExitCode;
use xembody::cli::{generate_demos::GenerateDemosArgs, main_of};

fn main() -> ExitCode {
    main_of::<GenerateDemosArgs>("generate_demos")
}
