//! Trains the human behavior transformer (next-frame Gaussian) on a human MCAP dataset and
//! writes the checkpoint and loss curves.
//!
//! cargo run --release --example train_behavior -- --human data/human.mcap \
//!     --out runs/behavior [--steps 2000] [--device cpu]
//! cargo run --release --example train_behavior -- --synthetic 2000 --steps 300
//!
//! The same as `xembody train-behavior` (see `--help`).

use std::process::ExitCode;
use xembody::cli::{main_of, train_behavior::TrainBehaviorArgs};

fn main() -> ExitCode {
    main_of::<TrainBehaviorArgs>("train_behavior")
}
