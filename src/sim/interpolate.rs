//! A robot trajectory taken from its frames to the control rate by cubic splines.

use super::panda::DOF;
use super::spline::CubicSpline;
use crate::data::channels::{Embodiment, ROBOT_DIM};
use crate::data::Trajectory;
use crate::error::{Error, Result};

/// Control rate of the simulated Panda, Hz (libfranka's 1 kHz).
pub const CONTROL_RATE_HZ: f64 = 1000.0;

/// Checks that `traj` is a finite 12-channel robot trajectory with at least two frames.
pub fn validate_robot(traj: &Trajectory, what: &str) -> Result<()> {
    if traj.embodiment != Embodiment::Robot {
        return Err(Error::invalid(
            what,
            format!(
                "expected a robot trajectory, got a {} one",
                traj.embodiment.name()
            ),
        ));
    }
    if !traj.values.len().is_multiple_of(ROBOT_DIM) || traj.values.len() / ROBOT_DIM < 2 {
        return Err(Error::shape(
            "robot trajectory",
            format!(
                "{} values are not >= 2 whole {ROBOT_DIM}-channel frames",
                traj.values.len()
            ),
        ));
    }
    if !(traj.dt.is_finite() && traj.dt > 0.0) {
        return Err(Error::invalid(
            what,
            format!("time step must be > 0, got {}", traj.dt),
        ));
    }
    if let Some(i) = traj.values.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite(format!(
            "{what}: frame {}, channel {}",
            i / ROBOT_DIM,
            Embodiment::Robot.channels()[i % ROBOT_DIM]
        )));
    }
    Ok(())
}

/// Joint and synergy commands at the control rate: one entry per control tick.
#[derive(Clone, Debug)]
pub struct ControlSamples {
    /// Seconds between ticks.
    pub dt: f64,
    /// Joint angle, rad.
    pub q: Vec<[f64; DOF]>,
    /// Joint velocity, rad/s.
    pub qd: Vec<[f64; DOF]>,
    /// Joint acceleration, rad/s^2.
    pub qdd: Vec<[f64; DOF]>,
    /// Joint jerk, rad/s^3.
    pub qddd: Vec<[f64; DOF]>,
    /// Synergy 1 (closure), clamped to [0, 1].
    pub s1: Vec<f64>,
    /// Synergy 2 (manipulation), clamped to [-1, 1].
    pub s2: Vec<f64>,
}

impl ControlSamples {
    /// Interpolates the 7 joints and 2 synergies of `traj` at `rate_hz` with natural cubic
    /// splines; derivatives are the splines' analytic ones at the tick times.
    pub fn from_trajectory(traj: &Trajectory, rate_hz: f64) -> Result<ControlSamples> {
        validate_robot(traj, "interpolation")?;
        let splines: Vec<CubicSpline> = (0..9)
            .map(|c| {
                let ys: Vec<f64> = traj.channel(c).iter().map(|v| *v as f64).collect();
                CubicSpline::natural(&ys, traj.dt)
            })
            .collect();
        let dt = 1.0 / rate_hz;
        let ticks = (traj.duration() * rate_hz).round() as usize + 1;
        let mut out = ControlSamples {
            dt,
            q: Vec::with_capacity(ticks),
            qd: Vec::with_capacity(ticks),
            qdd: Vec::with_capacity(ticks),
            qddd: Vec::with_capacity(ticks),
            s1: Vec::with_capacity(ticks),
            s2: Vec::with_capacity(ticks),
        };
        for k in 0..ticks {
            let t = k as f64 * dt;
            let mut q = [0.0; DOF];
            let mut qd = [0.0; DOF];
            let mut qdd = [0.0; DOF];
            let mut qddd = [0.0; DOF];
            for i in 0..DOF {
                let [p, v, a, j] = splines[i].eval(t);
                (q[i], qd[i], qdd[i], qddd[i]) = (p, v, a, j);
            }
            out.q.push(q);
            out.qd.push(qd);
            out.qdd.push(qdd);
            out.qddd.push(qddd);
            out.s1.push(splines[7].eval(t)[0].clamp(0.0, 1.0));
            out.s2.push(splines[8].eval(t)[0].clamp(-1.0, 1.0));
        }
        Ok(out)
    }

    /// Number of control ticks.
    pub fn len(&self) -> usize {
        self.q.len()
    }

    /// Whether there are no ticks.
    pub fn is_empty(&self) -> bool {
        self.q.is_empty()
    }
}
