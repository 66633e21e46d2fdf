//! Simulated episodes per second (rapier arm + hand + ball + contacts, 2.54 s of command
//! and 0.3 s of hold at 1 kHz), open loop, on 1 and 2 threads: the rate the evaluation and
//! data stages run at. The batch is scripted-expert plans on sampled tasks, alternating
//! balls, planned once before timing; each round runs the whole batch through a rayon pool
//! of the given size, as `eval::harness` and `sim::expert` do.
//!
//! cargo bench --bench episodes [-- EPISODES [ROUNDS]]   (default 32 episodes, 5 rounds)

use rayon::prelude::*;
use std::time::Instant;
use xembody::data::TaskParams;
use xembody::rng::Rng;
use xembody::sim::expert::plan;
use xembody::sim::{Ball, Episode, EpisodeOptions, Panda};
use xembody::{Error, Result};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<()> {
    let mut args = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse::<usize>().ok());
    let count = args.next().unwrap_or(32);
    let rounds = args.next().unwrap_or(5);
    let panda = Panda::shipped()?;
    let options = EpisodeOptions::default();
    let batch: Vec<_> = (0..count)
        .map(|i| {
            let ball = Ball::ALL[i % Ball::ALL.len()];
            let task = TaskParams::sample(&mut Rng::for_item(5, i as u64), ball);
            Ok((plan(panda, &task)?.trajectory, ball))
        })
        .collect::<Result<_>>()?;
    let cpu = std::thread::available_parallelism().map_or(0, |n| n.get());
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::Sim(format!("rayon pool: {e}")))?;
        let mut rates = Vec::with_capacity(rounds);
        let mut successes = 0;
        for _ in 0..rounds {
            let start = Instant::now();
            let outcomes: Vec<bool> = pool.install(|| {
                batch
                    .par_iter()
                    .map(|(t, ball)| Ok(Episode::run_with(panda, t, *ball, &options)?.success))
                    .collect::<Result<_>>()
            })?;
            rates.push(count as f64 / start.elapsed().as_secs_f64());
            successes = outcomes.iter().filter(|s| **s).count();
        }
        let best = rates.iter().cloned().fold(0.0, f64::max);
        println!(
            "episodes (open loop, {count} expert tosses, {successes} caught): median {:.1} episodes/s, \
             best {best:.1} over {rounds} rounds (cpu, {threads} threads of {cpu})",
            median(rates),
        );
    }
    Ok(())
}
