//! The pictures of a run: t-SNE of the latents, loss curves, joints and ball heights.

use crate::data::Trajectory;
use crate::error::Result;
use crate::eval::harness::MethodEvaluation;
use crate::eval::tsne::{tsne, TsneOptions};
use crate::eval::Execution;
use crate::model::CycleVaeTerms;
use crate::plot::{line_chart, scatter_chart, ChartSpec, Series};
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

/// The 7 arm joints of an expert trajectory (solid order) and a generated one.
pub fn joints(path: &Path, expert: &Trajectory, generated: &Trajectory) -> Result<()> {
    let mut series = Vec::new();
    for (label, t) in [("expert", expert), ("generated", generated)] {
        for j in 0..7 {
            series.push(Series {
                name: format!("{label} joint {}", j + 1),
                points: t
                    .channel(j)
                    .iter()
                    .enumerate()
                    .map(|(i, &q)| (i as f64 * t.dt, q as f64))
                    .collect(),
            });
        }
    }
    line_chart(
        path,
        &ChartSpec {
            title: "arm joints: expert vs CycleVAE",
            x_label: "time (s)",
            y_label: "angle (rad)",
            log_y: false,
        },
        &series,
    )
}

/// Ball height over time of the first successful trial of `success_from` and the first
/// failed trial of `failure_from` (`ball_height_success.png`, `ball_height_failure.png`).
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
            line_chart(
                &dir.join(format!("ball_height_{name}.png")),
                &ChartSpec {
                    title: &format!("ball height, {name}"),
                    x_label: "time (s)",
                    y_label: "height above table (m)",
                    log_y: false,
                },
                &[s],
            )?;
        }
    }
    Ok(())
}
