//! The expert's toss posture and the straight joint-space line it tosses along.
//!
//! A toss needs the palm to rise at about 10 m/s^2 and then fall away from the ball faster
//! than g; the Panda's joint limits allow that only in some postures. The expert moves
//! all joints along one straight line q(s) = q_anchor + s d with one time law s(t), so each
//! joint's speed, acceleration and jerk are d_j times the law's: the limits become bounds
//! on the law, exactly. The line is chosen at the anchor (the release region) so that the
//! cup point moves straight up (J_v d = e_z, m of cup travel per unit s) and the palm
//! tilts at most [`MAX_TILT_RATE`] (the yaw about the palm normal is left free), and among
//! those directions the one that uses the limits least: it
//! minimises the largest of |d_j| a / A_j, |d_j| v / V_j and the anchor torque
//! |g_j +- (M d)_j a| / tau_j over the joints, at the design acceleration a and speed v
//! (a convex problem in the four free parameters, solved by pattern search). The posture
//! itself (palm yaw, elbow) is the best of a small search.

use super::hand::capture_center;
use super::ik::IkOptions;
use super::limits::{DDQ_MAX, DQ_MAX, Q_MAX, Q_MIN, TAU_MAX};
use super::panda::{Panda, DOF};
use crate::error::{Error, Result};
use crate::task::Ball;
use nalgebra::{
    Isometry3, SMatrix, SVector, SymmetricEigen, Translation3, UnitQuaternion, Vector3,
};

/// Where the cup point is at the anchor of the toss line, m in panda_link0 (in front of
/// the base, where the arm's vertical deceleration capability is high; found by a scan
/// over x = 0.5-0.75 m and z = 0.35-0.6 m with `examples/toss_scan.rs`).
pub const TOSS_ANCHOR: [f64; 3] = [0.65, 0.20, 0.45];
/// Acceleration the line is designed for, m/s^2 of the cup (the time law's largest: the
/// palm's fall after the release, [`super::expert::DECELERATION`]).
pub const DESIGN_ACCELERATION: f64 = 13.0;
/// Speed the line is designed for, m/s of the cup (above the time law's largest, about
/// 1.3 m/s, so that the fall's downward speed keeps margin on the wrist joints).
pub const DESIGN_SPEED: f64 = 1.8;
/// Largest tilt of the palm per metre of travel, rad/m. The wrist joints (20 rad/s^2)
/// add most of the cup's vertical acceleration only when the palm may pitch: at the
/// anchor a level palm allows about 10.7 m/s^2 of cup acceleration at 95 % of the limits,
/// a free one 13.7 (a linear program over the joint-acceleration box, measured
/// 2026-12-17). 0.25 rad/m left the fall 1.2 m/s^2 beyond g, which a 5-frame moving
/// average of the trajectory erased; 1.5 rad/m allows 13 m/s^2 and tilts the palm 11-15
/// degrees at the catch, which the hand's contact catch holds.
pub const MAX_TILT_RATE: f64 = 1.5;
/// Share of the velocity and acceleration limits the design may use (issue 13 asks for
/// at least 5 % margin on both).
pub const LIMIT_MARGIN: f64 = 0.95;
/// Joint offset the line must tolerate, rad on every joint (issue 13's robustness check).
pub const OFFSET_TOLERANCE: f64 = 0.05;
/// Largest horizontal slope of the cup's path with every joint offset by
/// +-[`OFFSET_TOLERANCE`]. A slope b moves the landing off the cup by about 0.5 b m (the
/// ball's flight is worth about 0.4 m of path and the palm falls 0.1 m meanwhile): the
/// best line without this bound had b = 0.06, a 3 cm miss.
pub const MAX_OFFSET_SLOPE: f64 = 0.02;
/// Least distance of the anchor posture from every joint's position limits, rad.
const POSITION_MARGIN: f64 = 0.3;

/// A toss posture and the joint-space line through it.
#[derive(Clone, Debug, PartialEq)]
pub struct TossLine {
    /// Joint angles at the anchor, rad.
    pub anchor: [f64; DOF],
    /// Joint direction per metre of vertical cup travel, rad/m.
    pub direction: [f64; DOF],
    /// Palm yaw about the vertical at the anchor, rad.
    pub yaw: f64,
    /// Largest use of any velocity, acceleration or anchor-torque limit at the design
    /// acceleration and speed (below 1 is feasible).
    pub design_use: f64,
}

impl TossLine {
    /// Joint angles at line parameter `s` (m of cup travel from the anchor).
    pub fn at(&self, s: f64) -> [f64; DOF] {
        std::array::from_fn(|j| self.anchor[j] + s * self.direction[j])
    }

    /// Joint angles, speeds and accelerations at line parameter `s` moving at `v` m/s and
    /// accelerating at `a` m/s^2.
    pub fn state(&self, s: f64, v: f64, a: f64) -> [[f64; DOF]; 3] {
        [
            self.at(s),
            std::array::from_fn(|j| self.direction[j] * v),
            std::array::from_fn(|j| self.direction[j] * a),
        ]
    }

    /// Largest cup acceleration (m/s^2) before some joint reaches `fraction` of its
    /// acceleration limit.
    pub fn acceleration_capability(&self, fraction: f64) -> f64 {
        (0..DOF)
            .map(|j| fraction * DDQ_MAX[j] / self.direction[j].abs().max(1e-12))
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest cup speed (m/s) before some joint reaches `fraction` of its speed limit.
    pub fn speed_capability(&self, fraction: f64) -> f64 {
        (0..DOF)
            .map(|j| fraction * DQ_MAX[j] / self.direction[j].abs().max(1e-12))
            .fold(f64::INFINITY, f64::min)
    }

    /// The expert's line for `ball`: the best posture at [`TOSS_ANCHOR`], computed once.
    pub fn expert(panda: &Panda, ball: Ball) -> Result<TossLine> {
        Self::search(panda, ball, &Vector3::from(TOSS_ANCHOR))
    }

    /// The best line with the cup point at `point`: over palm yaws every 15 degrees and 24
    /// elbow and wrist seeds, the posture whose optimal direction uses the limits least.
    pub fn search(panda: &Panda, ball: Ball, point: &Vector3<f64>) -> Result<TossLine> {
        let tool = panda.hand_mount() * Translation3::from(capture_center(ball));
        let ik = IkOptions {
            max_iterations: 500,
            ..IkOptions::default()
        };
        // Elbow and wrist seeds: both signs of joints 3, 5 and 7, three of joint 1.
        let mut seeds = Vec::new();
        for q1 in [-0.5, 0.0, 0.5] {
            for q3 in [-0.5, 0.5] {
                for q5 in [-1.5, 1.5] {
                    for q7 in [-1.0, 1.0] {
                        seeds.push([q1, 0.4, q3, -1.6, q5, 1.5, q7]);
                    }
                }
            }
        }
        let mut best: Option<TossLine> = None;
        for k in 0..24 {
            let yaw = k as f64 * std::f64::consts::PI / 12.0;
            let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            let target = Isometry3::from_parts(Translation3::from(*point), rotation);
            for seed in &seeds {
                let Ok(q) = panda.inverse_kinematics_tool(&target, &tool, seed, &ik) else {
                    continue;
                };
                let inside = (0..DOF).all(|j| {
                    q[j] > Q_MIN[j] + POSITION_MARGIN && q[j] < Q_MAX[j] - POSITION_MARGIN
                });
                if !inside {
                    continue;
                }
                let Some((direction, design_use)) = best_direction(panda, &q, &tool, ball) else {
                    continue;
                };
                if best.as_ref().is_none_or(|b| design_use < b.design_use) {
                    best = Some(TossLine {
                        anchor: q,
                        direction,
                        yaw,
                        design_use,
                    });
                }
            }
        }
        best.ok_or_else(|| {
            Error::Robot(format!(
                "no toss posture with the cup at {point:?} is reachable inside the joint limits"
            ))
        })
    }
}

/// The direction through posture `q` that moves the cup up without tilting the palm and
/// uses the limits least, with that use; None at a singular posture.
fn best_direction(
    panda: &Panda,
    q: &[f64; DOF],
    tool: &Isometry3<f64>,
    ball: Ball,
) -> Option<([f64; DOF], f64)> {
    let jac = panda.jacobian(q, tool);
    // Constraint: the cup point's linear velocity is e_z per unit s. The palm's tilt rate
    // (angular velocity about horizontal axes) is bounded in the cost instead.
    let mut a = SMatrix::<f64, 3, DOF>::zeros();
    for r in 0..3 {
        a.set_row(r, &jac.row(r));
    }
    let b = Vector3::new(0.0, 0.0, 1.0);
    // Particular solution (minimum norm) and the 4-dimensional null space of A.
    let ata = a.transpose() * a;
    let eig = SymmetricEigen::new(ata);
    let mut order: Vec<usize> = (0..DOF).collect();
    order.sort_by(|&i, &k| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[k]));
    if eig.eigenvalues[order[4]] < 1e-8 {
        return None; // fewer than three independent constraints: singular
    }
    let pinv = a.pseudo_inverse(1e-10).ok()?;
    let d0 = pinv * b;
    let null: Vec<SVector<f64, DOF>> = (0..4)
        .map(|k| eig.eigenvectors.column(order[k]).into_owned())
        .collect();
    let gravity = panda.gravity_torques(q, Some((ball.mass(), capture_center(ball))));
    let mass = panda.mass_matrix(q);
    let direction = |alpha: &[f64; 4]| -> SVector<f64, DOF> {
        null.iter().zip(alpha).fold(d0, |d, (n, a)| d + n * *a)
    };
    // The horizontal rows of the Jacobian with every joint offset by +-OFFSET_TOLERANCE
    // (the constraint makes the unshifted slope zero).
    let shifted = |delta: f64| {
        let at: [f64; DOF] = std::array::from_fn(|j| q[j] + delta);
        panda.jacobian(&at, tool).fixed_rows::<2>(0).into_owned()
    };
    let (slope_plus, slope_minus) = (shifted(OFFSET_TOLERANCE), shifted(-OFFSET_TOLERANCE));
    let cost = |alpha: &[f64; 4]| -> f64 {
        let d = direction(alpha);
        let inertial = mass * d * DESIGN_ACCELERATION;
        let w = jac.fixed_rows::<3>(3) * d;
        let tilt = w.x.hypot(w.y) / MAX_TILT_RATE;
        let offset = (slope_plus * d).norm().max((slope_minus * d).norm()) / MAX_OFFSET_SLOPE;

        (0..DOF)
            .map(|j| {
                let acc = d[j].abs() * DESIGN_ACCELERATION / (LIMIT_MARGIN * DDQ_MAX[j]);
                let vel = d[j].abs() * DESIGN_SPEED / (LIMIT_MARGIN * DQ_MAX[j]);
                let tau = (gravity[j].abs() + inertial[j].abs()) / TAU_MAX[j];
                acc.max(vel).max(tau)
            })
            .fold(tilt.max(offset), f64::max)
    };
    let (alpha, value) = minimise_convex(cost);
    let d = direction(&alpha);
    Some((std::array::from_fn(|j| d[j]), value))
}

/// Minimises a convex, possibly non-smooth function of four variables from the origin:
/// a pattern search over the 80 directions with every component in {-1, 0, 1} (not only
/// the 8 coordinate ones, on which a search stalls at the kinks of a max of norms).
fn minimise_convex(cost: impl Fn(&[f64; 4]) -> f64) -> ([f64; 4], f64) {
    let directions: Vec<[f64; 4]> = (0..81)
        .map(|code: usize| std::array::from_fn(|i| (code / 3usize.pow(i as u32) % 3) as f64 - 1.0))
        .filter(|d: &[f64; 4]| d.iter().any(|c| *c != 0.0))
        .collect();
    let mut alpha = [0.0; 4];
    let mut value = cost(&alpha);
    let mut step = 1.0;
    while step > 1e-7 {
        let mut moved = false;
        for d in &directions {
            let trial: [f64; 4] = std::array::from_fn(|i| alpha[i] + step * d[i]);
            let v = cost(&trial);
            if v < value {
                (alpha, value, moved) = (trial, v, true);
            }
        }
        if !moved {
            step *= 0.5;
        }
    }
    (alpha, value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_expert_line_moves_the_cup_up_inside_the_limits() {
        let panda = Panda::load().unwrap();
        let ball = Ball::Tennis;
        let line = TossLine::expert(&panda, ball).unwrap();
        let tool = panda.hand_mount() * Translation3::from(capture_center(ball));
        // The anchor puts the cup point at TOSS_ANCHOR with the palm facing up.
        let pose = panda.forward_kinematics(&line.anchor) * tool;
        assert!((pose.translation.vector - Vector3::from(TOSS_ANCHOR)).norm() < 1e-4);
        assert!((pose.rotation * Vector3::z()).z > 0.999);
        // d moves the cup by e_z per metre and tilts the palm at most MAX_TILT_RATE.
        let d = SVector::<f64, DOF>::from_column_slice(&line.direction);
        let v = panda.jacobian(&line.anchor, &tool) * d;
        assert!((v.fixed_rows::<3>(0) - Vector3::z()).norm() < 1e-9, "{v}");
        assert!(v[3].hypot(v[4]) <= MAX_TILT_RATE * (1.0 + 1e-6));
        // Feasible at the design acceleration and speed, and the capabilities agree with it.
        assert!(line.design_use < 1.0, "{}", line.design_use);
        assert!(line.acceleration_capability(1.0) >= DESIGN_ACCELERATION);
        assert!(line.speed_capability(1.0) >= DESIGN_SPEED);
        // A metre along the line is a metre of cup travel near the anchor.
        let up = (panda.forward_kinematics(&line.at(1e-4)) * tool)
            .translation
            .vector;
        assert!(((up - pose.translation.vector) / 1e-4 - Vector3::z()).norm() < 1e-2);
    }
}
