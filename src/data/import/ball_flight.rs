//! The ball's path through a recording: held in the hand, then in free flight through the
//! EKF tracker (`platform::ball_tracker`), then held again.
//!
//! - **Held or flying.** Each detection is expressed in the hand's frame
//!   ([`hand_frame`]). While held, that offset is nearly constant; the reference is its
//!   median over the detections within [`REFERENCE_WINDOW`] s. A detection's separation
//!   is its height above the reference carried by the hand, as a median over five
//!   detections (height, because a camera in front of the person has its depth noise
//!   mostly horizontal). A flight is a run of detections more than [`LEAVE_DISTANCE`]
//!   above for at least [`MIN_FLIGHT`] s, extended on both sides while they are more
//!   than [`RETURN_DISTANCE`] above (the first and last frames off the palm).
//! - **In flight** the run's detections go through a fresh EKF (gravity along the world's
//!   -z). The filter's last estimate carried back and forth along the flight model gives
//!   the ball at every time of the flight: for a ballistic model whose process noise is
//!   small, that is the fixed-interval smoother's answer, up to that noise.
//! - The flight is then extended over the neighbouring detections that lie nearer its
//!   path than where the palm holds the ball: the ball left the palm before it rose
//!   visibly above it.
//! - **Held**, the ball moves with the wrist: its position is the hand frame carrying the
//!   held reference offset (the median, so the detections' noise averages out),
//!   interpolated in time (gaps as in `resample`).

use glam::DVec3;
use nalgebra::{Point3, Vector3};

use super::arm_points::{hand_frame, ArmPoints};
use super::resample::{FrameSeries, Sample};
use crate::error::Result;
use crate::platform::ball_tracker::{BallTracker, TrackerConfig, UpdateOutcome};
use crate::platform::camera::Detection;

/// Detections this far above the held reference are off the palm, m.
pub const LEAVE_DISTANCE: f64 = 0.02;
/// A flight's ends: the first and last detections this far above the reference, m.
pub const RETURN_DISTANCE: f64 = 0.015;
/// Shortest run above [`LEAVE_DISTANCE`], s (the slowest toss here is in the air for 0.3
/// s, but the hand follows the ball up for a part of it).
pub const MIN_FLIGHT: f64 = 0.08;
/// Half-width of the window of the held reference, s.
pub const REFERENCE_WINDOW: f64 = 1.25;

/// One ball detection on the world clock: its centre in the world frame and the
/// measurement the tracker fuses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldDetection {
    pub time: f64,
    pub center: DVec3,
    /// Pixel and front-surface depth, as the camera saw it.
    pub pixel: [f64; 2],
    pub depth: f64,
}

/// One flight, found and smoothed.
#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    /// First detection off the palm, s.
    pub release: f64,
    /// Last detection off the palm, s.
    pub catch: f64,
    /// The tracker's final estimate (world frame), from which the path is computed.
    pub estimate: crate::platform::ball_tracker::BallEstimate,
    /// Detections fused and rejected by the tracker's gate.
    pub fused: usize,
    pub rejected: usize,
    /// RMS distance of the fused detections from the smoothed path, m.
    pub residual_rms: f64,
}

impl Flight {
    /// Position and velocity at `t` (world frame) along the smoothed path.
    pub fn state(&self, config: &TrackerConfig, t: f64) -> (DVec3, DVec3) {
        let (p, v) = config.flight.propagate(
            self.estimate.position,
            self.estimate.velocity,
            t - self.estimate.time,
        );
        (DVec3::new(p.x, p.y, p.z), DVec3::new(v.x, v.y, v.z))
    }
}

/// The ball's path through a recording.
#[derive(Clone, Debug)]
pub struct BallPath {
    pub flights: Vec<Flight>,
    /// Start times of runs off the palm that the tracker did not confirm as free flight
    /// (the ball moved in the hand, or the hand tracking jumped).
    pub unconfirmed: Vec<f64>,
    /// Held detections' offsets in the hand frame, per detection time.
    held: FrameSeries<DVec3>,
    config: TrackerConfig,
}

fn component_median(values: &mut [DVec3]) -> DVec3 {
    let axis = |f: fn(&DVec3) -> f64| {
        let mut v: Vec<f64> = values.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    DVec3::new(axis(|p| p.x), axis(|p| p.y), axis(|p| p.z))
}

impl BallPath {
    /// Finds the flights among `detections` (time order) with the hand from `arm` (world
    /// frame, per camera frame) and smooths each through a tracker made from `config`.
    pub fn track(
        arm: &FrameSeries<ArmPoints>,
        detections: &[WorldDetection],
        config: &TrackerConfig,
    ) -> Result<BallPath> {
        // Each detection's offset in the hand frame (None where the hand is not known).
        let offsets: Vec<Option<DVec3>> = detections
            .iter()
            .map(|d| {
                let (o, r) = hand_frame_at(arm, d.time)?;
                Some(r.transpose() * (d.center - o))
            })
            .collect();
        // How far each detection is above where the held ball would be, smoothed by a
        // median over five detections (the camera's depth noise is mostly horizontal for a
        // camera in front of the person, so height is the quiet direction).
        let references: Vec<Option<DVec3>> = (0..detections.len())
            .map(|k| {
                offsets[k]?;
                // Detections come in time order: the window is one slice.
                let t = detections[k].time;
                let from = detections.partition_point(|d| d.time < t - REFERENCE_WINDOW);
                let to = detections.partition_point(|d| d.time <= t + REFERENCE_WINDOW);
                let mut near: Vec<DVec3> = offsets[from..to].iter().flatten().copied().collect();
                Some(component_median(&mut near))
            })
            .collect();
        let raw: Vec<Option<f64>> = (0..detections.len())
            .map(|k| {
                let (own, reference) = (offsets[k]?, references[k]?);
                let (_, rotation) = hand_frame_at(arm, detections[k].time)?;
                Some((rotation * (own - reference)).z)
            })
            .collect();
        let separation: Vec<Option<f64>> = (0..raw.len())
            .map(|k| {
                raw[k]?;
                let mut near: Vec<f64> = raw[k.saturating_sub(2)..(k + 3).min(raw.len())]
                    .iter()
                    .flatten()
                    .copied()
                    .collect();
                near.sort_by(f64::total_cmp);
                Some(near[near.len() / 2])
            })
            .collect();
        let off = |k: usize, limit: f64| separation[k].is_some_and(|s| s > limit);
        let mut flights = Vec::new();
        let mut unconfirmed = Vec::new();
        let mut in_flight = vec![false; detections.len()];
        let mut k = 0;
        while k < detections.len() {
            if !off(k, LEAVE_DISTANCE) {
                k += 1;
                continue;
            }
            let mut end = k;
            while end + 1 < detections.len() && off(end + 1, LEAVE_DISTANCE) {
                end += 1;
            }
            let mut first = k;
            while first > 0 && off(first - 1, RETURN_DISTANCE) {
                first -= 1;
            }
            let mut last = end;
            while last + 1 < detections.len() && off(last + 1, RETURN_DISTANCE) {
                last += 1;
            }
            let long_enough = detections[end].time - detections[k].time >= MIN_FLIGHT;
            let smoothed = if long_enough {
                smooth(&detections[first..=last], config)?
            } else {
                None
            };
            if long_enough && smoothed.is_none() {
                unconfirmed.push(detections[first].time);
            }
            if let Some(mut flight) = smoothed {
                // The ball was on this path before it rose RETURN_DISTANCE above the palm
                // and after it came back down to it: extend the flight over the
                // detections next to it that lie nearer its path than the palm's.
                let on_path = |j: usize| {
                    let d = &detections[j];
                    let to_path = (flight.state(config, d.time).0 - d.center).length();
                    let held = references[j]
                        .zip(hand_frame_at(arm, d.time))
                        .map(|(r, (o, rot))| (o + rot * r - d.center).length());
                    held.is_some_and(|h| to_path < h)
                };
                while first > 0 && !in_flight[first - 1] && on_path(first - 1) {
                    first -= 1;
                }
                while last + 1 < detections.len() && on_path(last + 1) {
                    last += 1;
                }
                flight.release = detections[first].time;
                flight.catch = detections[last].time;
                flights.push(flight);
                in_flight[first..=last].iter_mut().for_each(|f| *f = true);
            }
            k = last + 1;
        }
        let held = FrameSeries::new(
            detections.iter().map(|d| d.time).collect(),
            references
                .iter()
                .zip(&in_flight)
                .map(|(o, f)| if *f { None } else { *o })
                .collect(),
        );
        Ok(BallPath {
            flights,
            unconfirmed,
            held,
            config: config.clone(),
        })
    }

    /// The flight that `t` lies in, if any. The ball left the palm between the last
    /// detection on it and the flight's first, so the flight's path covers one camera
    /// period before its first detection and after its last.
    pub fn flight_at(&self, t: f64) -> Option<&Flight> {
        let margin = self.held.period;
        self.flights
            .iter()
            .find(|f| (f.release - margin..=f.catch + margin).contains(&t))
    }

    /// The ball at `t` (world frame), given the arm at `t`: on the flight's path, or
    /// carried by the hand; None where neither is known.
    pub fn at(&self, t: f64, arm: &ArmPoints) -> Option<DVec3> {
        if let Some(f) = self.flight_at(t) {
            return Some(f.state(&self.config, t).0);
        }
        let Sample::Value { value, .. } = self.held.at(t) else {
            return None;
        };
        let (origin, rotation) = hand_frame(arm)?;
        Some(origin + rotation * value)
    }
}

/// The hand frame at `t`, where the arm is known.
fn hand_frame_at(arm: &FrameSeries<ArmPoints>, t: f64) -> Option<(DVec3, glam::DMat3)> {
    match arm.at(t) {
        Sample::Value { value, .. } => hand_frame(&value),
        _ => None,
    }
}

/// Runs one flight's detections through a fresh tracker and measures the fit; None when
/// the tracker does not confirm free flight.
fn smooth(detections: &[WorldDetection], config: &TrackerConfig) -> Result<Option<Flight>> {
    let mut tracker = BallTracker::new(config.clone());
    let mut fused = Vec::new();
    for d in detections {
        let outcome = tracker.update(&Detection {
            captured_at: d.time,
            available_at: d.time,
            pixel: d.pixel,
            depth: d.depth,
            confidence: 1.0,
        })?;
        match outcome {
            UpdateOutcome::Accepted | UpdateOutcome::Started => fused.push(*d),
            // A restart drops what came before it: the flight starts again here.
            UpdateOutcome::Restarted => fused = vec![*d],
            UpdateOutcome::Rejected => {}
        }
    }
    let (first, last) = (detections[0].time, detections[detections.len() - 1].time);
    let (Some(estimate), true) = (tracker.estimate().copied(), tracker.confirmed()) else {
        return Ok(None);
    };
    let flight = Flight {
        release: first,
        catch: last,
        estimate,
        fused: fused.len(),
        rejected: detections.len() - fused.len(),
        residual_rms: 0.0,
    };
    let sum: f64 = fused
        .iter()
        .map(|d| (flight.state(config, d.time).0 - d.center).length_squared())
        .sum();
    Ok(Some(Flight {
        residual_rms: (sum / fused.len() as f64).sqrt(),
        ..flight
    }))
}

/// A detection as the tracker needs it: the centre from a pixel and front-surface depth
/// of a ball of `radius` (camera frame), `ray` the pixel's ray scaled to z = 1.
pub fn center_from_surface(ray: Vector3<f64>, depth: f64, radius: f64) -> Point3<f64> {
    // The front surface lies `radius` before the centre along the ray: with the centre at
    // z = c, range = c |ray| and depth = c - radius / |ray| (as platform::camera models it).
    Point3::from(ray * (depth + radius / ray.norm()))
}
