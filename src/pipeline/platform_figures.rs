//! The pictures of the adaptive catch: how well the tracker predicted the catch over the
//! flight, per method, and the cup's path planned against executed for a caught and a
//! missed trial.

use crate::data::Trajectory;
use crate::error::Result;
use crate::eval::harness::TrialRecord;
use crate::eval::metrics::arm_joints;
use crate::plot::{line_chart, ChartSpec, Series};
use crate::sim::expert::cup_tool;
use crate::sim::{Ball, Panda};
use std::path::Path;

/// Width of the time bins of [`prediction_error_chart`], s.
const BIN: f64 = 0.02;

/// Median and 90th percentile of the horizontal intercept error (mm) against time before
/// the catch, every prediction of every trial in `trials` pooled in 20 ms bins, as a chart
/// at `path`. Nothing is written when no trial has a prediction.
pub fn prediction_error_chart(path: &Path, method: &str, trials: &[&TrialRecord]) -> Result<()> {
    let mut bins: Vec<Vec<f64>> = Vec::new();
    for p in trials
        .iter()
        .filter_map(|t| t.platform.as_ref())
        .flat_map(|r| &r.prediction_errors)
    {
        if !(p.before_catch.is_finite() && p.horizontal.is_finite() && p.before_catch >= 0.0) {
            continue;
        }
        let k = (p.before_catch / BIN) as usize;
        if bins.len() <= k {
            bins.resize(k + 1, Vec::new());
        }
        bins[k].push(1e3 * p.horizontal);
    }
    let quantile = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize]
    };
    let (mut median, mut p90) = (Vec::new(), Vec::new());
    for (k, bin) in bins.iter_mut().enumerate() {
        if bin.is_empty() {
            continue;
        }
        let t = -(k as f64 + 0.5) * BIN;
        median.push((t, quantile(bin, 0.5)));
        p90.push((t, quantile(bin, 0.9)));
    }
    if median.is_empty() {
        return Ok(());
    }
    median.reverse();
    p90.reverse();
    line_chart(
        path,
        &ChartSpec {
            title: &format!("{method}: predicted vs true intercept (adaptive catch)"),
            x_label: "time relative to the catch (s)",
            y_label: "horizontal intercept error (mm)",
            log_y: false,
        },
        &[
            Series {
                name: "median".into(),
                points: median,
            },
            Series {
                name: "90th percentile".into(),
                points: p90,
            },
        ],
    )
}

/// The cup point of every frame of a robot trajectory, top view (x, y), m.
fn cup_top_view(panda: &Panda, ball: Ball, trajectory: &Trajectory) -> Result<Vec<(f64, f64)>> {
    let tool = cup_tool(panda, ball);
    Ok(arm_joints(trajectory)?
        .iter()
        .map(|q| {
            let p = (panda.forward_kinematics(q) * tool).translation.vector;
            (p.x, p.y)
        })
        .collect())
}

/// Top view of one trial over the time `window` (s): the cup point executed open loop
/// (`open_loop`, the same task's open-loop trial), as the adaptive catch planned it and as
/// it was executed, and the ball's centre, as a chart at `path`.
pub fn palm_path_chart(
    path: &Path,
    title: &str,
    ball: Ball,
    adaptive: &TrialRecord,
    open_loop: Option<&TrialRecord>,
    window: (f64, f64),
) -> Result<()> {
    let panda = Panda::shipped()?;
    let mut series = Vec::new();
    let (from, to) = window;
    let window = |t: &Trajectory, points: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
        points
            .into_iter()
            .enumerate()
            .filter(|(i, _)| (from..=to).contains(&(*i as f64 * t.dt)))
            .map(|(_, p)| p)
            .collect()
    };
    if let Some(executed) = open_loop.and_then(|t| t.executed.as_ref()) {
        series.push(Series {
            name: "cup, open loop (executed)".into(),
            points: window(executed, cup_top_view(panda, ball, executed)?),
        });
    }
    if let Some(commanded) = &adaptive.commanded {
        series.push(Series {
            name: "cup, adaptive catch (planned)".into(),
            points: window(commanded, cup_top_view(panda, ball, commanded)?),
        });
    }
    if let Some(executed) = &adaptive.executed {
        series.push(Series {
            name: "cup, adaptive catch (executed)".into(),
            points: window(executed, cup_top_view(panda, ball, executed)?),
        });
        let ball_path: Vec<(f64, f64)> = (0..executed.steps())
            .map(|i| {
                let f = executed.frame(i);
                (f[9] as f64, f[10] as f64)
            })
            .collect();
        series.push(Series {
            name: "ball centre".into(),
            points: window(executed, ball_path),
        });
    }
    if series.iter().all(|s| s.points.is_empty()) {
        return Ok(());
    }
    line_chart(
        path,
        &ChartSpec {
            title,
            x_label: "x in panda_link0 (m)",
            y_label: "y in panda_link0 (m)",
            log_y: false,
        },
        &series,
    )
}
