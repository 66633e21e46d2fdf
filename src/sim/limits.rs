//! The Panda's joint-space limits and a check of robot trajectories against them.
//!
//! Values from Franka's datasheet / "Robot and interface specifications"
//! (<https://frankaemika.github.io/docs/control_parameters.html>): what libfranka's
//! 1 kHz controller refuses when a commanded joint signal exceeds them. Torque is the
//! inverse dynamics of the commanded motion ([`Panda::inverse_dynamics`]) with the ball
//! counted as resting in the palm throughout, an upper bound during the flight; torque
//! rate is its difference quotient at 1 kHz. The arm is at rest before the first command
//! and holds the last one, so a trajectory that starts or ends moving makes a velocity
//! step there, which the check counts as the acceleration (and an acceleration step as
//! the jerk) of a one-tick step.

use super::checked_commands::CheckedCommands;
use super::hand::capture_center;
use super::interpolate::ControlSamples;
use super::panda::{Panda, DOF};
use crate::data::channels::ROBOT_CHANNELS;
use crate::data::Trajectory;
use crate::error::Result;
use crate::task::Ball;
use std::fmt;

pub use crate::task::panda_limits::{
    DDDQ_MAX, DDQ_MAX, DQ_MAX, Q_MAX, Q_MIN, TAU_MAX, TAU_RATE_MAX,
};

/// Which limit a violation breaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LimitKind {
    /// Joint angle outside [q_min, q_max].
    Position,
    /// |joint speed| above dq_max.
    Velocity,
    /// |joint acceleration| above ddq_max.
    Acceleration,
    /// |joint jerk| above dddq_max.
    Jerk,
    /// |joint torque| the motion needs above tau_max.
    Torque,
    /// |rate of change of that torque| above 1000 Nm/s.
    TorqueRate,
}

impl LimitKind {
    /// All kinds, in report order.
    pub const ALL: [LimitKind; 6] = [
        LimitKind::Position,
        LimitKind::Velocity,
        LimitKind::Acceleration,
        LimitKind::Jerk,
        LimitKind::Torque,
        LimitKind::TorqueRate,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            LimitKind::Position => "position",
            LimitKind::Velocity => "velocity",
            LimitKind::Acceleration => "acceleration",
            LimitKind::Jerk => "jerk",
            LimitKind::Torque => "torque",
            LimitKind::TorqueRate => "torque rate",
        }
    }

    /// Unit of the values of this kind.
    pub fn unit(self) -> &'static str {
        match self {
            LimitKind::Position => "rad",
            LimitKind::Velocity => "rad/s",
            LimitKind::Acceleration => "rad/s^2",
            LimitKind::Jerk => "rad/s^3",
            LimitKind::Torque => "Nm",
            LimitKind::TorqueRate => "Nm/s",
        }
    }

    /// The bound of joint `j` for a kind other than position.
    fn bound(self, j: usize) -> f64 {
        match self {
            LimitKind::Position => Q_MAX[j],
            LimitKind::Velocity => DQ_MAX[j],
            LimitKind::Acceleration => DDQ_MAX[j],
            LimitKind::Jerk => DDDQ_MAX[j],
            LimitKind::Torque => TAU_MAX[j],
            LimitKind::TorqueRate => TAU_RATE_MAX[j],
        }
    }
}

/// One stretch of time during which one joint exceeds one limit.
#[derive(Clone, Debug, PartialEq)]
pub struct LimitViolation {
    /// Joint index 0..7 (panda_joint1 is 0).
    pub joint: usize,
    /// Which limit.
    pub kind: LimitKind,
    /// Time of the first tick over the limit, s from the trajectory's start (where
    /// libfranka would abort).
    pub start: f64,
    /// Time of the worst value, s from the trajectory's start.
    pub time: f64,
    /// Duration of the stretch, s.
    pub duration: f64,
    /// The worst value (signed; for position the angle itself).
    pub value: f64,
    /// The limit it broke (the bound on the side it broke, for position).
    pub limit: f64,
}

impl fmt::Display for LimitViolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {} {:.4} {} at t = {:.3} s (limit {:.4} {}, from t = {:.3} s for {:.3} s)",
            ROBOT_CHANNELS[self.joint],
            self.kind.name(),
            self.value,
            self.kind.unit(),
            self.time,
            self.limit,
            self.kind.unit(),
            self.start,
            self.duration
        )
    }
}

/// Every limit violation of a trajectory at the control rate, plus peak usage per kind.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LimitReport {
    /// Violations, ordered by joint, kind, then time.
    pub violations: Vec<LimitViolation>,
    /// Largest |value| / limit over all joints, per kind in [`LimitKind::ALL`] order
    /// (position: how far into its range, 1.0 = at a bound).
    pub peak_ratio: [f64; 6],
    /// Largest |value| / limit per kind ([`LimitKind::ALL`] order) and joint.
    pub peak_ratio_per_joint: [[f64; DOF]; 6],
}

impl LimitReport {
    /// True when no limit is exceeded.
    pub fn ok(&self) -> bool {
        self.violations.is_empty()
    }

    /// Number of violations of one kind.
    pub fn count(&self, kind: LimitKind) -> usize {
        self.violations.iter().filter(|v| v.kind == kind).count()
    }

    /// The violation that starts first: where a 1 kHz controller would abort.
    pub fn first(&self) -> Option<&LimitViolation> {
        self.violations
            .iter()
            .min_by(|a, b| a.start.total_cmp(&b.start))
    }

    /// Peak use of one kind of limit, over all joints.
    pub fn peak(&self, kind: LimitKind) -> f64 {
        self.peak_ratio[kind_index(kind)]
    }
}

fn kind_index(kind: LimitKind) -> usize {
    LimitKind::ALL.iter().position(|k| *k == kind).unwrap_or(0)
}

impl fmt::Display for LimitReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "peak use of limits:")?;
        for (k, kind) in LimitKind::ALL.iter().enumerate() {
            let sep = if k == 0 { "" } else { "," };
            write!(f, "{sep} {} {:.2}", kind.name(), self.peak_ratio[k])?;
        }
        if self.violations.is_empty() {
            return write!(f, "; no violations");
        }
        write!(f, "; {} violations:", self.violations.len())?;
        for v in &self.violations {
            write!(f, "\n  {v}")?;
        }
        Ok(())
    }
}

/// Checks a robot trajectory tossing `ball` against the Panda's position, velocity,
/// acceleration, jerk, torque and torque-rate limits after cubic interpolation to 1 kHz.
pub fn check(traj: &Trajectory, ball: Ball) -> Result<LimitReport> {
    CheckedCommands::new(traj, ball).map(CheckedCommands::into_report)
}

/// Joint torques (Nm) the commanded motion needs at every tick: the arm's inverse dynamics,
/// with `ball` resting in the palm throughout (an upper bound while it flies; switching
/// its 10-58 g on and off would make steps in the torque that no real contact makes).
pub fn joint_torques(panda: &Panda, s: &ControlSamples, ball: Ball) -> Vec<[f64; DOF]> {
    let payload = Some((ball.mass(), capture_center(ball)));
    (0..s.len())
        .map(|i| panda.inverse_dynamics(&s.q[i], &s.qd[i], &s.qdd[i], payload))
        .collect()
}

/// The limit check on already interpolated control samples.
pub fn check_samples(panda: &Panda, s: &ControlSamples, ball: Ball) -> LimitReport {
    check_samples_from(panda, s, ball, 0)
}

/// The limit check of the ticks from `first` on, as part of a motion already under way
/// (an online re-plan): the arm is at rest only before tick 0, so only a check from 0
/// sees the step from rest; the torque rate at `first` is taken from tick `first - 1`.
/// Violation times are on the whole motion's clock.
pub fn check_samples_from(
    panda: &Panda,
    s: &ControlSamples,
    ball: Ball,
    first: usize,
) -> LimitReport {
    let payload = Some((ball.mass(), capture_center(ball)));
    // Torques from one tick before `first`, for the torque rate at `first`.
    let from = first.saturating_sub(1).min(s.len());
    let torque: Vec<[f64; DOF]> = (from..s.len())
        .map(|i| panda.inverse_dynamics(&s.q[i], &s.qd[i], &s.qdd[i], payload))
        .collect();
    let torque_at = |i: usize| torque[i - from];
    let torque_rate = |i: usize| -> [f64; DOF] {
        let mut r = [0.0; DOF];
        if i > 0 {
            let (now, before) = (torque_at(i), torque_at(i - 1));
            for j in 0..DOF {
                r[j] = (now[j] - before[j]) / s.dt;
            }
        }
        r
    };
    // The arm is at rest before the first command and holds the last one afterwards: at
    // those two ticks a commanded velocity (acceleration) is a step from zero, which is an
    // acceleration (jerk) of value / dt, as libfranka's finite differences see it.
    let last = s.len().saturating_sub(1);
    let with_boundary_step = |derivative: f64, lower: f64, i: usize| -> f64 {
        let step = if (i == 0 && first == 0) || i == last {
            lower / s.dt
        } else {
            0.0
        };
        if step.abs() > derivative.abs() {
            step
        } else {
            derivative
        }
    };
    let mut report = LimitReport::default();
    for joint in 0..DOF {
        for (k, kind) in LimitKind::ALL.iter().enumerate() {
            // value(tick) -> (signed value, limit it is compared to, ratio of use)
            let eval = |i: usize| -> (f64, f64, f64) {
                let signed = |v: f64| (v, kind.bound(joint), v.abs() / kind.bound(joint));
                match kind {
                    LimitKind::Position => {
                        let q = s.q[i][joint];
                        let (lo, hi) = (Q_MIN[joint], Q_MAX[joint]);
                        let mid = 0.5 * (lo + hi);
                        let half = 0.5 * (hi - lo);
                        let bound = if q >= mid { hi } else { lo };
                        (q, bound, (q - mid).abs() / half)
                    }
                    LimitKind::Velocity => signed(s.qd[i][joint]),
                    LimitKind::Acceleration => {
                        signed(with_boundary_step(s.qdd[i][joint], s.qd[i][joint], i))
                    }
                    LimitKind::Jerk => {
                        signed(with_boundary_step(s.qddd[i][joint], s.qdd[i][joint], i))
                    }
                    LimitKind::Torque => signed(torque_at(i)[joint]),
                    LimitKind::TorqueRate => signed(torque_rate(i)[joint]),
                }
            };
            let mut run: Option<(usize, usize, f64)> = None; // (start, worst tick, worst ratio)
            for i in first.min(s.len())..=s.len() {
                let inside = i < s.len();
                let (_, _, ratio) = if inside { eval(i) } else { (0.0, 0.0, 0.0) };
                if inside {
                    report.peak_ratio[k] = report.peak_ratio[k].max(ratio);
                    let per = &mut report.peak_ratio_per_joint[k][joint];
                    *per = per.max(ratio);
                }
                // A tiny tolerance keeps values exactly at a limit (clamped data) legal.
                if inside && ratio > 1.0 + 1e-9 {
                    run = Some(match run {
                        None => (i, i, ratio),
                        Some((st, _, r)) if ratio > r => (st, i, ratio),
                        Some(x) => x,
                    });
                } else if let Some((start, worst, _)) = run.take() {
                    let (value, limit, _) = eval(worst);
                    let limit = if *kind == LimitKind::Position {
                        limit
                    } else {
                        limit.copysign(value)
                    };
                    report.violations.push(LimitViolation {
                        joint,
                        kind: *kind,
                        start: start as f64 * s.dt,
                        time: worst as f64 * s.dt,
                        duration: (i - start) as f64 * s.dt,
                        value,
                        limit,
                    });
                }
            }
        }
    }
    report
}

/// The first tick from `first` on at which the command breaks a limit, with the joint
/// and the kind (the earliest in [`LimitKind::ALL`] order at that tick), or None: the
/// same test as [`check_samples_from`], stopping at the first breach. An online planner
/// tries candidates with it, most of which break a limit early.
pub fn first_breach_from(
    panda: &Panda,
    s: &ControlSamples,
    ball: Ball,
    first: usize,
) -> Option<(usize, usize, LimitKind)> {
    let payload = Some((ball.mass(), capture_center(ball)));
    let last = s.len().checked_sub(1)?;
    let torque = |i: usize| panda.inverse_dynamics(&s.q[i], &s.qd[i], &s.qdd[i], payload);
    let mut previous = (first > 0 && first <= last).then(|| torque(first - 1));
    let over = |value: f64, bound: f64| value.abs() / bound > 1.0 + 1e-9;
    for i in first..=last {
        let tau = torque(i);
        // The steps from rest before tick 0 and to rest after the last tick.
        let boundary = (i == 0 && first == 0) || i == last;
        for joint in 0..DOF {
            let step = |derivative: f64, lower: f64| {
                let step = if boundary { lower / s.dt } else { 0.0 };
                if step.abs() > derivative.abs() {
                    step
                } else {
                    derivative
                }
            };
            let q = s.q[i][joint];
            let rate = previous.map_or(0.0, |p: [f64; DOF]| (tau[joint] - p[joint]) / s.dt);
            let breaches = [
                (
                    LimitKind::Position,
                    q < Q_MIN[joint] - 1e-9 * (Q_MAX[joint] - Q_MIN[joint]) * 0.5
                        || q > Q_MAX[joint] + 1e-9 * (Q_MAX[joint] - Q_MIN[joint]) * 0.5,
                ),
                (LimitKind::Velocity, over(s.qd[i][joint], DQ_MAX[joint])),
                (
                    LimitKind::Acceleration,
                    over(step(s.qdd[i][joint], s.qd[i][joint]), DDQ_MAX[joint]),
                ),
                (
                    LimitKind::Jerk,
                    over(step(s.qddd[i][joint], s.qdd[i][joint]), DDDQ_MAX[joint]),
                ),
                (LimitKind::Torque, over(tau[joint], TAU_MAX[joint])),
                (
                    LimitKind::TorqueRate,
                    i > 0 && over(rate, TAU_RATE_MAX[joint]),
                ),
            ];
            if let Some((kind, _)) = breaches.iter().find(|(_, b)| *b) {
                return Some((i, joint, *kind));
            }
        }
        previous = Some(tau);
    }
    None
}
