//! The main job: generate data, train the CycleVAE (and its ablations), run every method
//! on the paired tasks in the simulator, and write report.md, results.csv and pictures.
//!
//! cargo run --release --example pipeline [-- --out runs/latest] [--paper | --tiny] [--fresh]
//!
//! The same as `xembody pipeline` (see `--help`). Uses `--device`, else `XEMBODY_DEVICE`,
//! so a GPU is used when present.

use std::process::ExitCode;
use xembody::cli::{main_of, pipeline::PipelineArgs};

fn main() -> ExitCode {
    main_of::<PipelineArgs>("pipeline")
}
