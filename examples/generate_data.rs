//! Writes the experiment's datasets as MCAP: unpaired human demonstrations and robot
//! expert trajectories, and a paired evaluation set.
//!
//! cargo run --release --example generate_data -- [--out data] [--paper] [--seed 0]

use std::time::Instant;
use xembody::cli::Args;
use xembody::pipeline::{DatasetSizes, Datasets};
use xembody::Result;

const FLAGS: &[(&str, &str)] = &[
    ("out", "folder for the MCAP files (default data)"),
    (
        "paper",
        "paper scale: 10,000 human and 1,000 robot trajectories",
    ),
    ("human", "number of human demonstrations (default 2000)"),
    ("robot", "number of robot trajectories (default 200)"),
    ("paired", "paired evaluation tasks per ball (default 20)"),
    ("seed", "seed of the whole run (default 0)"),
];

fn main() -> Result<()> {
    let args = Args::from_env(FLAGS)?;
    if args.help_requested() {
        return Ok(());
    }
    let base = if args.flag("paper") {
        DatasetSizes::PAPER
    } else {
        DatasetSizes::DEFAULT
    };
    let sizes = DatasetSizes {
        human: args.get("human", base.human)?,
        robot: args.get("robot", base.robot)?,
        paired_per_ball: args.get("paired", base.paired_per_ball)?,
    };
    let out = args.path("out", "data")?;
    let start = Instant::now();
    let data = Datasets::generate_logged(sizes, args.get("seed", 0)?)?;
    data.write(&out)?;
    println!(
        "wrote {} in {:.1} s",
        out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
