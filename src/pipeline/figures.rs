//! The pictures of a run: t-SNE of the latents, loss curves, joints, ball heights and the
//! success rates of Table I.

use crate::data::channels::ROBOT_SYNERGIES;
use crate::data::Trajectory;
use crate::error::Result;
use crate::eval::harness::{MethodEvaluation, MethodResult, TrialRecord};
use crate::eval::tsne::{tsne, TsneOptions};
use crate::eval::Execution;
use crate::model::CycleVaeTerms;
use crate::plot::bars::{bar_chart, BarRow, BarSpec, IntervalBar};
use crate::plot::panels::{small_multiples, Panel, PanelsSpec};
use crate::plot::{line_chart, line_chart_marked, scatter_chart, ChartSpec, Marker, Series};
use crate::sim::Ball;
use crate::task::panda_limits::{DOF, Q_MAX, Q_MIN};
use crate::train::CurveLog;
use std::path::Path;

/// t-SNE embeddings of (human, robot) latent sets before and after alignment, written as
/// `<stem>_before.png` and `<stem>_after.png` beside `path`.
pub fn tsne_pair(
    path: &Path,
    before: (&[Vec<f32>], &[Vec<f32>]),
    after: (&[Vec<f32>], &[Vec<f32>]),
    seed: u64,
) -> Result<()> {
    let stem = path.with_extension("");
    for (suffix, (h, r)) in [("before", before), ("after", after)] {
        let mut all: Vec<Vec<f32>> = h.to_vec();
        all.extend_from_slice(r);
        let y = tsne(
            &all,
            &TsneOptions {
                seed,
                ..TsneOptions::default()
            },
        )?;
        let groups = [
            Series {
                name: "human M_HR(mu_H)".into(),
                points: y[..h.len()].iter().map(|p| (p[0], p[1])).collect(),
            },
            Series {
                name: "robot mu_R".into(),
                points: y[h.len()..].iter().map(|p| (p[0], p[1])).collect(),
            },
        ];
        let file = stem.with_file_name(format!(
            "{}_{suffix}.png",
            stem.file_name()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default()
        ));
        scatter_chart(
            &file,
            &format!("t-SNE of latents, {suffix} alignment"),
            &groups,
        )?;
    }
    Ok(())
}

/// The total training loss of every CycleVAE variant under `model_dir`, one line each.
pub fn loss_curves(path: &Path, model_dir: &Path) -> Result<()> {
    let mut series = Vec::new();
    let mut names: Vec<_> = std::fs::read_dir(model_dir)
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_else(|_| Vec::new());
    names.sort();
    // The CycleVAE trainer's columns: the total, every loss term, then lr and grad_norm.
    let columns: Vec<&str> = std::iter::once("total")
        .chain(CycleVaeTerms::NAMES)
        .chain(["lr", "grad_norm"])
        .collect();
    for dir in names {
        let csv = dir.join("train.csv");
        if !csv.exists() {
            continue;
        }
        let log = CurveLog::open(&csv, &columns, usize::MAX)?;
        let name = dir
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        series.push(Series {
            name,
            points: log.rows().iter().map(|(s, v)| (*s as f64, v[0])).collect(),
        });
    }
    if series.is_empty() {
        return Ok(());
    }
    line_chart(
        path,
        &ChartSpec {
            title: "CycleVAE training loss (total)",
            x_label: "step",
            y_label: "loss",
            log_y: true,
        },
        &series,
    )
}

/// The expert's and the generated trajectory as small multiples: one panel per arm joint
/// (and per hand synergy when both have them), each joint's limits shaded.
pub fn joints(path: &Path, expert: &Trajectory, generated: &Trajectory) -> Result<()> {
    let synergies = [expert, generated]
        .iter()
        .all(|t| t.dim() >= ROBOT_SYNERGIES.end);
    let channels = if synergies { ROBOT_SYNERGIES.end } else { DOF };
    let line = |t: &Trajectory, c: usize| -> Vec<(f64, f64)> {
        t.channel(c)
            .iter()
            .enumerate()
            .map(|(i, &q)| (i as f64 * t.dt, q as f64))
            .collect()
    };
    let panels: Vec<Panel> = (0..channels)
        .map(|c| {
            let (title, y_label, limits) = if c < DOF {
                (
                    format!(
                        "joint {} (limits {:.2} to {:.2} rad)",
                        c + 1,
                        Q_MIN[c],
                        Q_MAX[c]
                    ),
                    "angle (rad)".to_string(),
                    (Q_MIN[c], Q_MAX[c]),
                )
            } else {
                let k = c - DOF;
                let limits = SYNERGY_RANGES[k];
                (
                    format!(
                        "hand synergy {} (range {:.0} to {:.0})",
                        k + 1,
                        limits.0,
                        limits.1
                    ),
                    "synergy (1)".to_string(),
                    limits,
                )
            };
            Panel {
                title,
                y_label,
                lines: vec![line(expert, c), line(generated, c)],
                limits: Some(limits),
            }
        })
        .collect();
    small_multiples(
        path,
        &PanelsSpec {
            title: "arm joints and hand synergies: expert vs generated (CycleVAE)",
            x_label: "time (s)",
            line_names: &["expert", "generated (CycleVAE)"],
        },
        &panels,
    )
}

/// The range the simulator clamps each hand synergy to: closure [0, 1], manipulation
/// [-1, 1] (see `sim::interpolate`).
const SYNERGY_RANGES: [(f64, f64); 2] = [(0.0, 1.0), (-1.0, 1.0)];

/// Ball height over time of the first successful trial of `success_from` and the first
/// failed trial of `failure_from` (`ball_height_success.png`, `ball_height_failure.png`),
/// the release and the catch marked.
pub fn ball_heights(
    dir: &Path,
    success_from: Option<&MethodEvaluation>,
    failure_from: Option<&MethodEvaluation>,
) -> Result<()> {
    let success = success_from.and_then(|e| Some((e, e.example_trials(Execution::OpenLoop).0?)));
    let failure = failure_from.and_then(|e| Some((e, e.example_trials(Execution::OpenLoop).1?)));
    for (name, picked) in [("success", success), ("failure", failure)] {
        if let Some((evaluation, t)) = picked {
            let s = Series {
                name: format!(
                    "{} trial {} ({name})",
                    evaluation
                        .results()
                        .next()
                        .map_or("", |r| r.method.as_str()),
                    t.index
                ),
                points: t.ball_height.clone(),
            };
            ball_height_chart(&dir.join(format!("ball_height_{name}.png")), name, t, s)?;
        }
    }
    Ok(())
}

/// One trial's ball height with its release and catch (when they happened) marked.
fn ball_height_chart(path: &Path, name: &str, t: &TrialRecord, s: Series) -> Result<()> {
    let mut markers = Vec::new();
    if let Some(at) = t.release_time {
        markers.push(Marker {
            x: at,
            label: format!("release {at:.2} s"),
        });
    }
    match t.catch_time {
        Some(at) => markers.push(Marker {
            x: at,
            label: format!("catch {at:.2} s"),
        }),
        None if t.release_time.is_some() => {
            let why = t.failure.as_deref().unwrap_or("no catch");
            if let Some(last) = s.points.last() {
                markers.push(Marker {
                    x: last.0,
                    label: format!("not caught ({why})"),
                });
            }
        }
        None => {
            let why = t.failure.as_deref().unwrap_or("no release");
            if let Some(first) = s.points.first() {
                markers.push(Marker {
                    x: first.0,
                    label: format!("not released ({why})"),
                });
            }
        }
    }
    line_chart_marked(
        path,
        &ChartSpec {
            title: &format!("ball height, {name}"),
            x_label: "time (s)",
            y_label: "height above table (m)",
            log_y: false,
        },
        &[s],
        &markers,
    )
}

/// Table I as a picture: every reproduced method's success rate on each ball under
/// `execution`, with its 95 % Wilson interval as an error bar.
pub fn success_rates(path: &Path, results: &[MethodResult], execution: Execution) -> Result<()> {
    let mut rows: Vec<BarRow> = Vec::new();
    for r in results
        .iter()
        .filter(|r| r.execution == execution && r.reproduced)
    {
        let k = match rows.iter().position(|row| row.label == r.method) {
            Some(k) => k,
            None => {
                rows.push(BarRow {
                    label: r.method.clone(),
                    bars: vec![None; Ball::ALL.len()],
                });
                rows.len() - 1
            }
        };
        let j = Ball::ALL.iter().position(|&b| b == r.ball).unwrap_or(0);
        rows[k].bars[j] = Some(IntervalBar {
            value: r.success_ratio,
            low: r.success_interval.0,
            high: r.success_interval.1,
        });
    }
    let mut counts: Vec<usize> = results
        .iter()
        .filter(|r| r.execution == execution && r.reproduced)
        .map(|r| r.trials)
        .collect();
    counts.sort_unstable();
    counts.dedup();
    let n = match counts[..] {
        [n] => format!("N = {n} trials per ball"),
        _ => "N trials per ball as in results.csv".to_string(),
    };
    let groups: Vec<String> = Ball::ALL
        .iter()
        .map(|b| format!("{} ball", b.name()))
        .collect();
    let groups: Vec<&str> = groups.iter().map(String::as_str).collect();
    bar_chart(
        path,
        &BarSpec {
            title: &format!("Table I: success rate per ball, {}", execution.name()),
            x_label: &format!("success rate (%), {n}"),
            groups: &groups,
            interval_name: "95 % Wilson interval",
            x_range: (0.0, 100.0),
        },
        &rows,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn success_rates_refuse_results_without_numbers_and_name_the_file() {
        let path = std::env::temp_dir().join("xembody-success-never.png");
        let rows = [MethodResult::not_reproduced(
            "DAMON",
            Ball::Light,
            Execution::OpenLoop,
            "code not public",
        )];
        let e = success_rates(&path, &rows, Execution::OpenLoop)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("0 rows") && e.contains("xembody-success-never.png"),
            "{e}"
        );
        assert!(!path.exists());
    }
}
