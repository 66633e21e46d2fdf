//! The Panda's joint-space limits and a check of robot trajectories against them.
//!
//! Values from Franka's datasheet / "Robot and interface specifications"
//! (https://frankaemika.github.io/docs/control_parameters.html): what libfranka's
//! 1 kHz controller refuses when a commanded joint signal exceeds them.

use super::interpolate::{validate_robot, ControlSamples, CONTROL_RATE_HZ};
use super::panda::DOF;
use crate::data::channels::ROBOT_CHANNELS;
use crate::data::Trajectory;
use crate::error::Result;
use std::fmt;

/// Lowest joint angles, rad.
pub const Q_MIN: [f64; DOF] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Highest joint angles, rad (joint 4 never reaches 0).
pub const Q_MAX: [f64; DOF] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Largest joint speeds, rad/s.
pub const DQ_MAX: [f64; DOF] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Largest joint accelerations, rad/s^2.
pub const DDQ_MAX: [f64; DOF] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Largest joint jerks, rad/s^3.
pub const DDDQ_MAX: [f64; DOF] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];
/// Largest joint torques, Nm.
pub const TAU_MAX: [f64; DOF] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];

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
}

impl LimitKind {
    /// All kinds, in report order.
    pub const ALL: [LimitKind; 4] = [
        LimitKind::Position,
        LimitKind::Velocity,
        LimitKind::Acceleration,
        LimitKind::Jerk,
    ];

    /// Lower-case name with the unit of its values.
    pub fn name(self) -> &'static str {
        match self {
            LimitKind::Position => "position",
            LimitKind::Velocity => "velocity",
            LimitKind::Acceleration => "acceleration",
            LimitKind::Jerk => "jerk",
        }
    }

    /// Unit of the values of this kind.
    pub fn unit(self) -> &'static str {
        match self {
            LimitKind::Position => "rad",
            LimitKind::Velocity => "rad/s",
            LimitKind::Acceleration => "rad/s^2",
            LimitKind::Jerk => "rad/s^3",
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
            "{} {} {:.4} {} at t = {:.3} s (limit {:.4} {}, for {:.3} s)",
            ROBOT_CHANNELS[self.joint],
            self.kind.name(),
            self.value,
            self.kind.unit(),
            self.time,
            self.limit,
            self.kind.unit(),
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
    pub peak_ratio: [f64; 4],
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
}

impl fmt::Display for LimitReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "peak use of limits: position {:.2}, velocity {:.2}, acceleration {:.2}, jerk {:.2}",
            self.peak_ratio[0], self.peak_ratio[1], self.peak_ratio[2], self.peak_ratio[3]
        )?;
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

/// Checks a robot trajectory against the Panda's position, velocity, acceleration and
/// jerk limits after cubic interpolation to 1 kHz.
pub fn check(traj: &Trajectory) -> Result<LimitReport> {
    validate_robot(traj, "limits::check")?;
    let samples = ControlSamples::from_trajectory(traj, CONTROL_RATE_HZ)?;
    Ok(check_samples(&samples))
}

/// The limit check on already interpolated control samples.
pub fn check_samples(s: &ControlSamples) -> LimitReport {
    let mut report = LimitReport::default();
    for joint in 0..DOF {
        for (k, kind) in LimitKind::ALL.iter().enumerate() {
            // value(tick) -> (signed value, limit it is compared to, ratio of use)
            let eval = |i: usize| -> (f64, f64, f64) {
                match kind {
                    LimitKind::Position => {
                        let q = s.q[i][joint];
                        let (lo, hi) = (Q_MIN[joint], Q_MAX[joint]);
                        let mid = 0.5 * (lo + hi);
                        let half = 0.5 * (hi - lo);
                        let bound = if q >= mid { hi } else { lo };
                        (q, bound, (q - mid).abs() / half)
                    }
                    LimitKind::Velocity => {
                        let v = s.qd[i][joint];
                        (v, DQ_MAX[joint], v.abs() / DQ_MAX[joint])
                    }
                    LimitKind::Acceleration => {
                        let v = s.qdd[i][joint];
                        (v, DDQ_MAX[joint], v.abs() / DDQ_MAX[joint])
                    }
                    LimitKind::Jerk => {
                        let v = s.qddd[i][joint];
                        (v, DDDQ_MAX[joint], v.abs() / DDDQ_MAX[joint])
                    }
                }
            };
            let mut run: Option<(usize, usize, f64)> = None; // (start, worst tick, worst ratio)
            for i in 0..=s.len() {
                let inside = i < s.len();
                let (_, _, ratio) = if inside { eval(i) } else { (0.0, 0.0, 0.0) };
                if inside {
                    report.peak_ratio[k] = report.peak_ratio[k].max(ratio);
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

/// A trajectory slowed down uniformly (dt scaled by a factor >= 1) so that its velocity,
/// acceleration and jerk stay within the limits, with angles clamped into the position
/// limits; returns it with the factor used. Time scaling by k divides velocity by k,
/// acceleration by k^2 and jerk by k^3.
pub fn time_scale(traj: &Trajectory) -> Result<(Trajectory, f64)> {
    validate_robot(traj, "limits::time_scale")?;
    let mut clamped = traj.clone();
    let dim = traj.dim();
    for frame in clamped.values.chunks_mut(dim) {
        for j in 0..DOF {
            frame[j] = frame[j].clamp(Q_MIN[j] as f32, Q_MAX[j] as f32);
        }
    }
    let report = check(&clamped)?;
    let [_, v, a, j] = report.peak_ratio;
    // 0.5 % margin so the slowed trajectory is inside, not on, the limits.
    let k = (v.max(a.sqrt()).max(j.cbrt()) * 1.005).max(1.0);
    clamped.dt *= k;
    Ok((clamped, k))
}
