//! One synthetic human toss-and-catch: plan the motion, solve the arm, observe it.
//!
//! The person holds the ball in the palm of the right hand in front of the body, makes a
//! minimum-jerk toss that arrives at the release point with the task's upward speed
//! (and the sideways speed that carries the ball `lateral_offset` over the flight), opens
//! the fingers around release, stops the hand after a short follow-through, moves it under the falling ball,
//! meets it moving partly with it, closes the fingers and brings hand and ball to rest.
//! After release the ball is ballistic (g = 9.81 m/s^2, no drag: at < 2.5 m/s drag on
//! either ball changes the flight by millimetres); before release and after the catch it
//! sits in the palm. Every timing and pose has person-to-person and trial-to-trial spread.

use glam::DVec3;
use std::f64::consts::{FRAC_PI_2, PI};

use super::anthropometry::Subject;
use super::arm::{Arm, ArmAngles};
use super::body_frame::shoulder_position;
use super::camera::{CameraFrame, CameraModel};
use super::min_jerk::{blend, MinJerk3, State3};
use crate::data::channels::{Embodiment, DT, HUMAN_DIM, STEPS};
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::task::TaskParams;

/// Standard gravity, m/s^2.
pub const GRAVITY: f64 = 9.81;

/// Plans drawn before giving up on a task (a plan fails when the arm cannot reach a pose
/// or the hand would cut through the ball in flight; almost every first plan succeeds).
const MAX_ATTEMPTS: usize = 64;

/// Times of the demonstration's events, s from the first frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DemoEvents {
    /// The toss movement starts.
    pub toss_start: f64,
    /// The ball leaves the hand.
    pub release: f64,
    /// The ball lands in the hand.
    pub catch: f64,
    /// Hand and ball are at rest again.
    pub settle: f64,
}

/// A generated demonstration with everything that was drawn to make it.
#[derive(Clone, Debug)]
pub struct HumanDemo {
    /// The observed 31-channel trajectory (camera frame, with tracker noise).
    pub trajectory: Trajectory,
    /// The person's segment lengths.
    pub subject: Subject,
    /// The camera placement the demonstration is observed through.
    pub camera: CameraFrame,
    /// When release and catch happen.
    pub events: DemoEvents,
    /// Gravity in the camera frame, m/s^2.
    pub gravity: DVec3,
}

/// Per-finger closure angles and timing.
#[derive(Clone, Copy, Debug)]
struct FingerPlan {
    mcp: [f64; 3],
    pip: [f64; 3],
    open: (f64, f64),
    close: (f64, f64),
}

impl FingerPlan {
    fn sample(rng: &mut Rng, release: f64, catch: f64, open_lead: f64, close_lead: f64) -> Self {
        let held_mcp = rng.range(0.7, 1.0);
        let held_pip = rng.range(0.9, 1.3);
        let open_start = release - open_lead + rng.gaussian(0.0, 0.005);
        let close_start = catch - close_lead + rng.gaussian(0.0, 0.005);
        Self {
            mcp: [
                held_mcp,
                rng.range(0.0, 0.2),
                held_mcp + rng.gaussian(0.0, 0.05),
            ],
            pip: [
                held_pip,
                rng.range(0.05, 0.25),
                held_pip + rng.gaussian(0.0, 0.05),
            ],
            open: (open_start, open_start + rng.range(0.08, 0.15)),
            close: (close_start, close_start + rng.range(0.08, 0.15)),
        }
    }

    /// (MCP, PIP) flexion at time `t`: held closed, opened around release, closed at catch.
    fn at(&self, t: f64) -> (f64, f64) {
        let o = blend(t, self.open.0, self.open.1);
        let c = blend(t, self.close.0, self.close.1);
        let f = |a: &[f64; 3]| a[0] + (a[1] - a[0]) * o + (a[2] - a[1]) * c;
        (f(&self.mcp), f(&self.pip))
    }
}

/// Small involuntary sway of the shoulder: a slow sinusoid per axis.
#[derive(Clone, Copy, Debug)]
struct Sway {
    amplitude: DVec3,
    frequency: DVec3,
    phase: DVec3,
}

impl Sway {
    fn sample(rng: &mut Rng) -> Self {
        let mut v =
            |lo: f64, hi: f64| DVec3::new(rng.range(lo, hi), rng.range(lo, hi), rng.range(lo, hi));
        Self {
            amplitude: v(0.0, 0.006),
            frequency: v(0.3, 0.9),
            phase: v(0.0, 2.0 * PI),
        }
    }

    fn at(&self, t: f64) -> DVec3 {
        let s = |a: f64, f: f64, p: f64| a * (2.0 * PI * f * t + p).sin();
        DVec3::new(
            s(self.amplitude.x, self.frequency.x, self.phase.x),
            s(self.amplitude.y, self.frequency.y, self.phase.y),
            s(self.amplitude.z, self.frequency.z, self.phase.z),
        )
    }
}

/// Everything drawn for one attempt at performing a task, in the body frame.
struct MotionPlan {
    shoulder: DVec3,
    sway: Sway,
    hold: DVec3,
    toss: MinJerk3,
    follow: MinJerk3,
    approach: MinJerk3,
    stop_time: f64,
    absorb: MinJerk3,
    rest: DVec3,
    release_pos: DVec3,
    release_vel: DVec3,
    events: DemoEvents,
    pitch_hold: f64,
    pitch_flick: f64,
    pitch_end: f64,
    index: FingerPlan,
    middle: FingerPlan,
}

impl MotionPlan {
    fn sample(task: &TaskParams, arm: &Arm, shoulder: DVec3, rng: &mut Rng) -> Self {
        let duration = (STEPS - 1) as f64 * DT;
        // Holding pose: upper arm a little forward of vertical, elbow near a right angle,
        // hand in front of the body and slightly towards the midline (+y for a right arm).
        let pitch_hold = FRAC_PI_2 + rng.gaussian(0.0, 0.05).clamp(-0.12, 0.12);
        let shoulder_flex = rng.range(0.15, 0.45);
        let elbow = rng.range(1.3, 1.7);
        let hold_angles = ArmAngles {
            plane_azimuth: rng.range(0.0, 0.3),
            shoulder: shoulder_flex,
            elbow,
            wrist: pitch_hold - shoulder_flex - elbow,
            ..ArmAngles::default()
        };
        let (_, hold) = arm.keypoints(shoulder, &hold_angles);

        // Toss: a minimum-jerk movement from rest that arrives at the release point with
        // the ball's release velocity, decelerating faster than gravity so the ball lifts
        // off the opening hand. From rest, reaching the speed within the lift needs a
        // counter-movement (the hand dips first), as people do.
        let release =
            (task.release_phase * duration + rng.gaussian(0.0, 0.01)).clamp(0.3, 0.6 * duration);
        let toss_start = release - rng.range(0.30, 0.45);
        let release_pos = hold
            + DVec3::new(
                rng.gaussian(0.0, 0.005),
                rng.gaussian(0.0, 0.005),
                task.release_lift,
            );
        let catch_drop = rng.range(0.0, 0.05);
        let v = task.release_speed;
        let flight = (v + (v * v + 2.0 * GRAVITY * catch_drop).sqrt()) / GRAVITY;
        let forward_drift = rng.gaussian(0.0, 0.01);
        let release_vel = DVec3::new(forward_drift / flight, task.lateral_offset / flight, v);
        let release_acc = DVec3::new(0.0, 0.0, -GRAVITY * rng.range(2.5, 4.0));
        let released = State3 {
            pos: release_pos,
            vel: release_vel,
            acc: release_acc,
        };
        let toss = MinJerk3::new(toss_start, release, State3::rest(hold), released);

        // Catch: the hand meets the ball where it falls back to (a little below) the
        // release height, moving with a fraction of the ball's velocity to soften the catch,
        // then brings it to rest.
        let catch = release + flight;
        let catch_pos = release_pos
            + release_vel * flight
            + DVec3::new(0.0, 0.0, -0.5 * GRAVITY * flight * flight);
        let ball_at_catch = release_vel + DVec3::new(0.0, 0.0, -GRAVITY * flight);
        let hand_at_catch = ball_at_catch * rng.range(0.15, 0.45);
        let caught = State3 {
            pos: catch_pos,
            vel: hand_at_catch,
            acc: DVec3::ZERO,
        };
        // Follow-through: the hand stops shortly after release, a little above the release
        // point (well below the ball's apex even for the slowest tosses, 1.1 m/s), then moves
        // under the ball.
        let stop_time = release + rng.range(0.10, 0.16);
        let stop =
            State3::rest(release_pos + release_vel * ((stop_time - release) * rng.range(0.1, 0.2)));
        let follow = MinJerk3::new(release, stop_time, released, stop);
        let approach = MinJerk3::new(stop_time, catch, stop, caught);
        let absorb_time = rng.range(0.15, 0.30);
        let rest = catch_pos + hand_at_catch * (0.5 * absorb_time);
        let absorb = MinJerk3::new(catch, catch + absorb_time, caught, State3::rest(rest));

        let open_lead = rng.range(0.02, 0.05);
        let close_lead = rng.range(0.0, 0.04);
        let index = FingerPlan::sample(rng, release, catch, open_lead, close_lead);
        let middle = FingerPlan::sample(rng, release, catch, open_lead, close_lead);
        Self {
            shoulder,
            sway: Sway::sample(rng),
            hold,
            toss,
            follow,
            approach,
            stop_time,
            absorb,
            rest,
            release_pos,
            release_vel,
            events: DemoEvents {
                toss_start,
                release,
                catch,
                settle: catch + absorb_time,
            },
            pitch_hold,
            pitch_flick: rng.range(-0.15, 0.05),
            pitch_end: pitch_hold + rng.gaussian(0.0, 0.05),
            index,
            middle,
        }
    }

    /// Centre of the ball held in the palm (where the hand carries it), body frame.
    fn hand_point(&self, t: f64) -> DVec3 {
        let e = &self.events;
        if t < e.toss_start {
            self.hold
        } else if t < e.release {
            self.toss.at(t).pos
        } else if t < self.stop_time {
            self.follow.at(t).pos
        } else if t < e.catch {
            self.approach.at(t).pos
        } else if t < e.settle {
            self.absorb.at(t).pos
        } else {
            self.rest
        }
    }

    /// Ball centre, body frame: in the palm, ballistic between release and catch.
    fn ball(&self, t: f64) -> DVec3 {
        let e = &self.events;
        if t >= e.release && t < e.catch {
            let s = t - e.release;
            self.release_pos + self.release_vel * s + DVec3::new(0.0, 0.0, -0.5 * GRAVITY * s * s)
        } else {
            self.hand_point(t)
        }
    }

    /// Absolute pitch of the hand: a small wrist flick during the toss, a new resting
    /// pitch after the catch.
    fn hand_pitch(&self, t: f64) -> f64 {
        let e = &self.events;
        let s = ((t - e.toss_start) / (e.release + 0.1 - e.toss_start)).clamp(0.0, 1.0);
        let flick = self.pitch_flick * (PI * s).sin().powi(2);
        self.pitch_hold + flick + (self.pitch_end - self.pitch_hold) * blend(t, e.catch, e.settle)
    }

    /// Whether the palm stays below the ball during the flight (checked every 5 ms).
    fn hand_clears_ball(&self) -> bool {
        let e = &self.events;
        let n = ((e.catch - e.release) / 0.005).ceil() as usize;
        (1..n).all(|k| {
            let t = e.release + (e.catch - e.release) * k as f64 / n as f64;
            self.ball(t).z >= self.hand_point(t).z
        })
    }

    /// Arm angles and the held-ball point for every frame, or `None` if a pose is out of
    /// reach or outside comfortable joint ranges.
    fn solve(&self, arm: &Arm) -> Option<Vec<(DVec3, ArmAngles)>> {
        (0..STEPS)
            .map(|k| {
                let t = k as f64 * DT;
                let shoulder = self.shoulder + self.sway.at(t);
                let mut angles = arm.solve(shoulder, self.hand_point(t), self.hand_pitch(t))?;
                let comfortable = (0.05..2.6).contains(&angles.elbow)
                    && (-0.6..2.4).contains(&angles.shoulder)
                    && (-1.2..1.2).contains(&angles.wrist);
                if !comfortable {
                    return None;
                }
                (angles.index_mcp, angles.index_pip) = self.index.at(t);
                (angles.middle_mcp, angles.middle_pip) = self.middle.at(t);
                Some((shoulder, angles))
            })
            .collect()
    }
}

/// Checks that `task` describes a toss the model can perform.
fn check_task(task: &TaskParams) -> Result<()> {
    let finite = [
        task.release_speed,
        task.release_lift,
        task.lateral_offset,
        task.release_phase,
    ]
    .iter()
    .all(|v| v.is_finite());
    if !finite
        || task.release_speed <= 0.0
        || !(0.0..1.0).contains(&task.release_phase)
        || task.release_lift < 0.0
    {
        return Err(Error::invalid(
            "human demo task",
            format!("need finite values, release_speed > 0, release_lift >= 0, release_phase in (0, 1); got {task:?}"),
        ));
    }
    let duration = (STEPS - 1) as f64 * DT;
    let flight = 2.0 * task.release_speed / GRAVITY;
    if task.release_phase * duration + flight + 0.35 > duration {
        return Err(Error::invalid(
            "human demo task",
            format!(
                "release at {:.2} s plus a {flight:.2} s flight and the catch do not fit in {duration:.2} s",
                task.release_phase * duration
            ),
        ));
    }
    Ok(())
}

/// Generates one demonstration of `task`, observed through a camera drawn from `camera`.
pub fn simulate_demo(task: &TaskParams, camera: &CameraModel, rng: &mut Rng) -> Result<HumanDemo> {
    check_task(task)?;
    let subject = Subject::sample(rng);
    let arm = Arm {
        subject,
        ball_radius: task.ball.radius(),
    };
    let shoulder = shoulder_position(subject.shoulder_height);
    let frame = CameraFrame::sample(camera, rng);
    for _ in 0..MAX_ATTEMPTS {
        let plan = MotionPlan::sample(task, &arm, shoulder, rng);
        if !plan.hand_clears_ball() {
            continue;
        }
        let Some(poses) = plan.solve(&arm) else {
            continue;
        };
        let mut values = Vec::with_capacity(STEPS * HUMAN_DIM);
        for (k, (shoulder, angles)) in poses.iter().enumerate() {
            let (keypoints, _) = arm.keypoints(*shoulder, angles);
            let res = camera.position_resolution;
            for p in keypoints {
                for c in frame.apply(p).to_array() {
                    let measured = c + rng.gaussian(0.0, camera.keypoint_noise);
                    values.push(CameraModel::quantize(measured, res) as f32);
                }
            }
            values.extend(
                angles
                    .channels()
                    .iter()
                    .map(|&a| CameraModel::quantize(a, camera.angle_resolution) as f32),
            );
            for c in frame.apply(plan.ball(k as f64 * DT)).to_array() {
                let measured = c + rng.gaussian(0.0, camera.ball_noise);
                values.push(CameraModel::quantize(measured, res) as f32);
            }
        }
        return Ok(HumanDemo {
            trajectory: Trajectory::new(Embodiment::Human, DT, values)?,
            subject,
            camera: frame,
            events: plan.events,
            gravity: frame.rotate(DVec3::new(0.0, 0.0, -GRAVITY)),
        });
    }
    Err(Error::invalid(
        "human demo",
        format!("no feasible motion for {task:?} in {MAX_ATTEMPTS} attempts (arm too short for the lift?)"),
    ))
}
