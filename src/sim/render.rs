//! A picture of an episode: the arm as stick figures at several times seen from the side
//! (x-z) and from the front (y-z), with the ball, and the ball height over time with the
//! release and catch marked. PNG through plotters' bitmap backend, written atomically.

use super::episode::EpisodeOutcome;
use super::panda::{Panda, DOF};
use crate::data::channels::ROBOT_BALL;
use crate::error::{Error, Result};
use crate::plot::{palette, render_atomic, text_available};
use plotters::prelude::*;
use std::path::Path;

/// Size of the picture, pixels.
pub const SIZE: (u32, u32) = (1200, 900);
/// How many arm poses are drawn (evenly spread from the first to the last frame, plus the
/// frames nearest release and catch).
pub const POSES: usize = 6;

fn draw_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::format(path, format!("drawing episode: {e}"))
}

/// Frames to draw: evenly spread, plus the release and catch frames.
fn pose_frames(outcome: &EpisodeOutcome) -> Vec<usize> {
    let steps = outcome.executed.steps();
    let dt = outcome.executed.dt;
    let mut frames: Vec<usize> = (0..POSES).map(|i| i * (steps - 1) / (POSES - 1)).collect();
    for t in [outcome.release_time, outcome.catch_time]
        .into_iter()
        .flatten()
    {
        frames.push(((t / dt).round() as usize).min(steps - 1));
    }
    frames.sort_unstable();
    frames.dedup();
    frames
}

/// Renders `outcome` (run with `panda`) to the PNG file `path`.
pub fn render_episode(path: &Path, panda: &Panda, outcome: &EpisodeOutcome) -> Result<()> {
    let traj = &outcome.executed;
    if traj.steps() < 2 || outcome.ball_height.is_empty() {
        return Err(Error::invalid(
            "render_episode",
            "the outcome has no recorded frames",
        ));
    }
    // Link origins (base, joints, flange, palm) per drawn frame, and the ball track.
    let frames = pose_frames(outcome);
    let sticks: Vec<Vec<[f64; 3]>> = frames
        .iter()
        .map(|&k| {
            let f = traj.frame(k);
            let q: [f64; DOF] = std::array::from_fn(|j| f[j] as f64);
            panda
                .frames(&q)
                .iter()
                .map(|p| {
                    let v = p.translation.vector;
                    [v.x, v.y, v.z]
                })
                .collect()
        })
        .collect();
    let ball: Vec<[f64; 3]> = (0..traj.steps())
        .map(|k| {
            let f = traj.frame(k);
            [
                f[ROBOT_BALL.start] as f64,
                f[ROBOT_BALL.start + 1] as f64,
                f[ROBOT_BALL.start + 2] as f64,
            ]
        })
        .collect();
    let text = text_available();
    let title = format!(
        "{} ball: {}",
        outcome.ball.name(),
        match outcome.failure {
            None => "success".to_string(),
            Some(f) => format!("failed ({})", f.name()),
        }
    );
    render_atomic(path, |tmp| {
        let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
        let root = if text {
            root.titled(&title, ("sans-serif", 24))
                .map_err(|e| draw_err(path, e))?
        } else {
            root
        };
        let (top, bottom) = root.split_vertically(SIZE.1 * 3 / 5);
        let (side, front) = top.split_horizontally(SIZE.0 / 2);
        // Side view x-z and front view y-z, same scale.
        for (area, axis, name) in [(&side, 0usize, "x (m)"), (&front, 1usize, "y (m)")] {
            let range = if axis == 0 { -0.2..0.8 } else { -0.5..0.5 };
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(if text { 30 } else { 5 })
                .y_label_area_size(if text { 45 } else { 5 })
                .build_cartesian_2d(range, -0.05..0.9)
                .map_err(|e| draw_err(path, e))?;
            let mut mesh = chart.configure_mesh();
            if text {
                mesh.x_desc(name).y_desc("z (m)");
            } else {
                mesh.x_labels(0).y_labels(0);
            }
            mesh.draw().map_err(|e| draw_err(path, e))?;
            // The table top.
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(-1.0, 0.0), (1.0, 0.0)],
                    BLACK.stroke_width(2),
                )))
                .map_err(|e| draw_err(path, e))?;
            for (i, (stick, &k)) in sticks.iter().zip(&frames).enumerate() {
                let colour = palette(i);
                let pts: Vec<(f64, f64)> = stick.iter().map(|p| (p[axis], p[2])).collect();
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        pts.clone(),
                        colour.stroke_width(3),
                    )))
                    .map_err(|e| draw_err(path, e))?;
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| draw_err(path, e))?;
                let b = ball[k];
                chart
                    .draw_series(std::iter::once(Circle::new(
                        (b[axis], b[2]),
                        6,
                        colour.stroke_width(2),
                    )))
                    .map_err(|e| draw_err(path, e))?;
            }
            let track: Vec<(f64, f64)> = ball.iter().map(|p| (p[axis], p[2])).collect();
            chart
                .draw_series(std::iter::once(PathElement::new(
                    track,
                    RGBColor(120, 120, 120).stroke_width(1),
                )))
                .map_err(|e| draw_err(path, e))?;
        }
        // Ball height over time, release (green) and catch (red) marked.
        let t_end = outcome.sim_time;
        let (mut z0, mut z1) = (f64::MAX, f64::MIN);
        for &(_, z) in &outcome.ball_height {
            z0 = z0.min(z);
            z1 = z1.max(z);
        }
        let pad = 0.05 * (z1 - z0).max(0.01);
        let mut chart = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(if text { 30 } else { 5 })
            .y_label_area_size(if text { 55 } else { 5 })
            .build_cartesian_2d(0.0..t_end, (z0 - pad)..(z1 + pad))
            .map_err(|e| draw_err(path, e))?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("time (s)").y_desc("ball height (m)");
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| draw_err(path, e))?;
        chart
            .draw_series(LineSeries::new(
                outcome.ball_height.iter().copied(),
                palette(0).stroke_width(2),
            ))
            .map_err(|e| draw_err(path, e))?;
        for (t, colour) in [
            (outcome.release_time, RGBColor(44, 160, 44)),
            (outcome.catch_time, RGBColor(214, 39, 40)),
        ] {
            if let Some(t) = t {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(t, z0 - pad), (t, z1 + pad)],
                        colour.stroke_width(2),
                    )))
                    .map_err(|e| draw_err(path, e))?;
            }
        }
        root.present().map_err(|e| draw_err(path, e))?;
        Ok(())
    })
}
