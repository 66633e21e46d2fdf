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
use super::stage::StageTimes;
use crate::error::Result;
use crate::eval::harness::MethodEvaluation;
use crate::eval::tables::{table_one, table_two, write_csv};
use crate::fsutil::write_atomic;
use std::fmt::Write as _;
use std::time::{SystemTime, UNIX_EPOCH};

/// Writes `results.csv` and the pictures (loss curves, ball heights, joints) into the run
/// folder.
pub fn write_results_and_figures(
    cfg: &PipelineConfig,
    folders: &RunFolders,
    data: &Datasets,
    models: &TrainedModels,
    evaluations: &[Evaluated],
) -> Result<()> {
    write_csv(&cfg.out.join("results.csv"), &result_rows(evaluations))?;
    figures::loss_curves(&cfg.out.join("loss_curves.png"), &folders.cyclevae)?;
    figures::ball_heights(
        &cfg.out,
        example_evaluation(evaluations, true),
        example_evaluation(evaluations, false),
    )?;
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
        let (ok, failed) = e.evaluation.example_trials(false);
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
        "Executed as generated, as libfranka would (a command beyond a joint limit aborts the trial: failure \"limit\"):\n\n{}",
        table_one(&results, false)?
    );
    let _ = writeln!(
        s,
        "Through libfranka's rate limiter (limitRate: commanded velocity, acceleration and jerk clamped tick by tick; position and torque breaches still abort):\n\n{}",
        table_one(&results, true)?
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
    let _ = writeln!(s, "## Table II: expert (held-out human) demonstrations vs behavior-transformer demonstrations, both mapped by the CycleVAE\n\n{}", table_two(&result_rows(&table2), false)?);
    write_alignment(&mut s, alignment);
    write_paired_errors(&mut s, evaluations);
    let _ = writeln!(
        s,
        "\n## Stages\n\n| stage | wall time when computed (s) |\n|---|---|"
    );
    for row in &times.rows {
        let secs = row.seconds;
        let cell = match (row.reused, row.original) {
            (false, _) => format!("{secs:.1}"),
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
    let _ = writeln!(s, "- `ball_height_success.png`, `ball_height_failure.png`: ball height over time for a successful and a failed trial");
    let _ = writeln!(s, "\nRaw numbers: `results.csv`.");
    Ok(s)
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
    let _ = writeln!(s, "| method | ball | T_gen per trajectory (ms) | joint RMSE (rad) | hand error (m) | pass limit check unchanged | aborted at a limit (as generated / rate-limited) |\n|---|---|---|---|---|---|---|");
    let f = |v: Option<f64>| v.map_or("—".to_string(), |x| format!("{x:.3}"));
    for e in evaluations.iter().filter(|e| e.evaluation.raw.reproduced) {
        let (r, filtered) = (&e.evaluation.raw, &e.evaluation.filtered);
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} | {} | {} | {:.0} % | {} / {} of {} |",
            e.id.label(),
            r.ball.name(),
            1e3 * r.t_gen_seconds,
            f(r.joint_rmse),
            f(r.hand_error),
            100.0 * r.limit_pass_fraction,
            r.limit_aborts,
            filtered.limit_aborts,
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
