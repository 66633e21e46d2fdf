//! `xembody expert-generate`: the scripted robot expert's acceptance rate and speed.

use super::Run;
use crate::error::Result;
use crate::sim::expert::generate;
use crate::sim::Ball;
use clap::Parser;

/// Arguments of `expert-generate`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Generates robot expert trajectories (in memory) and reports the acceptance rate per ball and the generation speed"
)]
pub struct ExpertGenerateArgs {
    /// Trajectories to generate.
    #[arg(default_value_t = 100)]
    pub count: usize,
    /// Seed of the tasks.
    #[arg(default_value_t = 1)]
    pub seed: u64,
}

impl Run for ExpertGenerateArgs {
    fn run(self) -> Result<()> {
        let (items, stats) = generate(self.count, &Ball::ALL, self.seed)?;
        println!("{} trajectories of 128 frames", items.len());
        println!("{}", stats.summary());
        Ok(())
    }
}
