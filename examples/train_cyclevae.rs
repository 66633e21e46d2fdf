//! Trains a CycleVAE on unpaired human and robot MCAP datasets and writes the checkpoint
//! and loss curves.
//!
//! cargo run --release --example train_cyclevae -- --human data/human.mcap \
//!     --robot data/robot.mcap --out runs/cyclevae [--steps 2000] [--device cpu]
//!
//! The same as `xembody train-cyclevae` (see `--help`).

use std::process::ExitCode;
use xembody::cli::{main_of, train_cyclevae::TrainCycleVaeArgs};

fn main() -> ExitCode {
    main_of::<TrainCycleVaeArgs>("train_cyclevae")
}
