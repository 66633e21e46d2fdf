//! `xembody generate-data`: the experiment's datasets as MCAP files.

use super::Run;
use crate::error::Result;
use crate::pipeline::config::DEFAULT_SEED;
use crate::pipeline::data_shard::{generate_shard, merge_shards};
use crate::pipeline::shard::ShardSpec;
use crate::pipeline::{DatasetSizes, Datasets};
use clap::Parser;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `generate-data`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Writes the experiment's datasets as MCAP: unpaired human demonstrations and robot expert trajectories, and a paired evaluation set"
)]
pub struct GenerateDataArgs {
    /// Folder for the MCAP files.
    #[arg(long, default_value = "data")]
    pub out: PathBuf,
    /// Paper scale: 10,000 human and 1,000 robot trajectories, 50 paired tasks per ball.
    #[arg(long)]
    pub paper: bool,
    /// Number of human demonstrations [default: the scale's, 2000 or 10000].
    #[arg(long)]
    pub human: Option<usize>,
    /// Number of robot trajectories [default: the scale's, 200 or 1000].
    #[arg(long)]
    pub robot: Option<usize>,
    /// Paired evaluation tasks per ball [default: 50 at both scales].
    #[arg(long)]
    pub paired: Option<usize>,
    /// Seed of the whole run.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Make only shard INDEX/COUNT (0-based) of the human demos and robot attempts, in
    /// --out/shard-INDEX-of-COUNT; `--merge` then writes the run's files.
    #[arg(long, conflicts_with = "merge")]
    pub shard: Option<ShardSpec>,
    /// Combine the shard folders in --out into the four files an unsharded run writes.
    #[arg(long)]
    pub merge: bool,
}

impl GenerateDataArgs {
    /// The dataset sizes the flags ask for.
    pub fn sizes(&self) -> DatasetSizes {
        let base = if self.paper {
            DatasetSizes::PAPER
        } else {
            DatasetSizes::DEFAULT
        };
        DatasetSizes {
            human: self.human.unwrap_or(base.human),
            robot: self.robot.unwrap_or(base.robot),
            paired_per_ball: self.paired.unwrap_or(base.paired_per_ball),
        }
    }
}

impl Run for GenerateDataArgs {
    fn run(self) -> Result<()> {
        use crate::limits::{at_most, MAX_GENERATED};
        let sizes = self.sizes();
        at_most("--human", sizes.human, MAX_GENERATED, "MAX_GENERATED")?;
        at_most("--robot", sizes.robot, MAX_GENERATED, "MAX_GENERATED")?;
        at_most(
            "--paired",
            sizes.paired_per_ball,
            MAX_GENERATED,
            "MAX_GENERATED",
        )?;
        let start = Instant::now();
        if self.merge {
            let data = merge_shards(&self.out)?;
            println!(
                "merged {} human and {} robot trajectories from the shards in {}",
                data.human.len(),
                data.robot.len(),
                self.out.display()
            );
        } else if let Some(shard) = self.shard {
            let m = generate_shard(sizes, self.seed, shard, &self.out)?;
            println!(
                "shard {}/{}: human demos {:?}, expert attempts {:?} ({} accepted) in {}",
                shard.index,
                shard.count,
                m.human_items,
                m.robot_attempts,
                m.robot_accepted,
                shard.folder(&self.out).display()
            );
        } else {
            let data = Datasets::generate_logged(sizes, self.seed)?;
            data.write(&self.out)?;
        }
        println!(
            "wrote {} in {:.1} s",
            self.out.display(),
            start.elapsed().as_secs_f64()
        );
        Ok(())
    }
}
