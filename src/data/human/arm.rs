//! Kinematics of the human arm model: a right arm moving in a vertical plane through the
//! shoulder, a rigid hand, and two fingers (index, middle) flexing at MCP and PIP.
//!
//! Body frame: x forward, y to the person's left, z up (m). The arm plane contains the
//! shoulder and the vertical; its azimuth `psi` (rotation about z from +x) changes as the
//! hand moves sideways. Within the plane, a direction is given by its angle from straight
//! down towards forward: `d(phi) = sin(phi) u - cos(phi) z`, with `u` the plane's
//! horizontal forward axis. The palm faces `n(phi) = d(phi + pi/2)`, so a hand pointing
//! forward (`phi = pi/2`) holds its palm up, as when balancing a ball before a toss.
//!
//! Angles (rad), as written to the human channels:
//! - shoulder: flexion of the upper arm in the arm plane, from hanging straight down
//!   (0) towards forward (pi/2 = upper arm horizontal, pointing forward);
//! - elbow: flexion, the angle from the upper arm's direction to the forearm's (0 = straight);
//! - wrist: flexion, the angle from the forearm's direction to the hand's (metacarpals),
//!   positive towards the palm;
//! - index / middle MCP: flexion of the proximal phalanx from the metacarpal direction
//!   towards the palm (0 = finger straight, in line with the hand);
//! - index / middle PIP: flexion of the middle phalanx from the proximal phalanx, towards
//!   the palm. No tracked keypoint lies beyond the PIP joints, so these angles are only in
//!   the angle channels.
//!
//! The shoulder's horizontal rotation (`psi`) is not an angle channel; it is visible in the
//! keypoints.

use glam::DVec3;

use super::anthropometry::Subject;

/// Joint angles of the arm model at one instant (see the module doc for definitions).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ArmAngles {
    /// Azimuth of the arm plane about the vertical, rad from +x (body forward).
    pub plane_azimuth: f64,
    /// Shoulder flexion, rad.
    pub shoulder: f64,
    /// Elbow flexion, rad.
    pub elbow: f64,
    /// Wrist flexion, rad.
    pub wrist: f64,
    /// Index MCP flexion, rad.
    pub index_mcp: f64,
    /// Middle MCP flexion, rad.
    pub middle_mcp: f64,
    /// Index PIP flexion, rad.
    pub index_pip: f64,
    /// Middle PIP flexion, rad.
    pub middle_pip: f64,
}

impl ArmAngles {
    /// The seven angle channels, in `HUMAN_CHANNELS` order.
    pub fn channels(&self) -> [f64; 7] {
        [
            self.shoulder,
            self.elbow,
            self.wrist,
            self.index_mcp,
            self.middle_mcp,
            self.index_pip,
            self.middle_pip,
        ]
    }

    /// Absolute in-plane angle of the hand (metacarpals) from straight down.
    pub fn hand_pitch(&self) -> f64 {
        self.shoulder + self.elbow + self.wrist
    }
}

/// Positions of the seven tracked keypoints, body frame, in `HUMAN_KEYPOINTS` order.
pub type Keypoints = [DVec3; 7];

/// Where the hand holds the ball: distance along the hand from the wrist to the ball's
/// contact point on the palm, as a fraction of the wrist-to-middle-MCP length (mid-palm).
const PALM_CENTRE_FRACTION: f64 = 0.6;

/// The arm model of one subject.
#[derive(Clone, Copy, Debug)]
pub struct Arm {
    /// Segment lengths.
    pub subject: Subject,
    /// Radius of the ball held (m): the ball centre sits this far off the palm surface.
    pub ball_radius: f64,
}

fn plane_dir(u: DVec3, phi: f64) -> DVec3 {
    u * phi.sin() - DVec3::Z * phi.cos()
}

impl Arm {
    /// Offset of the held ball's centre from the wrist, in the arm plane's (forward, up)
    /// coordinates, for a hand at absolute pitch `phi`.
    fn ball_offset_in_plane(&self, phi: f64) -> (f64, f64) {
        let along = PALM_CENTRE_FRACTION * self.subject.wrist_to_middle_mcp;
        let off = self.subject.palm_half_thickness + self.ball_radius;
        // along * d(phi) + off * n(phi), with d = (sin, -cos), n = (cos, sin).
        (
            along * phi.sin() + off * phi.cos(),
            -along * phi.cos() + off * phi.sin(),
        )
    }

    /// Solves the arm for a held ball centre `ball` (body frame) with the hand at absolute
    /// pitch `hand_pitch`, the shoulder at `shoulder`; `None` if out of reach.
    ///
    /// The elbow bends below the shoulder-wrist line (the natural "elbow down" solution).
    pub fn solve(&self, shoulder: DVec3, ball: DVec3, hand_pitch: f64) -> Option<ArmAngles> {
        let rel = ball - shoulder;
        let psi = rel.y.atan2(rel.x);
        let r = (rel.x * rel.x + rel.y * rel.y).sqrt();
        let (bx, bz) = self.ball_offset_in_plane(hand_pitch);
        let (wx, wz) = (r - bx, rel.z - bz);
        let (l1, l2) = (self.subject.upper_arm, self.subject.forearm);
        let dist = (wx * wx + wz * wz).sqrt();
        // Keep 1 cm from full extension: a straight elbow is singular and unnatural.
        if dist > l1 + l2 - 0.01 || dist < (l1 - l2).abs() + 0.01 {
            return None;
        }
        let cos_elbow = ((dist * dist - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
        let elbow = cos_elbow.acos();
        let to_wrist = wx.atan2(-wz);
        let shoulder_flex = to_wrist - (l2 * elbow.sin()).atan2(l1 + l2 * elbow.cos());
        Some(ArmAngles {
            plane_azimuth: psi,
            shoulder: shoulder_flex,
            elbow,
            wrist: hand_pitch - shoulder_flex - elbow,
            ..ArmAngles::default()
        })
    }

    /// Forward kinematics: keypoints and the held ball centre for the arm at `angles`
    /// with the shoulder at `shoulder`.
    pub fn keypoints(&self, shoulder: DVec3, angles: &ArmAngles) -> (Keypoints, DVec3) {
        let s = &self.subject;
        let u = DVec3::new(angles.plane_azimuth.cos(), angles.plane_azimuth.sin(), 0.0);
        // Lateral axis of the arm plane, to the person's left; on a supinated right hand
        // (palm up) the thumb and index finger lie on the right side, -lateral.
        let lateral = DVec3::Z.cross(u);
        let upper = angles.shoulder;
        let fore = upper + angles.elbow;
        let hand = fore + angles.wrist;
        let elbow = shoulder + s.upper_arm * plane_dir(u, upper);
        let wrist = elbow + s.forearm * plane_dir(u, fore);
        let hand_dir = plane_dir(u, hand);
        let palm_normal = plane_dir(u, hand + std::f64::consts::FRAC_PI_2);
        let half = 0.5 * s.mcp_spacing;
        let index_mcp = wrist + s.wrist_to_index_mcp * hand_dir - half * lateral;
        let middle_mcp = wrist + s.wrist_to_middle_mcp * hand_dir + half * lateral;
        let finger = |flex: f64| flex.cos() * hand_dir + flex.sin() * palm_normal;
        let index_pip = index_mcp + s.index_proximal * finger(angles.index_mcp);
        let middle_pip = middle_mcp + s.middle_proximal * finger(angles.middle_mcp);
        let (bx, bz) = self.ball_offset_in_plane(hand);
        let ball = wrist + bx * u + bz * DVec3::Z;
        (
            [
                shoulder, elbow, wrist, index_mcp, middle_mcp, index_pip, middle_pip,
            ],
            ball,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn solve_then_forward_kinematics_returns_the_target() {
        let mut rng = Rng::new(5);
        let arm = Arm {
            subject: Subject::sample(&mut rng),
            ball_radius: 0.0335,
        };
        let shoulder = DVec3::new(0.0, 0.0, 1.4);
        let target = shoulder + DVec3::new(0.35, 0.08, -0.25);
        let angles = arm.solve(shoulder, target, 1.5).expect("reachable");
        let (kp, ball) = arm.keypoints(shoulder, &angles);
        assert!((ball - target).length() < 1e-12);
        assert!((angles.hand_pitch() - 1.5).abs() < 1e-12);
        assert!(((kp[1] - kp[0]).length() - arm.subject.upper_arm).abs() < 1e-12);
        assert!(((kp[2] - kp[1]).length() - arm.subject.forearm).abs() < 1e-12);
        // Elbow below the shoulder, bent (natural pose for holding in front of the chest).
        assert!(kp[1].z < shoulder.z && angles.elbow > 0.5);
    }

    #[test]
    fn hand_pointing_forward_has_palm_up_and_straight_fingers_forward() {
        let arm = Arm {
            subject: Subject::sample(&mut Rng::new(2)),
            ball_radius: 0.03,
        };
        let a = ArmAngles {
            shoulder: 0.0,
            elbow: std::f64::consts::FRAC_PI_2,
            ..Default::default()
        };
        let (kp, ball) = arm.keypoints(DVec3::ZERO, &a);
        // Upper arm straight down, forearm forward: wrist at (l2, 0, -l1).
        let s = arm.subject;
        assert!((kp[2] - DVec3::new(s.forearm, 0.0, -s.upper_arm)).length() < 1e-12);
        // Straight fingers continue forward; ball sits above the palm.
        assert!((kp[5] - kp[3]).normalize().abs_diff_eq(DVec3::X, 1e-12));
        assert!((ball.z - kp[2].z - (s.palm_half_thickness + 0.03)).abs() < 1e-12);
        // Index finger on the right (-y) of the middle finger for a supinated right hand.
        assert!(kp[3].y < kp[4].y);
    }
}
