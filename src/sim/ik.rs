//! Inverse kinematics of the Panda: damped least squares with joint-limit clamping.

use super::panda::{Panda, DOF};
use crate::error::{Error, Result};
use nalgebra::{Isometry3, SMatrix, SVector};

/// Tolerances and iteration budget of the inverse-kinematics solver.
#[derive(Clone, Copy, Debug)]
pub struct IkOptions {
    /// Largest accepted position error, m.
    pub position_tolerance: f64,
    /// Largest accepted orientation error, rad.
    pub orientation_tolerance: f64,
    /// Iterations before giving up.
    pub max_iterations: usize,
    /// Damping of the least-squares step (m or rad); larger is more robust near singularities.
    pub damping: f64,
    /// Margin kept from each joint limit, rad.
    pub limit_margin: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-5,
            orientation_tolerance: 1e-4,
            max_iterations: 300,
            damping: 0.02,
            limit_margin: 1e-3,
        }
    }
}

impl Panda {
    /// Joint angles placing panda_link8 at `target` (in panda_link0), starting from `seed`,
    /// within the joint limits; Err if the solver does not converge.
    pub fn inverse_kinematics(
        &self,
        target: &Isometry3<f64>,
        seed: &[f64; DOF],
    ) -> Result<[f64; DOF]> {
        self.inverse_kinematics_tool(target, &Isometry3::identity(), seed, &IkOptions::default())
    }

    /// Joint angles placing the frame `tool` (given relative to panda_link8) at `target`.
    ///
    /// Damped least squares from `seed`; each step is clamped to the joint limits and joints
    /// pinned at a limit that the step pushes further out are frozen for that step, so the
    /// remaining joints take up the motion. The minimum-norm steps keep the redundant
    /// (elbow) freedom close to the seed, which keeps successive solutions continuous.
    pub fn inverse_kinematics_tool(
        &self,
        target: &Isometry3<f64>,
        tool: &Isometry3<f64>,
        seed: &[f64; DOF],
        options: &IkOptions,
    ) -> Result<[f64; DOF]> {
        if !seed.iter().all(|v| v.is_finite())
            || !target.translation.vector.iter().all(|v| v.is_finite())
            || !target.rotation.coords.iter().all(|v| v.is_finite())
        {
            return Err(Error::NonFinite(
                "inverse_kinematics: target or seed".into(),
            ));
        }
        let limits = self.limits();
        let m = options.limit_margin;
        let mut q = *seed;
        for (v, l) in q.iter_mut().zip(limits) {
            *v = v.clamp(l.lower + m, l.upper - m);
        }
        let lambda2 = options.damping * options.damping;
        let mut last = [0.0; 6];
        for _ in 0..options.max_iterations {
            let current = self.forward_kinematics(&q) * tool;
            let e = Panda::pose_error(&current, target);
            last = e;
            let ep = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
            let er = (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]).sqrt();
            if ep < options.position_tolerance && er < options.orientation_tolerance {
                return Ok(q);
            }
            let mut j = self.jacobian(&q, tool);
            let err = SVector::<f64, 6>::from_column_slice(&e);
            let mut dq = SVector::<f64, DOF>::zeros();
            for _pass in 0..2 {
                let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * lambda2;
                let Some(chol) = jjt.cholesky() else { break };
                dq = j.transpose() * chol.solve(&err);
                // Freeze joints at a limit that the step would push beyond it.
                let mut frozen = false;
                for i in 0..DOF {
                    let l = &limits[i];
                    let at_low = q[i] <= l.lower + m + 1e-12 && dq[i] < 0.0;
                    let at_high = q[i] >= l.upper - m - 1e-12 && dq[i] > 0.0;
                    if (at_low || at_high) && j.column(i).norm() > 0.0 {
                        j.column_mut(i).fill(0.0);
                        frozen = true;
                    }
                }
                if !frozen {
                    break;
                }
            }
            // Limit the step so the linearisation stays valid.
            let step = dq.amax();
            let scale = if step > 0.3 { 0.3 / step } else { 1.0 };
            for i in 0..DOF {
                let l = &limits[i];
                q[i] = (q[i] + scale * dq[i]).clamp(l.lower + m, l.upper - m);
            }
        }
        let ep = (last[0] * last[0] + last[1] * last[1] + last[2] * last[2]).sqrt();
        let er = (last[3] * last[3] + last[4] * last[4] + last[5] * last[5]).sqrt();
        Err(Error::Robot(format!(
            "inverse kinematics did not converge in {} iterations: position error {:.2e} m, \
             orientation error {:.2e} rad (target [{:.3}, {:.3}, {:.3}] m)",
            options.max_iterations,
            ep,
            er,
            target.translation.x,
            target.translation.y,
            target.translation.z
        )))
    }
}
