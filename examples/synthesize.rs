//! Maps human demonstrations to robot trajectories with a trained CycleVAE, writes them as
//! a robot MCAP dataset, and optionally executes each in the simulator.
//!
//! cargo run --release --example synthesize -- --checkpoint runs/latest/cyclevae/full/checkpoint.safetensors \
//!     --human runs/latest/data/paired_human.mcap --out robot_generated.mcap [--simulate]
//!
//! The same as `xembody synthesize` (see `--help`).

use std::process::ExitCode;
use xembody::cli::{main_of, synthesize::SynthesizeArgs};

fn main() -> ExitCode {
    main_of::<SynthesizeArgs>("synthesize")
}
