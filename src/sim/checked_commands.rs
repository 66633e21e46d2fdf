//! A trajectory's 1 kHz commands with their limit check, made once and shared.
//!
//! The evaluation runs every trajectory several ways (open loop, through the rate
//! limiter, with the adaptive catch). Interpolating it to 1 kHz and checking the result is
//! the same work for each, so the harness makes both once per trajectory and every
//! episode of the trajectory starts from them (see [`super::Episode::run_checked`]).

use super::interpolate::{validate_robot, ControlSamples, CONTROL_RATE_HZ};
use super::limits::{check_samples, LimitReport};
use super::panda::Panda;
use crate::data::Trajectory;
use crate::error::Result;
use crate::task::Ball;

/// The commands of one trajectory at [`CONTROL_RATE_HZ`] and their limit check when
/// tossing one ball (the shipped arm model).
#[derive(Clone, Debug)]
pub struct CheckedCommands {
    samples: ControlSamples,
    report: LimitReport,
    ball: Ball,
}

impl CheckedCommands {
    /// `traj` interpolated at [`CONTROL_RATE_HZ`] and checked for `ball` (what
    /// [`limits::check`](super::limits::check) returns is this report).
    pub fn new(traj: &Trajectory, ball: Ball) -> Result<CheckedCommands> {
        let samples = Self::samples_of(traj)?;
        let report = check_samples(Panda::shipped()?, &samples, ball);
        Ok(CheckedCommands {
            samples,
            report,
            ball,
        })
    }

    /// [`new`](Self::new) with the check already made: `report` must be
    /// `limits::check(traj, ball)` (the limit projection returns it with its trajectory).
    pub fn with_report(traj: &Trajectory, ball: Ball, report: LimitReport) -> Result<Self> {
        Ok(CheckedCommands {
            samples: Self::samples_of(traj)?,
            report,
            ball,
        })
    }

    /// The 1 kHz interpolation of a robot trajectory.
    fn samples_of(traj: &Trajectory) -> Result<ControlSamples> {
        validate_robot(traj, "limits::check")?;
        ControlSamples::from_trajectory(traj, CONTROL_RATE_HZ)
    }

    /// The 1 kHz commands.
    pub fn samples(&self) -> &ControlSamples {
        &self.samples
    }

    /// Their limit check.
    pub fn report(&self) -> &LimitReport {
        &self.report
    }

    /// The report alone.
    pub fn into_report(self) -> LimitReport {
        self.report
    }

    /// The ball the check was made for (the payload in the torques).
    pub fn ball(&self) -> Ball {
        self.ball
    }
}
