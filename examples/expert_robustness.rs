//! The scripted expert on sampled tasks, as planned and under the three perturbations
//! issue 13 names (a 5-frame moving average, +0.05 rad on every joint, a 4-frame delay):
//! success per ball with its 95 % Wilson interval, and the failure reasons.
//!
//! cargo run --release --example expert_robustness -- [TASKS_PER_BALL] [SEED]
use rayon::prelude::*;
use std::collections::BTreeMap;
use xembody::data::{TaskParams, Trajectory};
use xembody::eval::metrics::wilson_interval;
use xembody::rng::Rng;
use xembody::sim::expert::plan;
use xembody::sim::perturbation::{delay, joint_offset, moving_average};
use xembody::sim::{Ball, Episode, EpisodeOptions, Panda};
use xembody::Result;

fn main() -> Result<()> {
    let arg = |i: usize, d: u64| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let (n, seed) = (arg(1, 50), arg(2, 7));
    let panda = Panda::shipped()?;
    type Perturb = fn(&Trajectory) -> Result<Trajectory>;
    let conditions: [(&str, Perturb); 4] = [
        ("as planned", |t| Ok(t.clone())),
        ("5-frame moving average", |t| moving_average(t, 5)),
        ("+0.05 rad on every joint", |t| joint_offset(t, 0.05)),
        ("4-frame delay", |t| delay(t, 4)),
    ];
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
        for (name, perturb) in conditions {
            let outcomes: Vec<Option<&'static str>> = plans
                .par_iter()
                .map(|p| -> Result<Option<&'static str>> {
                    let Ok(p) = p else { return Ok(Some("no plan")) };
                    let out = Episode::run_with(
                        panda,
                        &perturb(&p.trajectory)?,
                        ball,
                        &EpisodeOptions::default(),
                    )?;
                    Ok(out.failure.map(|f| f.name()))
                })
                .collect::<Result<_>>()?;
            let ok = outcomes.iter().filter(|o| o.is_none()).count();
            let (lo, hi) = wilson_interval(ok, n as usize)?;
            let mut reasons: BTreeMap<&str, usize> = BTreeMap::new();
            for r in outcomes.iter().flatten() {
                *reasons.entry(r).or_default() += 1;
            }
            println!(
                "  {name:<26} {ok}/{n} = {:.1} % (95 % CI {:.1}-{:.1}) failures {reasons:?}",
                100.0 * ok as f64 / n as f64,
                100.0 * lo,
                100.0 * hi
            );
        }
    }
    Ok(())
}
