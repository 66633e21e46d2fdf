//! Generates robot expert trajectories (in memory) and reports the acceptance rate per
//! ball and the generation speed.
//!
//! cargo run --release --example expert_generate -- [N] [SEED]
//!
//! The same as `xembody expert-generate`.

use std::process::ExitCode;
use xembody::cli::{expert_generate::ExpertGenerateArgs, main_of};

fn main() -> ExitCode {
    main_of::<ExpertGenerateArgs>("expert_generate")
}
