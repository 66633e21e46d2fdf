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
use super::body_frame::UP;
use crate::error::{Error, Result};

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
    u * phi.sin() - UP * phi.cos()
}

/// The in-plane angle of direction `d` from straight down towards `u` (the inverse of
/// `plane_dir` for a direction in the plane; one out of it is projected onto it).
fn plane_angle(u: DVec3, d: DVec3) -> f64 {
    d.dot(u).atan2(-d.dot(UP))
}

/// `a` in (-pi, pi].
fn wrapped(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let r = a.rem_euclid(tau);
    if r > std::f64::consts::PI {
        r - tau
    } else {
        r
    }
}

/// The arm plane's horizontal forward axis, body frame: the horizontal line through the
/// shoulder, elbow, wrist and the MCPs' midpoint (all in the plane; a least-squares fit
/// for a measured arm), pointing forward (+x), as [`Arm::solve`] places it in front of
/// the body.
fn arm_plane_axis(kp: &Keypoints) -> Result<DVec3> {
    let points = [kp[0], kp[1], kp[2], 0.5 * (kp[3] + kp[4])];
    let mean = points.iter().copied().sum::<DVec3>() / points.len() as f64;
    let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p - mean;
        (cxx, cxy, cyy) = (cxx + d.x * d.x, cxy + d.x * d.y, cyy + d.y * d.y);
    }
    // The principal axis of the horizontal spread and its RMS extent along it.
    let theta = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    let axis = DVec3::new(theta.cos(), theta.sin(), 0.0);
    let extent = (points
        .iter()
        .map(|p| (*p - mean).dot(axis).powi(2))
        .sum::<f64>()
        / points.len() as f64)
        .sqrt();
    if !extent.is_finite() || extent < 0.01 || axis.x.abs() < 0.1 {
        return Err(Error::invalid(
            "arm angles",
            format!(
                "the arm spans {extent:.3} m horizontally along {axis:?}; the arm plane needs at least 0.01 m, and an axis less than 84 degrees from forward"
            ),
        ));
    }
    Ok(if axis.x < 0.0 { -axis } else { axis })
}

/// The hand's in-plane pitch, its direction and its palm normal, from the keypoints.
fn hand_axes(kp: &Keypoints, u: DVec3) -> (f64, DVec3, DVec3) {
    // The two MCPs sit at +-half the spacing across the hand axis, so their midpoint lies
    // on it.
    let hand = plane_angle(u, 0.5 * (kp[3] + kp[4]) - kp[2]);
    (
        hand,
        plane_dir(u, hand),
        plane_dir(u, hand + std::f64::consts::FRAC_PI_2),
    )
}

/// The seven angle channels (`HUMAN_CHANNELS` order) of a right arm from its keypoints
/// (body frame) and the two fingers' DIP joints: the inverse of [`Arm::keypoints`], with
/// the angles defined as in the module docs.
///
/// The PIP angles need a point beyond the PIP joint; the DIP joints give the middle
/// phalanges' direction. On a measured arm that is not exactly planar, every direction is
/// projected onto the arm plane (through the shoulder, the vertical and the wrist) before
/// its angle is taken.
pub fn angles_from_keypoints(
    kp: &Keypoints,
    index_dip: DVec3,
    middle_dip: DVec3,
) -> Result<[f64; 7]> {
    let u = arm_plane_axis(kp)?;
    let upper = plane_angle(u, kp[1] - kp[0]);
    let fore = plane_angle(u, kp[2] - kp[1]);
    let (hand, h, n) = hand_axes(kp, u);
    let flexion = |from: DVec3, to: DVec3| {
        let v = to - from;
        v.dot(n).atan2(v.dot(h))
    };
    let index_mcp = flexion(kp[3], kp[5]);
    let middle_mcp = flexion(kp[4], kp[6]);
    let angles = [
        upper,
        wrapped(fore - upper),
        wrapped(hand - fore),
        index_mcp,
        middle_mcp,
        wrapped(flexion(kp[5], index_dip) - index_mcp),
        wrapped(flexion(kp[6], middle_dip) - middle_mcp),
    ];
    if angles.iter().any(|a| !a.is_finite()) {
        return Err(Error::NonFinite(format!(
            "arm angles from keypoints {kp:?}"
        )));
    }
    Ok(angles)
}

/// The DIP joints `(index, middle)` of a right arm at these keypoints and angle channels
/// (`HUMAN_CHANNELS` order), for middle phalanges of these lengths: where a hand tracker
/// would see them. [`angles_from_keypoints`] recovers the PIP angles from them.
pub fn dip_joints(
    kp: &Keypoints,
    angles: &[f64; 7],
    lengths: (f64, f64),
) -> Result<(DVec3, DVec3)> {
    let u = arm_plane_axis(kp)?;
    let (_, h, n) = hand_axes(kp, u);
    let along = |flex: f64| flex.cos() * h + flex.sin() * n;
    Ok((
        kp[5] + lengths.0 * along(angles[3] + angles[5]),
        kp[6] + lengths.1 * along(angles[4] + angles[6]),
    ))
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
        let lateral = UP.cross(u);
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
        let ball = wrist + bx * u + bz * UP;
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
    fn angles_from_keypoints_invert_forward_kinematics() {
        let mut rng = Rng::new(9);
        for _ in 0..200 {
            let arm = Arm {
                subject: Subject::sample(&mut rng),
                ball_radius: 0.0335,
            };
            let a = ArmAngles {
                plane_azimuth: rng.range(-0.6, 0.6),
                shoulder: rng.range(-0.3, 1.5),
                elbow: rng.range(0.3, 2.4),
                wrist: rng.range(-1.0, 1.0),
                index_mcp: rng.range(0.0, 1.2),
                middle_mcp: rng.range(0.0, 1.2),
                index_pip: rng.range(0.0, 1.4),
                middle_pip: rng.range(0.0, 1.4),
            };
            let (kp, _) = arm.keypoints(DVec3::new(0.1, -0.2, 1.4), &a);
            let (i, m) = dip_joints(&kp, &a.channels(), (0.025, 0.028)).unwrap();
            let back = angles_from_keypoints(&kp, i, m).unwrap();
            for (got, want) in back.iter().zip(a.channels()) {
                assert!((got - want).abs() < 1e-9, "{back:?} vs {:?}", a.channels());
            }
        }
    }

    #[test]
    fn a_wrist_above_the_shoulder_has_no_arm_plane() {
        let mut kp = [DVec3::ZERO; 7];
        kp[1] = DVec3::new(0.0, 0.0, -0.3);
        kp[2] = DVec3::new(0.001, 0.0, -0.5);
        let err = angles_from_keypoints(&kp, DVec3::ZERO, DVec3::ZERO).unwrap_err();
        assert!(err.to_string().contains("arm plane"), "{err}");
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
