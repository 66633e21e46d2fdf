//! Diagnoses a trained CycleVAE on the paired tasks of a data folder: the expert, the
//! robot VAE's own reconstruction and human->robot executed in the simulator (success,
//! failure reasons, joint RMSE), then the latent MMD^2; `--behavior` adds the behavior
//! transformer's Table II and no-human rows.
//!
//! cargo run --release --example diagnose -- --checkpoint runs/latest/cyclevae/full/checkpoint.safetensors \
//!     --data runs/latest/data [--count 100] [--before runs/latest/cyclevae/unaligned/checkpoint.safetensors] \
//!     [--behavior runs/latest/behavior/checkpoint.safetensors]
//!
//! The same as `xembody diagnose` (see `--help`).

use std::process::ExitCode;
use xembody::cli::{diagnose::DiagnoseArgs, main_of};

fn main() -> ExitCode {
    main_of::<DiagnoseArgs>("diagnose")
}
