//! The task read off a human demonstration's ball channels: when and where the ball leaves
//! the hand, how fast it goes up, when and where it is caught.
//!
//! The ball is "in flight" while its distance from the palm centre (60 % of the way from
//! the wrist to the MCP midpoint) exceeds the held distance (median over the first 10
//! frames) by [`FLIGHT_MARGIN`]. A parabola with gravity g along -z (the camera frame is
//! gravity-aligned up to a small tilt) is fitted by least squares to the in-flight frames;
//! the release is the earliest frame before the flight run that still lies on it (within
//! [`ON_PARABOLA`]), since the ball separates gradually from a decelerating hand and the
//! distance test alone detects it late. The catch is the first frame after the run.

use crate::data::channels::HUMAN_BALL;
use crate::data::{Embodiment, Trajectory};
use crate::error::{Error, Result};
use nalgebra::Vector3;

/// Distance beyond the held ball-to-palm distance that counts as in flight, m.
pub const FLIGHT_MARGIN: f64 = 0.02;
/// Largest distance of an observed ball position from the fitted parabola, m.
pub const ON_PARABOLA: f64 = 0.006;
const GRAVITY: f64 = crate::sim::panda::GRAVITY;

/// Release and catch of a demonstration (camera frame, times from the first frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DemoTask {
    /// Ball centre in the first frame (held), m.
    pub hold_ball: Vector3<f64>,
    /// Frame of the release.
    pub release_frame: usize,
    /// Time of the release, s.
    pub release_time: f64,
    /// Ball centre at release, m.
    pub release_ball: Vector3<f64>,
    /// Ball velocity at release from the fitted parabola, m/s.
    pub release_velocity: Vector3<f64>,
    /// Frame of the catch.
    pub catch_frame: usize,
    /// Time of the catch, s.
    pub catch_time: f64,
    /// Ball centre at the catch, m.
    pub catch_ball: Vector3<f64>,
}

fn point(frame: &[f32], start: usize) -> Vector3<f64> {
    Vector3::new(
        frame[start] as f64,
        frame[start + 1] as f64,
        frame[start + 2] as f64,
    )
}

fn palm_centre(frame: &[f32]) -> Vector3<f64> {
    let wrist = point(frame, 6);
    let mcp = 0.5 * (point(frame, 9) + point(frame, 12));
    wrist + 0.6 * (mcp - wrist)
}

/// Reads release and catch off a human demonstration (see the module notes).
pub fn demo_task(demo: &Trajectory) -> Result<DemoTask> {
    if demo.embodiment != Embodiment::Human {
        return Err(Error::invalid("demo_task", "needs a human demonstration"));
    }
    let n = demo.steps();
    if n < 20 {
        return Err(Error::invalid(
            "demo_task",
            format!("{n} frames are too few"),
        ));
    }
    let ball: Vec<Vector3<f64>> = (0..n)
        .map(|t| point(demo.frame(t), HUMAN_BALL.start))
        .collect();
    let dist: Vec<f64> = (0..n)
        .map(|t| (ball[t] - palm_centre(demo.frame(t))).norm())
        .collect();
    let held = crate::eval::metrics::median(&dist[..10]).unwrap_or(dist[0]);
    // The longest run of in-flight frames.
    let (mut best, mut run_start) = ((0, 0), None);
    let flying_at: Vec<bool> = dist.iter().map(|d| *d > held + FLIGHT_MARGIN).collect();
    for t in 0..=n {
        let flying = flying_at.get(t).copied().unwrap_or(false);
        match (flying, run_start) {
            (true, None) => run_start = Some(t),
            (false, Some(s)) => {
                if t - s > best.1 - best.0 {
                    best = (s, t);
                }
                run_start = None;
            }
            _ => {}
        }
    }
    let (first, end) = best;
    if end - first < 3 || end >= n {
        return Err(Error::invalid(
            "demo_task",
            "no flight of the ball away from the hand followed by a catch",
        ));
    }
    // Least squares per axis of p(t) = a + b (t - t0) - (0, 0, g/2) (t - t0)^2.
    let t0 = first as f64 * demo.dt;
    let fit = |frames: std::ops::Range<usize>| -> (Vector3<f64>, Vector3<f64>) {
        let (mut s1, mut st, mut stt) = (0.0, 0.0, 0.0);
        let (mut sy, mut sty) = (Vector3::zeros(), Vector3::zeros());
        for k in frames {
            let tau = k as f64 * demo.dt - t0;
            let y = ball[k] + Vector3::new(0.0, 0.0, 0.5 * GRAVITY * tau * tau);
            s1 += 1.0;
            st += tau;
            stt += tau * tau;
            sy += y;
            sty += y * tau;
        }
        let det = s1 * stt - st * st;
        let b = (sty * s1 - sy * st) / det;
        let a = (sy - b * st) / s1;
        (a, b)
    };
    let (a, b) = fit(first..end);
    let on_fit = |k: usize| {
        let tau = k as f64 * demo.dt - t0;
        let p = a + b * tau - Vector3::new(0.0, 0.0, 0.5 * GRAVITY * tau * tau);
        (p - ball[k]).norm() < ON_PARABOLA
    };
    let mut release = first;
    while release > 0 && on_fit(release - 1) {
        release -= 1;
    }
    let tau_r = release as f64 * demo.dt - t0;
    Ok(DemoTask {
        hold_ball: ball[0],
        release_frame: release,
        release_time: release as f64 * demo.dt,
        release_ball: ball[release],
        release_velocity: b - Vector3::new(0.0, 0.0, GRAVITY * tau_r),
        catch_frame: end,
        catch_time: end as f64 * demo.dt,
        catch_ball: ball[end],
    })
}
