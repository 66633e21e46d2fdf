//! The scripted expert on sampled tasks, as planned and under the three perturbations
//! issue 13 names (a 5-frame moving average, +0.05 rad on every joint, a 4-frame delay),
//! open loop and with the platform's adaptive catch (camera, EKF, catch planner): success
//! per ball with its 95 % Wilson interval, the failure reasons, and the planner's cost.
//!
//! cargo run --release --example expert_robustness -- [TASKS_PER_BALL] [SEED]
//!
//! A limit abort shows as the failure "limit"; the planner commits only commands that
//! pass the limit check, so with the adaptive catch an abort is one of the command itself.
use clap::Parser;
use rayon::prelude::*;
use std::collections::BTreeMap;
use xembody::data::TaskParams;
use xembody::eval::metrics::wilson_interval;
use xembody::platform::{AdaptiveCatch, PlannerStats};
use xembody::rng::Rng;
use xembody::sim::expert::plan;
use xembody::sim::perturbation::Perturbation;
use xembody::sim::{Ball, Episode, EpisodeOptions, Panda};
use xembody::Result;

/// Positional arguments.
#[derive(Parser)]
#[command(about = "The scripted expert under perturbations, open loop and with the adaptive catch")]
struct Args {
    /// Sampled tasks per ball.
    #[arg(default_value_t = 50)]
    tasks_per_ball: u64,
    /// Seed of the task sampling (and of the camera noise).
    #[arg(default_value_t = 7)]
    seed: u64,
}

fn main() -> std::process::ExitCode {
    xembody::cli::finish("expert_robustness", run())
}

fn run() -> Result<()> {
    let Args {
        tasks_per_ball: n,
        seed,
    } = Args::parse();
    let panda = Panda::shipped()?;
    let conditions = Perturbation::ISSUE_13
        .iter()
        .map(|p| (p.name(), *p, false))
        .chain(
            Perturbation::ISSUE_13
                .iter()
                .map(|p| (format!("{}, adaptive catch", p.name()), *p, true)),
        );
    for ball in Ball::ALL {
        let plans: Vec<_> = (0..n)
            .into_par_iter()
            .map(|j| {
                plan(
                    panda,
                    &TaskParams::sample(&mut Rng::for_item(seed, j), ball),
                )
            })
            .collect();
        let failed_plans = plans.iter().filter(|p| p.is_err()).count();
        println!(
            "{} ball: {n} tasks, {failed_plans} without a plan (count as failures)",
            ball.name()
        );
        for (name, perturb, adaptive) in conditions.clone() {
            let runs: Vec<(Option<&'static str>, Option<PlannerStats>)> = plans
                .par_iter()
                .enumerate()
                .map(|(j, p)| -> Result<_> {
                    let Ok(p) = p else {
                        return Ok((Some("no plan"), None));
                    };
                    let options = EpisodeOptions {
                        adaptive_catch: if adaptive {
                            Some(AdaptiveCatch::bench(seed ^ ((j as u64) << 8))?)
                        } else {
                            None
                        },
                        ..EpisodeOptions::default()
                    };
                    let out =
                        Episode::run_with(panda, &perturb.apply(&p.trajectory)?, ball, &options)?;
                    Ok((
                        out.failure.map(|f| f.name()),
                        out.platform.map(|r| r.planner),
                    ))
                })
                .collect::<Result<_>>()?;
            let outcomes: Vec<Option<&str>> = runs.iter().map(|r| r.0).collect();
            let ok = outcomes.iter().filter(|o| o.is_none()).count();
            let (lo, hi) = wilson_interval(ok, n as usize)?;
            let mut reasons: BTreeMap<&str, usize> = BTreeMap::new();
            for r in outcomes.iter().flatten() {
                *reasons.entry(r).or_default() += 1;
            }
            println!(
                "  {name:<42} {ok}/{n} = {:.1} % (95 % CI {:.1}-{:.1}) failures {reasons:?}",
                100.0 * ok as f64 / n as f64,
                100.0 * lo,
                100.0 * hi
            );
            let stats: Vec<PlannerStats> = runs.iter().filter_map(|r| r.1).collect();
            if !stats.is_empty() {
                let updates: usize = stats.iter().map(|s| s.updates).sum();
                let planned: usize = stats.iter().map(|s| s.planned).sum();
                let seconds: f64 = stats.iter().map(|s| s.seconds).sum();
                let max = stats.iter().map(|s| s.max_seconds).fold(0.0, f64::max);
                println!(
                    "  {:<42} planner: {planned} plans in {updates} updates, {:.2} ms per update (max {:.1} ms, cpu, 1 thread per episode)",
                    "",
                    1e3 * seconds / updates.max(1) as f64,
                    1e3 * max
                );
            }
        }
    }
    Ok(())
}
