//! libfranka's Cartesian limits of the flange, and a trajectory's peak use of them.
//!
//! Values from Franka's "Robot and interface specifications"
//! (<https://frankaemika.github.io/docs/control_parameters.html>): the flange (panda_link8)
//! may translate at most 1.7 m/s, 13 m/s^2, 6500 m/s^3 and rotate at most 2.5 rad/s,
//! 25 rad/s^2, 12500 rad/s^3. libfranka enforces them on Cartesian commands; a joint
//! command is not checked against them, but a motion that exceeds them is one Franka
//! does not specify the arm for, so they are reported beside the joint limits.
//!
//! The flange's twist is the Jacobian times the joint velocity of the 1 kHz spline
//! (exact); acceleration and jerk are its difference quotients at 1 kHz.

use super::interpolate::{validate_robot, ControlSamples, CONTROL_RATE_HZ};
use super::panda::{Panda, DOF};
use crate::data::Trajectory;
use crate::error::Result;
use nalgebra::{Isometry3, SVector, Vector3};

/// Translational limits of the flange: speed m/s, acceleration m/s^2, jerk m/s^3.
pub const TRANSLATION_MAX: [f64; 3] = [1.7, 13.0, 6500.0];
/// Rotational limits of the flange: rad/s, rad/s^2, rad/s^3.
pub const ROTATION_MAX: [f64; 3] = [2.5, 25.0, 12500.0];

/// Peak flange motion of one trajectory: `[speed, acceleration, jerk]` of the translation
/// and of the rotation, in their units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlangePeaks {
    /// Largest |v|, |a|, |j| of the flange origin, m/s, m/s^2, m/s^3.
    pub translation: [f64; 3],
    /// Largest |w|, |w'|, |w''|, rad/s, rad/s^2, rad/s^3.
    pub rotation: [f64; 3],
}

impl FlangePeaks {
    /// Each peak as a fraction of its limit: translation then rotation.
    pub fn ratios(&self) -> [[f64; 3]; 2] {
        let mut out = [[0.0; 3]; 2];
        for k in 0..3 {
            out[0][k] = self.translation[k] / TRANSLATION_MAX[k];
            out[1][k] = self.rotation[k] / ROTATION_MAX[k];
        }
        out
    }

    /// The larger of each peak in `self` and `other`.
    pub fn max(&self, other: &FlangePeaks) -> FlangePeaks {
        let mut out = *self;
        for k in 0..3 {
            out.translation[k] = out.translation[k].max(other.translation[k]);
            out.rotation[k] = out.rotation[k].max(other.rotation[k]);
        }
        out
    }
}

/// The flange's peak speed, acceleration and jerk (translation and rotation) over `traj`
/// interpolated to 1 kHz.
pub fn flange_peaks(panda: &Panda, traj: &Trajectory) -> Result<FlangePeaks> {
    validate_robot(traj, "flange peaks")?;
    let samples = ControlSamples::from_trajectory(traj, CONTROL_RATE_HZ)?;
    let dt = samples.dt;
    let flange = Isometry3::identity();
    let twists: Vec<[Vector3<f64>; 2]> = samples
        .q
        .iter()
        .zip(&samples.qd)
        .map(|(q, qd)| {
            let twist = panda.jacobian(q, &flange) * SVector::<f64, DOF>::from_column_slice(qd);
            [
                twist.fixed_rows::<3>(0).into(),
                twist.fixed_rows::<3>(3).into(),
            ]
        })
        .collect();
    let mut peaks = FlangePeaks::default();
    for part in 0..2 {
        let mut derivative: Vec<Vector3<f64>> = twists.iter().map(|t| t[part]).collect();
        for order in 0..3 {
            let peak = derivative.iter().map(|v| v.norm()).fold(0.0, f64::max);
            match part {
                0 => peaks.translation[order] = peak,
                _ => peaks.rotation[order] = peak,
            }
            derivative = derivative.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
        }
    }
    Ok(peaks)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::channels::{Embodiment, ROBOT_DIM};

    #[test]
    fn a_joint_one_turn_moves_the_flange_on_a_circle() {
        // Joint 1 (vertical axis) turns at a constant 0.5 rad/s: the flange rotates at
        // 0.5 rad/s and its origin moves at 0.5 r on a circle of radius r, with centripetal
        // acceleration 0.25 r and no jerk beyond rounding.
        let panda = Panda::shipped().unwrap();
        let home = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        let (frames, dt, w) = (50, 0.02, 0.5);
        let mut values = Vec::with_capacity(frames * ROBOT_DIM);
        for f in 0..frames {
            let mut q = home;
            q[0] = w * f as f64 * dt;
            values.extend(q.iter().map(|v| *v as f32));
            values.extend_from_slice(&[1.0, 0.0, 0.4, 0.0, 0.3]);
        }
        let traj = Trajectory::new(Embodiment::Robot, dt, values).unwrap();
        let p = panda.forward_kinematics(&home).translation.vector;
        let r = (p.x * p.x + p.y * p.y).sqrt();
        let peaks = flange_peaks(panda, &traj).unwrap();
        // f32 frames: the angle steps are exact to ~1e-7 rad.
        assert!((peaks.rotation[0] - w).abs() < 1e-4, "{peaks:?}");
        assert!((peaks.translation[0] - w * r).abs() < 1e-4, "{peaks:?}");
        assert!((peaks.translation[1] - w * w * r).abs() < 2e-3, "{peaks:?}");
        assert!(peaks.rotation[1] < 1e-2, "{peaks:?}");
        let ratios = peaks.ratios();
        assert!((ratios[0][0] - w * r / 1.7).abs() < 1e-4);
        assert!((ratios[1][0] - w / 2.5).abs() < 1e-4);
    }
}
