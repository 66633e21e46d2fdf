//! Imports a human recording folder as toss demonstrations in a human MCAP dataset.
//!
//! cargo run --release --example import_human -- --recording recording --out data/imported_human.mcap
//! cargo run --release --example import_human -- --example 3 --recording /tmp/rec   # a synthetic recording first
//!
//! The same as `xembody import-human` (see `--help`).

use std::process::ExitCode;
use xembody::cli::{import_human::ImportHumanArgs, main_of};

fn main() -> ExitCode {
    main_of::<ImportHumanArgs>("import_human")
}
