//! The platform around one episode: the camera sees the ball from the commanded release
//! on, the tracker fuses each detection when it arrives (after the camera's latency), and
//! the catch planner re-plans the rest of the command after each fused detection.

use super::ball_tracker::{BallTracker, TrackerConfig, UpdateOutcome};
use super::calibration::HandEye;
use super::camera::{DepthCamera, Detection, Occluder};
use super::catch_planner::{CatchPlanner, CatchPlannerConfig, PlanOutcome, PlannerStats};
use crate::error::Result;
use crate::rng::Rng;
use crate::sim::interpolate::ControlSamples;
use crate::sim::{Ball, Panda};
use nalgebra::{Isometry3, Point3};
use std::collections::VecDeque;

/// The hand as the camera sees it: a sphere of this radius, m (the SoftHand's palm is
/// about 9 cm across) ...
pub const HAND_OCCLUDER_RADIUS: f64 = 0.045;
/// ... centred this far behind the palm surface, along its normal, m: a ball lying on
/// the open palm is in front of the hand, and the hand hides it only from a camera
/// looking at the back of the hand.
pub const HAND_OCCLUDER_DEPTH: f64 = 0.035;

/// The platform's settings, the same for every method.
#[derive(Clone, Debug)]
pub struct AdaptiveCatch {
    /// The camera (its calibration included).
    pub camera: DepthCamera,
    /// The planner's settings.
    pub planner: CatchPlannerConfig,
    /// Seed of the camera's noise (the same seed gives the same episode).
    pub seed: u64,
}

impl AdaptiveCatch {
    /// The simulated bench: a D435i at the shipped calibration ([`HandEye::bench`]), the
    /// planner's defaults, camera noise from `seed`.
    pub fn bench(seed: u64) -> Result<AdaptiveCatch> {
        Ok(AdaptiveCatch {
            camera: DepthCamera::d435i(HandEye::bench()?),
            planner: CatchPlannerConfig::default(),
            seed,
        })
    }
}

/// One prediction of the catch against what the ball really did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PredictionError {
    /// How long before the catch the prediction was made, s (the catch: when the hand
    /// grasped the ball; for a ball not caught, when it really crossed the last
    /// prediction's height).
    pub before_catch: f64,
    /// Horizontal distance between the predicted crossing of the cup's height and the
    /// ball's true crossing of that height, m (the planner corrects the horizontal miss;
    /// the vertical is met by the timing).
    pub horizontal: f64,
    /// Predicted minus true crossing time, s.
    pub time: f64,
}

/// The closed loop's record of one episode.
#[derive(Clone, Debug, Default)]
pub struct PlatformRecord {
    /// Detections fused, rejected by the gate, and exposures without a detection.
    pub fused: usize,
    pub rejected: usize,
    pub missed: usize,
    /// Every prediction of the catch: (time of the update, predicted catch time,
    /// predicted ball centre at the catch).
    pub predictions: Vec<(f64, f64, Point3<f64>)>,
    /// The planner's counts and cost.
    pub planner: PlannerStats,
    /// Tick of the first committed plan.
    pub first_plan_tick: Option<usize>,
    /// Every prediction against the ball's true flight, in order.
    pub prediction_errors: Vec<PredictionError>,
}

/// The camera, tracker and planner of one episode.
pub struct ClosedLoop<'a> {
    camera: DepthCamera,
    radius: f64,
    tracker: BallTracker,
    planner: CatchPlanner<'a>,
    rng: Rng,
    /// Index of the next exposure on the camera clock (None before the release).
    next_exposure: Option<u64>,
    pending: VecDeque<Detection>,
    record: PlatformRecord,
    /// The true ball centre at every tick the loop ran, (t, centre).
    flight: Vec<(f64, Point3<f64>)>,
}

impl<'a> ClosedLoop<'a> {
    /// The loop for an episode tossing `ball` with the open-loop command `base`.
    pub fn new(
        panda: &'a Panda,
        ball: Ball,
        base: &ControlSamples,
        settings: &AdaptiveCatch,
    ) -> Self {
        ClosedLoop {
            camera: settings.camera.clone(),
            radius: ball.radius(),
            tracker: BallTracker::new(TrackerConfig::new(settings.camera.clone(), ball)),
            planner: CatchPlanner::new(panda, ball, base, settings.planner.clone()),
            rng: Rng::new(settings.seed),
            next_exposure: None,
            pending: VecDeque::new(),
            record: PlatformRecord::default(),
            flight: Vec::new(),
        }
    }

    /// One control tick `tick` (time `t`) after the release, with the true ball centre
    /// and the palm's pose (its z axis the palm normal): takes the exposure that is due, fuses the detections
    /// that have arrived, and re-plans `command`. Returns whether a plan was committed.
    pub fn tick(
        &mut self,
        tick: usize,
        t: f64,
        ball: &Point3<f64>,
        palm: &Isometry3<f64>,
        command: &mut ControlSamples,
    ) -> Result<bool> {
        self.flight.push((t, *ball));
        let period = 1.0 / self.camera.rate_hz;
        // The tracker starts at the commanded release: the first exposure after it.
        let n = *self.next_exposure.get_or_insert((t / period).ceil() as u64);
        if t + 0.5 * command.dt >= n as f64 * period {
            self.next_exposure = Some(n + 1);
            let hand = Occluder {
                center: palm * Point3::new(0.0, 0.0, -HAND_OCCLUDER_DEPTH),
                radius: HAND_OCCLUDER_RADIUS,
            };
            match self
                .camera
                .observe(t, ball, self.radius, &[hand], &mut self.rng)
            {
                Some(d) => self.pending.push_back(d),
                None => self.record.missed += 1,
            }
        }
        let mut planned = false;
        while self
            .pending
            .front()
            .is_some_and(|d| d.available_at <= t + 1e-9)
        {
            let Some(d) = self.pending.pop_front() else {
                break;
            };
            match self.tracker.update(&d)? {
                UpdateOutcome::Rejected => self.record.rejected += 1,
                _ => self.record.fused += 1,
            }
            let outcome = self.planner.update(tick, &self.tracker, command)?;
            // Each new prediction once (a finished planner keeps its last one).
            if let Some(i) = self.planner.last_intercept() {
                let fresh = (i.time, i.position);
                if self.record.predictions.last().map(|p| (p.1, p.2)) != Some(fresh) {
                    self.record.predictions.push((t, i.time, i.position));
                }
            }
            if let PlanOutcome::Planned { .. } = outcome {
                planned = true;
                self.record.first_plan_tick.get_or_insert(tick);
            }
        }
        Ok(planned)
    }

    /// The record, with the planner's statistics and every prediction's error against
    /// the flight the loop saw; `catch_time` is when the hand grasped the ball (None: not
    /// caught).
    pub fn finish(mut self, catch_time: Option<f64>) -> PlatformRecord {
        self.record.planner = self.planner.stats;
        let truths: Vec<(f64, Point3<f64>)> = self
            .record
            .predictions
            .iter()
            .map(|(_, _, p)| true_crossing(&self.flight, p.z))
            .collect();
        let reference = catch_time.or_else(|| truths.last().map(|t| t.0));
        if let Some(reference) = reference {
            self.record.prediction_errors = self
                .record
                .predictions
                .iter()
                .zip(&truths)
                .map(|((at, time, p), (true_time, truth))| PredictionError {
                    before_catch: reference - at,
                    horizontal: (p.xy() - truth.xy()).norm(),
                    time: time - true_time,
                })
                .collect();
        }
        self.record
    }
}

/// The ball's first descending crossing of height `z` in `flight` (linearly interpolated
/// between ticks), or its last recorded state when it never came down through `z` (it
/// was caught, or hit something, above it).
fn true_crossing(flight: &[(f64, Point3<f64>)], z: f64) -> (f64, Point3<f64>) {
    for pair in flight.windows(2) {
        let [(t0, p0), (t1, p1)] = [pair[0], pair[1]];
        if p0.z >= z && p1.z < z {
            let s = (p0.z - z) / (p0.z - p1.z);
            return (t0 + s * (t1 - t0), p0 + (p1 - p0) * s);
        }
    }
    flight
        .last()
        .copied()
        .unwrap_or((f64::NAN, Point3::new(f64::NAN, f64::NAN, f64::NAN)))
}
