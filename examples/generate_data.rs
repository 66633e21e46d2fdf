//! Writes the experiment's datasets as MCAP: unpaired human demonstrations and robot
//! expert trajectories, and a paired evaluation set.
//!
//! cargo run --release --example generate_data -- [--out data] [--paper] [--seed 0]
//!
//! The same as `xembody generate-data` (see `--help`).

use std::process::ExitCode;
use xembody::cli::{generate_data::GenerateDataArgs, main_of};

fn main() -> ExitCode {
    main_of::<GenerateDataArgs>("generate_data")
}
