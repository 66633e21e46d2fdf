//! Replays a robot trajectory in the simulated Panda + SoftHand, prints the outcome and
//! writes a picture of the episode.
//!
//! cargo run --release --example simulate -- [--seed N] [--ball light|tennis]
//!     [--mcap FILE.mcap [--episode K]] [--out FILE.png]
//!
//! Without --mcap the trajectory is the scripted expert's for a task drawn from the seed;
//! with --mcap it is episode K (default 0) of a robot dataset written by `write_dataset`
//! (the ball is the episode's, unless --ball is given). The same as `xembody simulate`.

use std::process::ExitCode;
use xembody::cli::{main_of, simulate::SimulateArgs};

fn main() -> ExitCode {
    main_of::<SimulateArgs>("simulate")
}
