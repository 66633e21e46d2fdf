//! Generates robot expert trajectories (in memory) and reports the acceptance rate per
//! ball and the generation speed.
//!
//! cargo run --release --example expert_generate -- [N] [SEED]

use xembody::sim::expert::generate;
use xembody::sim::Ball;
use xembody::{Error, Result};

fn main() -> Result<()> {
    let arg = |i: usize, default: u64| -> Result<u64> {
        match std::env::args().nth(i) {
            Some(s) => s.parse().map_err(|_| Error::invalid("argument", s)),
            None => Ok(default),
        }
    };
    let n = arg(1, 100)? as usize;
    let seed = arg(2, 1)?;
    let (items, stats) = generate(n, &Ball::ALL, seed)?;
    println!("{} trajectories of 128 frames", items.len());
    println!("{}", stats.summary());
    Ok(())
}
