//! How far demonstrations drift from the human model's structure: bone lengths against
//! the subject's, and the ball's flight against ballistic motion.
//!
//! Used on generated demonstrations (and, as the reference floor, on real ones: tracker
//! noise alone gives a few millimetres on both figures).
//!
//! - Bone length error: the subject's six bone lengths are taken from frame 0 (part of
//!   the prefix the generator was given); for every later evaluated frame, the absolute
//!   difference of each bone's length from that reference.
//! - Release and flight: the ball rests in the palm before release, so its distance from
//!   the palm point (mean of wrist, index MCP and middle MCP) stays near its holding value
//!   (the median over the first [`HOLD_FRAMES`] frames). The flight is the first run of at
//!   least [`MIN_FLIGHT_FRAMES`] consecutive frames in which that distance exceeds the
//!   holding value by more than [`SEPARATION`]; release is taken as the run's first frame
//!   (it lags the true release by the 1 to 3 frames the ball needs to clear the hand).
//! - Ballistic error: over the flight frames, the least-squares fit of
//!   `p0 + v0 s + (0, 0, -g s^2 / 2)` (g = 9.81 m/s^2, camera z up: tracker frames are
//!   gravity-aligned to within their ~2 degree tilt), and the RMS of the 3-D residuals.

use crate::data::channels::{Embodiment, HUMAN_BALL, HUMAN_KEYPOINTS};
use crate::data::human::GRAVITY;
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};

/// The six bones, as pairs of keypoint indices into [`HUMAN_KEYPOINTS`]: shoulder-elbow,
/// elbow-wrist, wrist-index MCP, wrist-middle MCP, index MCP-PIP, middle MCP-PIP.
pub const BONES: [(usize, usize); 6] = [(0, 1), (1, 2), (2, 3), (2, 4), (3, 5), (4, 6)];

/// Frames at the start over which the holding ball-to-palm distance is taken.
pub const HOLD_FRAMES: usize = 8;
/// Extra ball-to-palm distance that marks the ball as free of the hand, m.
pub const SEPARATION: f64 = 0.02;
/// Shortest run of separated frames accepted as a flight (5 frames = 0.1 s at 50 Hz).
pub const MIN_FLIGHT_FRAMES: usize = 5;
/// Frames at the start of a flight for the early-flight ballistic error (0.2 s at 50 Hz,
/// about the first half of the dataset's flights): separates a ball that leaves the hand
/// ballistically but is not caught from one that never moves like a thrown ball.
pub const EARLY_FLIGHT_FRAMES: usize = 10;

/// A demonstration whose bone error exceeds this anywhere counts as runaway, mm (twice
/// the largest error seen in the paper-scale real demos, 26 mm: tracker noise alone
/// does not reach it).
pub const RUNAWAY_BONE_ERROR_MM: f64 = 50.0;

/// Drift figures over a set of demonstrations (lengths in millimetres, times in seconds).
#[derive(Clone, Debug, PartialEq)]
pub struct DriftReport {
    /// Demonstrations evaluated.
    pub demos: usize,
    /// Mean |bone length - subject's| over bones, evaluated frames and demos, mm.
    pub bone_error_mean_mm: f64,
    /// 95th percentile of the per-frame, per-bone error, mm.
    pub bone_error_p95_mm: f64,
    /// Largest per-frame, per-bone error, mm.
    pub bone_error_max_mm: f64,
    /// Demonstrations with a bone error above [`RUNAWAY_BONE_ERROR_MM`] in some frame
    /// (a few runaway demos set the maximum, where the mean and p95 do not see them).
    pub runaway_demos: usize,
    /// Mean error of each bone (order of [`BONES`]), mm.
    pub bone_error_per_bone_mm: [f64; 6],
    /// Demonstrations in which a release and flight were detected.
    pub released: usize,
    /// Mean detected release time, s (NaN when none released).
    pub release_time_mean_s: f64,
    /// Standard deviation of the detected release time, s.
    pub release_time_std_s: f64,
    /// Mean over released demos of the ball's RMS deviation from the fitted ballistic arc, mm.
    pub ballistic_rms_mean_mm: f64,
    /// Largest per-demo ballistic RMS deviation, mm.
    pub ballistic_rms_max_mm: f64,
    /// Mean ballistic RMS deviation over the first [`EARLY_FLIGHT_FRAMES`] frames of each
    /// flight (the whole flight if shorter), mm.
    pub ballistic_early_rms_mean_mm: f64,
    /// Mean flight length, frames.
    pub flight_frames_mean: f64,
}

impl std::fmt::Display for DriftReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} demos: bone length error mean {:.2} mm, p95 {:.2} mm, max {:.2} mm; {} demo(s) above {RUNAWAY_BONE_ERROR_MM} mm",
            self.demos,
            self.bone_error_mean_mm,
            self.bone_error_p95_mm,
            self.bone_error_max_mm,
            self.runaway_demos
        )?;
        write!(f, "  per bone (mm):")?;
        for (b, e) in BONES.iter().zip(self.bone_error_per_bone_mm) {
            write!(
                f,
                " {}-{} {:.2}",
                HUMAN_KEYPOINTS[b.0], HUMAN_KEYPOINTS[b.1], e
            )?;
        }
        writeln!(f)?;
        write!(
            f,
            "  release detected in {}/{} (at {:.3} +- {:.3} s), flight {:.1} frames; ballistic RMS error mean {:.2} mm, max {:.2} mm; first {EARLY_FLIGHT_FRAMES} flight frames {:.2} mm",
            self.released,
            self.demos,
            self.release_time_mean_s,
            self.release_time_std_s,
            self.flight_frames_mean,
            self.ballistic_rms_mean_mm,
            self.ballistic_rms_max_mm,
            self.ballistic_early_rms_mean_mm
        )
    }
}

fn keypoint(frame: &[f32], k: usize) -> [f64; 3] {
    [
        frame[3 * k] as f64,
        frame[3 * k + 1] as f64,
        frame[3 * k + 2] as f64,
    ]
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The six bone lengths of one frame, m.
pub fn bone_lengths(frame: &[f32]) -> [f64; 6] {
    BONES.map(|(a, b)| distance(keypoint(frame, a), keypoint(frame, b)))
}

fn ball(frame: &[f32]) -> [f64; 3] {
    let b = HUMAN_BALL.start;
    [frame[b] as f64, frame[b + 1] as f64, frame[b + 2] as f64]
}

/// Palm point: mean of wrist, index MCP and middle MCP.
fn palm(frame: &[f32]) -> [f64; 3] {
    let (w, i, m) = (keypoint(frame, 2), keypoint(frame, 3), keypoint(frame, 4));
    [0, 1, 2].map(|c| (w[c] + i[c] + m[c]) / 3.0)
}

/// The detected flight of one demonstration: frames `start..end`.
pub fn detect_flight(demo: &Trajectory) -> Option<std::ops::Range<usize>> {
    let t = demo.steps();
    if t < HOLD_FRAMES + MIN_FLIGHT_FRAMES {
        return None;
    }
    let d: Vec<f64> = (0..t)
        .map(|k| distance(ball(demo.frame(k)), palm(demo.frame(k))))
        .collect();
    let mut hold = d[..HOLD_FRAMES].to_vec();
    hold.sort_by(f64::total_cmp);
    let held = hold[HOLD_FRAMES / 2];
    let free: Vec<bool> = d.iter().map(|&x| x > held + SEPARATION).collect();
    let mut k = 0;
    while k < t {
        if free[k] {
            let start = k;
            while k < t && free[k] {
                k += 1;
            }
            if k - start >= MIN_FLIGHT_FRAMES {
                return Some(start..k);
            }
        } else {
            k += 1;
        }
    }
    None
}

/// RMS distance (m) of the ball over `frames` from its least-squares ballistic arc with
/// gravity `-GRAVITY` along z.
pub fn ballistic_rms(demo: &Trajectory, frames: std::ops::Range<usize>) -> f64 {
    let n = frames.len() as f64;
    let times: Vec<f64> = frames
        .clone()
        .map(|k| (k - frames.start) as f64 * demo.dt)
        .collect();
    let s_mean = times.iter().sum::<f64>() / n;
    let s_var: f64 = times.iter().map(|s| (s - s_mean).powi(2)).sum();
    let mut sq = 0.0;
    for axis in 0..3 {
        // Remove the known gravity term, then fit p0 + v0 s (ordinary least squares).
        let y: Vec<f64> = frames
            .clone()
            .zip(&times)
            .map(|(k, s)| {
                let g = if axis == 2 {
                    -0.5 * GRAVITY * s * s
                } else {
                    0.0
                };
                ball(demo.frame(k))[axis] - g
            })
            .collect();
        let y_mean = y.iter().sum::<f64>() / n;
        let cov: f64 = times
            .iter()
            .zip(&y)
            .map(|(s, v)| (s - s_mean) * (v - y_mean))
            .sum();
        let v0 = if s_var > 0.0 { cov / s_var } else { 0.0 };
        sq += times
            .iter()
            .zip(&y)
            .map(|(s, v)| (v - (y_mean + v0 * (s - s_mean))).powi(2))
            .sum::<f64>();
    }
    (sq / n).sqrt()
}

/// Drift figures of `demos` (human trajectories), bone errors over frames
/// `from_frame..` (the generated part; frame 0 gives the reference lengths).
pub fn drift_report(demos: &[Trajectory], from_frame: usize) -> Result<DriftReport> {
    const OP: &str = "drift_report";
    if demos.is_empty() {
        return Err(Error::invalid(OP, "no demonstrations"));
    }
    let mut errors: Vec<f64> = Vec::new();
    let mut per_bone = [0.0f64; 6];
    let mut per_bone_n = 0usize;
    let mut releases = Vec::new();
    let mut rms = Vec::new();
    let mut early = Vec::new();
    let mut flight_frames = 0usize;
    let mut runaway_demos = 0usize;
    for (i, demo) in demos.iter().enumerate() {
        if demo.embodiment != Embodiment::Human {
            return Err(Error::invalid(
                OP,
                format!("demo {i} is a {} trajectory", demo.embodiment.name()),
            ));
        }
        if from_frame >= demo.steps() {
            return Err(Error::invalid(
                OP,
                format!(
                    "demo {i} has {} frames, none from frame {from_frame}",
                    demo.steps()
                ),
            ));
        }
        let reference = bone_lengths(demo.frame(0));
        let mut demo_max = 0.0f64;
        for k in from_frame..demo.steps() {
            let lengths = bone_lengths(demo.frame(k));
            for b in 0..6 {
                let e = (lengths[b] - reference[b]).abs() * 1e3;
                per_bone[b] += e;
                demo_max = demo_max.max(e);
                errors.push(e);
            }
            per_bone_n += 1;
        }
        if demo_max > RUNAWAY_BONE_ERROR_MM {
            runaway_demos += 1;
        }
        if let Some(flight) = detect_flight(demo) {
            releases.push(flight.start as f64 * demo.dt);
            flight_frames += flight.len();
            let head = flight.start..flight.end.min(flight.start + EARLY_FLIGHT_FRAMES);
            early.push(ballistic_rms(demo, head) * 1e3);
            rms.push(ballistic_rms(demo, flight) * 1e3);
        }
    }
    errors.sort_by(f64::total_cmp);
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let release_mean = mean(&releases);
    let release_std = if releases.is_empty() {
        f64::NAN
    } else {
        (releases
            .iter()
            .map(|r| (r - release_mean).powi(2))
            .sum::<f64>()
            / releases.len() as f64)
            .sqrt()
    };
    let p95 = errors[((errors.len() - 1) as f64 * 0.95).round() as usize];
    Ok(DriftReport {
        demos: demos.len(),
        bone_error_mean_mm: mean(&errors),
        bone_error_p95_mm: p95,
        bone_error_max_mm: *errors.last().unwrap_or(&f64::NAN),
        runaway_demos,
        bone_error_per_bone_mm: per_bone.map(|s| s / per_bone_n as f64),
        released: releases.len(),
        release_time_mean_s: release_mean,
        release_time_std_s: release_std,
        ballistic_rms_mean_mm: mean(&rms),
        ballistic_rms_max_mm: rms.iter().copied().fold(f64::NAN, f64::max),
        ballistic_early_rms_mean_mm: mean(&early),
        flight_frames_mean: if releases.is_empty() {
            f64::NAN
        } else {
            flight_frames as f64 / releases.len() as f64
        },
    })
}
