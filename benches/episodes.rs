//! Simulated episodes per second (rapier arm + hand + ball + contacts, 2.54 s of command
//! and 0.3 s of hold at 1 kHz), open loop, on 1 and 2 threads: the rate the evaluation and
//! data stages run at. The batch is scripted-expert plans on sampled tasks, alternating
//! balls, planned once before timing; each round runs the whole batch through a rayon pool
//! of the given size, as `eval::harness` and `sim::expert` do.
//!
//! cargo bench --bench episodes [-- EPISODES [ROUNDS]]   (default 32 episodes, 5 rounds;
//! 0 rounds only plans)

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

/// CPU time of this process so far (user + system), s, from /proc (Linux; None elsewhere):
/// on a shared machine, episodes per CPU-second compare where wall-clock rates do not.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on Linux.
    Some(ticks / 100.0)
}

/// The 1-minute load average (Linux), to note how busy the machine was.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".into())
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
    if rounds == 0 {
        // Plans only: the baseline to subtract from an instruction count (valgrind) of a
        // run with rounds, on a machine too busy for wall-clock figures.
        return Ok(());
    }
    let cpu = std::thread::available_parallelism().map_or(0, |n| n.get());
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::Sim(format!("rayon pool: {e}")))?;
        let mut rates = Vec::with_capacity(rounds);
        let mut cpu_rates = Vec::with_capacity(rounds);
        let mut successes = 0;
        for _ in 0..rounds {
            let start = Instant::now();
            let cpu_start = cpu_seconds();
            let outcomes: Vec<bool> = pool.install(|| {
                batch
                    .par_iter()
                    .map(|(t, ball)| Ok(Episode::run_with(panda, t, *ball, &options)?.success))
                    .collect::<Result<_>>()
            })?;
            rates.push(count as f64 / start.elapsed().as_secs_f64());
            if let (Some(a), Some(b)) = (cpu_start, cpu_seconds()) {
                cpu_rates.push(count as f64 / (b - a).max(1e-2));
            }
            successes = outcomes.iter().filter(|s| **s).count();
        }
        let best = rates.iter().cloned().fold(0.0, f64::max);
        let per_cpu = if cpu_rates.is_empty() {
            String::new()
        } else {
            format!("; median {:.1} episodes per CPU-second", median(cpu_rates))
        };
        println!(
            "episodes (open loop, {count} expert tosses, {successes} caught): median {:.1} episodes/s, \
             best {best:.1} over {rounds} rounds{per_cpu} (cpu, {threads} threads of {cpu}; load average {})",
            median(rates),
            load_average(),
        );
    }
    Ok(())
}
