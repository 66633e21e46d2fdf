//! The run's outputs from typed results: results.csv and the figures, and report.md
//! (Table I, Table II, latent alignment, paired-set errors, stage times).

use super::alignment::{Alignment, ALIGNMENT_SAMPLES};
use super::config::PipelineConfig;
use super::cyclevae_stage::VariantId;
use super::datasets::Datasets;
use super::evaluation::{result_rows, Evaluated};
use super::figures;
use super::method::MethodId;
use super::models::{RunFolders, TrainedModels};
use super::platform_figures::{palm_path_chart, prediction_error_chart};
use super::stage::StageTimes;
use crate::error::Result;
use crate::eval::harness::{MethodEvaluation, TrialRecord};
use crate::eval::tables::{success_side_by_side, table_one, table_two, write_csv};
use crate::eval::Execution;
use crate::fsutil::write_atomic;
use crate::sim::interpolate::CONTROL_RATE_HZ;
use crate::sim::Ball;
use std::fmt::Write as _;
use std::time::{SystemTime, UNIX_EPOCH};

/// Writes `results.csv` and the pictures (loss curves, ball heights, joints, the adaptive
/// catch's prediction errors and palm paths) into the run folder.
pub fn write_results_and_figures(
    cfg: &PipelineConfig,
    folders: &RunFolders,
    data: &Datasets,
    models: &TrainedModels,
    evaluations: &[Evaluated],
) -> Result<()> {
    let rows = result_rows(evaluations);
    write_csv(&cfg.out.join("results.csv"), &rows)?;
    for execution in Execution::ALL {
        if rows
            .iter()
            .any(|r| r.execution == execution && r.reproduced)
        {
            figures::success_rates(
                &cfg.out
                    .join(format!("success_rates_{}.png", execution.csv_name())),
                &rows,
                execution,
            )?;
        }
    }
    figures::loss_curves(&cfg.out.join("loss_curves.png"), &folders.cyclevae)?;
    figures::ball_heights(
        &cfg.out,
        example_evaluation(evaluations, true),
        example_evaluation(evaluations, false),
    )?;
    write_platform_figures(cfg, evaluations)?;
    if let (Some(demo), Some(expert)) = (
        data.paired_human.trajectories().first(),
        data.paired_robot.trajectories().first(),
    ) {
        let generated = models
            .cyclevae(VariantId::Full)?
            .human_to_robot(std::slice::from_ref(demo))?
            .remove(0);
        figures::joints(
            &cfg.out.join("joints_expert_vs_generated.png"),
            expert,
            &generated,
        )?;
    }
    Ok(())
}

/// The evaluation whose first successful (`success`) or failed trial is pictured: Ours when
/// it has one; otherwise the first generated method that has one (the expert only as a
/// last resort).
fn example_evaluation(evaluations: &[Evaluated], success: bool) -> Option<&MethodEvaluation> {
    let has = |e: &&Evaluated| {
        let (ok, failed) = e.evaluation.example_trials(Execution::OpenLoop);
        if success {
            ok.is_some()
        } else {
            failed.is_some()
        }
    };
    evaluations
        .iter()
        .find(|e| e.id == MethodId::CycleVae(VariantId::Full))
        .filter(has)
        .or_else(|| evaluations.iter().filter(|e| e.id.is_generated()).find(has))
        .or_else(|| evaluations.iter().find(has))
        .map(|e| &e.evaluation)
}

/// File-name form of a method label: lower-case letters and digits, `_` between words.
pub fn slug(label: &str) -> String {
    let mut out = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('_') && !out.is_empty() {
            out.push('_');
        }
    }
    out.trim_end_matches('_').to_string()
}

/// File of the prediction-error picture of `method`.
fn prediction_picture(method: &str) -> String {
    format!("prediction_error_{}.png", slug(method))
}

/// The adaptive-catch trials of every ball of `id`, with the ball.
fn adaptive_trials(evaluations: &[Evaluated], id: MethodId) -> Vec<(Ball, &TrialRecord)> {
    evaluations
        .iter()
        .filter(|e| e.id == id)
        .filter_map(|e| {
            let c = e.evaluation.condition(Execution::AdaptiveCatch)?;
            Some(c.trials.iter().map(move |t| (c.result.ball, t)))
        })
        .flatten()
        .collect()
}

/// One prediction-error picture per evaluated method, and the palm paths of a caught
/// and a missed adaptive-catch trial (Ours + limit projection when it has both).
fn write_platform_figures(cfg: &PipelineConfig, evaluations: &[Evaluated]) -> Result<()> {
    let mut done: Vec<MethodId> = Vec::new();
    for e in evaluations.iter().filter(|e| e.evaluation.reproduced()) {
        if done.contains(&e.id) {
            continue;
        }
        done.push(e.id);
        let trials: Vec<&TrialRecord> = adaptive_trials(evaluations, e.id)
            .into_iter()
            .map(|(_, t)| t)
            .collect();
        prediction_error_chart(
            &cfg.out.join(prediction_picture(e.id.label())),
            e.id.label(),
            &trials,
        )?;
    }
    let ours = MethodId::Projected(super::method::Projectable::CycleVae(VariantId::Full));
    for (name, caught) in [("caught", true), ("missed", false)] {
        // A trial the planner acted on: caught, or missed after the ball really flew.
        let pick = |id: MethodId| {
            adaptive_trials(evaluations, id)
                .into_iter()
                .find(|(_, t)| {
                    t.success == caught
                        && t.executed.is_some()
                        && t.platform.as_ref().is_some_and(|p| p.planner.planned > 0)
                })
                .map(|(ball, t)| (id, ball, t))
        };
        // Ours when it has such a trial, else the first generated method that has one,
        // the expert as a last resort.
        let found = pick(ours)
            .or_else(|| {
                evaluations
                    .iter()
                    .filter(|e| e.id.is_generated())
                    .find_map(|e| pick(e.id))
            })
            .or_else(|| evaluations.iter().find_map(|e| pick(e.id)));
        let Some((id, ball, trial)) = found else {
            continue;
        };
        let open_loop = evaluations
            .iter()
            .find(|e| {
                e.id == id
                    && e.evaluation
                        .result(Execution::OpenLoop)
                        .is_some_and(|r| r.ball == ball)
            })
            .and_then(|e| e.evaluation.condition(Execution::OpenLoop))
            .and_then(|c| c.trials.iter().find(|t| t.index == trial.index));
        // From 0.1 s before the first prediction to 0.1 s after the last predicted catch.
        let predictions = trial.platform.as_ref().map(|p| p.predictions.as_slice());
        let window = match predictions {
            Some([first, .., last]) => (first.0 - 0.1, last.1 + 0.1),
            Some([only]) => (only.0 - 0.1, only.1 + 0.1),
            _ => (0.0, f64::INFINITY),
        };
        palm_path_chart(
            &cfg.out.join(format!("palm_path_{name}.png")),
            &format!(
                "{}, {} ball, trial {} ({}): cup path, top view",
                id.label(),
                ball.name(),
                trial.index,
                trial.failure.as_deref().unwrap_or(name)
            ),
            ball,
            trial,
            open_loop,
            window,
        )?;
    }
    Ok(())
}

/// Writes `report.md` into the run folder.
pub fn write_report(
    cfg: &PipelineConfig,
    evaluations: &[Evaluated],
    alignment: &Alignment,
    times: &StageTimes,
    models: &TrainedModels,
) -> Result<()> {
    let text = report_text(cfg, evaluations, alignment, times, models)?;
    let path = cfg.out.join("report.md");
    write_atomic(&path, text.as_bytes())?;
    println!("report: {}", path.display());
    Ok(())
}

/// The text of `report.md`.
pub fn report_text(
    cfg: &PipelineConfig,
    evaluations: &[Evaluated],
    alignment: &Alignment,
    times: &StageTimes,
    models: &TrainedModels,
) -> Result<String> {
    let results = result_rows(evaluations);
    let mut s = String::new();
    let _ = writeln!(s, "# xembody run report\n");
    let _ = writeln!(s, "- date: {}", utc_now_text());
    let _ = writeln!(
        s,
        "- scale: {} ({} human / {} robot training trajectories, {} paired tasks per ball)",
        cfg.scale.name(),
        cfg.sizes.human,
        cfg.sizes.robot,
        cfg.sizes.paired_per_ball
    );
    let _ = writeln!(s, "- device: {}", cfg.device.describe());
    let _ = writeln!(
        s,
        "- CycleVAE: hidden {:?}, latent {}, {} steps at batch {} per embodiment, peak lr {}",
        cfg.cyclevae.hidden, cfg.cyclevae.latent, cfg.budget.steps, cfg.budget.batch, cfg.budget.lr
    );
    let _ = writeln!(
        s,
        "- behavior transformer: {:?}, {} steps at batch {}",
        cfg.behavior, cfg.behavior_budget.steps, cfg.behavior_budget.batch
    );
    let labelled = &models.labelled;
    let (lo, mean, hi) = labelled.return_range();
    let _ = writeln!(
        s,
        "- Decision Transformer: {:?}, trained on {} perturbed expert copies labelled in the simulator ({:.1} % successful, return min {lo:.3} / mean {mean:.3} / max {hi:.3} of 2), target return {:.3}",
        cfg.decision.policy,
        labelled.data.len(),
        100.0 * labelled.success_fraction(),
        models.decision.target_return
    );
    let _ = writeln!(
        s,
        "- supervised paired mapping (upper bound): CycleVAE widths, {} paired training tasks (seeds disjoint from the evaluation set), {} steps at batch {}",
        models.paired_train.robot.len(), cfg.paired.budget.steps, cfg.paired.budget.batch
    );
    let _ = writeln!(s, "- seed: {}\n", cfg.seed);
    let _ = writeln!(
        s,
        "## Table I: methods on the paired evaluation tasks (A = light ball, B = tennis ball)\n"
    );
    let _ = writeln!(
        s,
        "Open loop: executed as generated, as libfranka would (a command beyond a joint limit aborts the trial: failure \"limit\"):\n\n{}",
        table_one(&results, Execution::OpenLoop)?
    );
    let _ = writeln!(
        s,
        "With the adaptive catch: the same trajectories on the paper's platform (simulated D435i camera, EKF ball tracker, catch planner re-planning the rest of the command toward the predicted intercept inside every limit; the same settings for every method):\n\n{}",
        table_one(&results, Execution::AdaptiveCatch)?
    );
    let _ = writeln!(
        s,
        "Open loop and with the adaptive catch, side by side:\n\n{}",
        success_side_by_side(&results, &[Execution::OpenLoop, Execution::AdaptiveCatch])?
    );
    let _ = writeln!(
        s,
        "Through libfranka's rate limiter (limitRate: commanded velocity, acceleration and jerk clamped tick by tick; position and torque breaches still abort):\n\n{}",
        table_one(&results, Execution::RateLimiter)?
    );
    let table2: Vec<Evaluated> = evaluations
        .iter()
        .filter(|e| {
            matches!(
                e.id,
                MethodId::CycleVae(VariantId::Full) | MethodId::BehaviorDemos
            )
        })
        .cloned()
        .collect();
    let _ = writeln!(s, "## Table II: expert (held-out human) demonstrations vs behavior-transformer demonstrations, both mapped by the CycleVAE\n\nOpen loop:\n\n{}\nWith the adaptive catch:\n\n{}", table_two(&result_rows(&table2), Execution::OpenLoop)?, table_two(&result_rows(&table2), Execution::AdaptiveCatch)?);
    write_failures(&mut s, evaluations);
    write_platform(&mut s, evaluations);
    write_alignment(&mut s, alignment);
    write_paired_errors(&mut s, evaluations);
    let _ = writeln!(
        s,
        "\n## Stages\n\n| stage | wall time when computed (s) |\n|---|---|"
    );
    for row in &times.rows {
        let secs = row.seconds;
        let cell = match (row.reused, row.original) {
            (false, _) => match &row.note {
                Some(note) => format!("{secs:.1} ({note})"),
                None => format!("{secs:.1}"),
            },
            (true, Some(o)) => format!("{o:.1} (outputs reused in this run: {secs:.1})"),
            (true, None) => format!("{secs:.1} (outputs reused; original time unknown)"),
        };
        let _ = writeln!(s, "| {} | {cell} |", row.stage.label());
    }
    let _ = writeln!(s, "\n## Pictures\n\n- `tsne_before.png`, `tsne_after.png`: t-SNE of human (M_HR(mu_H)) and robot (mu_R) latents before and after alignment");
    let _ = writeln!(
        s,
        "- `loss_curves.png`: training curves of the CycleVAE variants"
    );
    let _ = writeln!(s, "- `joints_expert_vs_generated.png`: arm joints of the expert and of the CycleVAE for one paired task");
    let _ = writeln!(s, "- `ball_height_success.png`, `ball_height_failure.png`: ball height over time for a successful and a failed trial (open loop)");
    let _ = writeln!(s, "- `palm_path_caught.png`, `palm_path_missed.png`: top view of the cup's path open loop, as the adaptive catch planned it and as executed, with the ball, for a caught and a missed trial");
    let mut listed: Vec<MethodId> = Vec::new();
    for e in evaluations.iter().filter(|e| e.evaluation.reproduced()) {
        let predicted = adaptive_trials(evaluations, e.id).iter().any(|(_, t)| {
            t.platform
                .as_ref()
                .is_some_and(|p| !p.prediction_errors.is_empty())
        });
        if !listed.contains(&e.id) && predicted {
            listed.push(e.id);
            let _ = writeln!(s, "- `{}`: {}, horizontal error of the predicted intercept against time before the catch (median and 90th percentile over its adaptive-catch trials)", prediction_picture(e.id.label()), e.id.label());
        }
    }
    let _ = writeln!(s, "\nRaw numbers: `results.csv`.");
    Ok(s)
}

/// Failure reasons of `trials`, most frequent first: "not caught 3, limit 1" ("none").
fn failure_counts(trials: &[TrialRecord]) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for t in trials {
        let Some(reason) = &t.failure else { continue };
        // Refusals and failed generations carry their detail after a colon.
        let reason = reason.split(':').next().unwrap_or(reason).to_string();
        match counts.iter_mut().find(|(r, _)| *r == reason) {
            Some((_, n)) => *n += 1,
            None => counts.push((reason, 1)),
        }
    }
    if counts.is_empty() {
        return "none".into();
    }
    counts.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    counts
        .iter()
        .map(|(r, n)| format!("{r} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Why the trials failed, per method, ball and execution.
fn write_failures(s: &mut String, evaluations: &[Evaluated]) {
    let _ = writeln!(s, "## Failure reasons\n");
    let _ = writeln!(
        s,
        "| method | ball | open loop | rate limiter | adaptive catch |\n|---|---|---|---|---|"
    );
    for e in evaluations.iter().filter(|e| e.evaluation.reproduced()) {
        let Some(ball) = e.evaluation.results().next().map(|r| r.ball) else {
            continue;
        };
        let cell = |x: Execution| {
            e.evaluation
                .condition(x)
                .map_or("—".to_string(), |c| failure_counts(&c.trials))
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            e.id.label(),
            ball.name(),
            cell(Execution::OpenLoop),
            cell(Execution::RateLimiter),
            cell(Execution::AdaptiveCatch)
        );
    }
    let _ = writeln!(s);
}

/// Lead times at which the tracker's intercept error is reported, s.
const TRACKER_LEADS: [f64; 3] = [0.3, 0.15, 0.05];

/// The platform's figures over every adaptive-catch trial: the tracker's intercept error
/// per ball at fixed times before the catch (caught trials, the last prediction at least
/// that long before it), the planner's cost per update, and the limit aborts the planner
/// caused.
fn write_platform(s: &mut String, evaluations: &[Evaluated]) {
    let trials: Vec<(Ball, &TrialRecord)> = evaluations
        .iter()
        .filter_map(|e| {
            let c = e.evaluation.condition(Execution::AdaptiveCatch)?;
            Some(c.trials.iter().map(move |t| (c.result.ball, t)))
        })
        .flatten()
        .collect();
    if trials.is_empty() {
        return;
    }
    let _ = writeln!(s, "## Platform (adaptive catch)\n");
    let _ = writeln!(s, "Tracker: horizontal error of the predicted intercept (the ball's crossing of the cup's height) against the ball's true crossing, RMS over the caught trials of every method, using each trial's latest prediction made at least that long before the catch:\n");
    let _ = writeln!(s, "| ball | trials | 300 ms before | 150 ms before | 50 ms before | time error RMS, 50 ms before |\n|---|---|---|---|---|---|");
    for ball in Ball::ALL {
        let caught: Vec<&TrialRecord> = trials
            .iter()
            .filter(|(b, t)| *b == ball && t.success)
            .map(|(_, t)| *t)
            .collect();
        if caught.is_empty() {
            continue;
        }
        let mut cells = Vec::new();
        let mut time_rms = String::from("—");
        for lead in TRACKER_LEADS {
            let latest: Vec<(f64, f64)> = caught
                .iter()
                .filter_map(|t| {
                    t.platform
                        .as_ref()?
                        .prediction_errors
                        .iter()
                        .rfind(|p| p.before_catch >= lead)
                        .map(|p| (p.horizontal, p.time))
                })
                .collect();
            if latest.is_empty() {
                cells.push(format!("no track yet (0 of {})", caught.len()));
                continue;
            }
            let rms = |f: fn(&(f64, f64)) -> f64| {
                (latest.iter().map(|p| f(p).powi(2)).sum::<f64>() / latest.len() as f64).sqrt()
            };
            cells.push(format!(
                "{:.1} mm ({} tracked)",
                1e3 * rms(|p| p.0),
                latest.len()
            ));
            if lead == TRACKER_LEADS[2] {
                time_rms = format!("{:.1} ms", 1e3 * rms(|p| p.1));
            }
        }
        let _ = writeln!(
            s,
            "| {} | {} | {} | {time_rms} |",
            ball.name(),
            caught.len(),
            cells.join(" | ")
        );
    }
    let stats: Vec<_> = trials
        .iter()
        .filter_map(|(_, t)| t.platform.as_ref().map(|p| p.planner))
        .collect();
    let updates: usize = stats.iter().map(|p| p.updates).sum();
    let planned: usize = stats.iter().map(|p| p.planned).sum();
    let infeasible: usize = stats.iter().map(|p| p.infeasible).sum();
    let seconds: f64 = stats.iter().map(|p| p.seconds).sum();
    let max = stats.iter().map(|p| p.max_seconds).fold(0.0, f64::max);
    let _ = writeln!(s, "\nPlanner: {updates} updates in {} trials, {planned} committed plans, {infeasible} where every fraction broke a limit; {:.2} ms per update on average, {:.1} ms at most (cpu, one thread per episode, the other episodes running beside it).\n", trials.len(), 1e3 * seconds / updates.max(1) as f64, 1e3 * max);
    // An abort at or after the first committed plan would be the planner's; the planner
    // checks every command it commits, so this must be 0.
    let (mut by_planner, mut before_plan) = (0, 0);
    for (_, t) in &trials {
        let (Some(abort), Some(p)) = (&t.aborted, &t.platform) else {
            continue;
        };
        match p.first_plan_tick {
            Some(first) if abort.start >= first as f64 / CONTROL_RATE_HZ - 1e-9 => by_planner += 1,
            _ => before_plan += 1,
        }
    }
    let _ = writeln!(s, "Limit aborts with the adaptive catch: {by_planner} after a committed plan (caused by the planner), {before_plan} in the method's own command before any plan, over {} trials.\n", trials.len());
}

fn write_alignment(s: &mut String, Alignment { before, after }: &Alignment) {
    let _ = writeln!(s, "## Latent alignment\n");
    let _ = writeln!(s, "MMD^2 between M_HR(mu_H) and mu_R (Gaussian kernel, median-heuristic bandwidth, {ALIGNMENT_SAMPLES} + {ALIGNMENT_SAMPLES} training trajectories):\n");
    let _ = writeln!(s, "| model | MMD^2 | bandwidth |\n|---|---|---|");
    let _ = writeln!(
        s,
        "| before alignment (lambda1 = lambda2 = 0) | {:.4} | {:.3} |",
        before.mmd2, before.bandwidth
    );
    let _ = writeln!(
        s,
        "| after alignment (full loss) | {:.4} | {:.3} |\n",
        after.mmd2, after.bandwidth
    );
    let _ = writeln!(s, "(The paper reports 7.78 -> 1.06 on its own, unnormalised scale; compare the ratio, not the values.)\n");
}

fn write_paired_errors(s: &mut String, evaluations: &[Evaluated]) {
    let _ = writeln!(s, "## Paired-set errors and limits\n");
    let _ = writeln!(s, "| method | ball | T_gen per trajectory (ms) | joint RMSE (rad) | hand error (m) | pass limit check unchanged | aborted at a limit (open loop / rate limiter / adaptive catch) |\n|---|---|---|---|---|---|---|");
    let f = |v: Option<f64>| v.map_or("—".to_string(), |x| format!("{x:.3}"));
    for e in evaluations.iter().filter(|e| e.evaluation.reproduced()) {
        let Some(r) = e.evaluation.results().next() else {
            continue;
        };
        let aborts = |x: Execution| {
            e.evaluation
                .result(x)
                .map_or("—".to_string(), |r| r.limit_aborts.to_string())
        };
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} | {} | {} | {:.0} % | {} / {} / {} of {} |",
            e.id.label(),
            r.ball.name(),
            1e3 * r.t_gen_seconds,
            f(r.joint_rmse),
            f(r.hand_error),
            100.0 * r.limit_pass_fraction,
            aborts(Execution::OpenLoop),
            aborts(Execution::RateLimiter),
            aborts(Execution::AdaptiveCatch),
            r.trials
        );
    }
}

/// The current UTC time as "YYYY-MM-DD HH:MM UTC" (from the system clock).
pub fn utc_now_text() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    let (y, m, d) = civil_from_days(days);
    let minute = secs % 86_400 / 60;
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02} UTC",
        minute / 60,
        minute % 60
    )
}

/// The proleptic Gregorian (year, month, day) of `days` since 1970-01-01 (Howard Hinnant's
/// `civil_from_days`).
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097); // day of the 400-year era, 0..=146096
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365; // 0..=399
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // day of the year from March 1
    let mp = (5 * doy + 2) / 153; // month from March, 0..=11
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_from_days_matches_known_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(11_017), (2000, 3, 1));
        assert_eq!(civil_from_days(20_804), (2026, 12, 17));
        assert_eq!(civil_from_days(47_541), (2100, 3, 1));
    }

    #[test]
    fn utc_text_has_the_report_format() {
        let t = utc_now_text();
        assert_eq!(t.len(), "2026-12-17 01:25 UTC".len());
        assert!(t.ends_with(" UTC") && t.as_bytes()[4] == b'-' && t.as_bytes()[13] == b':');
    }
}
