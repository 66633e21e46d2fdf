//! The frame convention of the human data, shared by the synthetic generator and the
//! importer of real recordings.
//!
//! **Body frame**: x forward (the way the person faces), y to the person's left, z up
//! (against gravity), metres. The origin is on the floor straight below the right
//! (throwing) shoulder, so that shoulder sits at `(0, 0, shoulder height)`.
//!
//! The synthetic generator builds every demonstration in this frame
//! ([`shoulder_position`]) and then observes it through a camera rig that varies from
//! one demonstration to the next (`human::camera`: +-0.35 rad of yaw, 0.03 rad of tilt,
//! +-10 cm of offset). The importer maps a recording into the body frame itself
//! ([`BodyFrame::from_shoulders`]): the centre of that spread.

use glam::DVec3;

use crate::error::{Error, Result};

/// Up, against gravity, in the body frame.
pub const UP: DVec3 = DVec3::Z;

/// Where the right shoulder of a person with this shoulder height stands, body frame.
pub fn shoulder_position(shoulder_height: f64) -> DVec3 {
    shoulder_height * UP
}

/// A rigid map from a gravity-aligned world frame (z up, floor at z = 0) into the body
/// frame of one person.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyFrame {
    /// The body frame's forward axis, in world coordinates (horizontal, unit).
    pub forward: DVec3,
    /// The body frame's left axis, in world coordinates (horizontal, unit).
    pub left: DVec3,
    /// The origin (the floor below the right shoulder), in world coordinates.
    pub origin: DVec3,
}

impl BodyFrame {
    /// The body frame of a person whose right and left shoulders are at these world
    /// points (z up, floor at z = 0): left is the horizontal direction from the right
    /// shoulder to the left one, forward is left turned 90 degrees clockwise seen from
    /// above.
    pub fn from_shoulders(right: DVec3, left: DVec3) -> Result<BodyFrame> {
        let across = left - right;
        let horizontal = DVec3::new(across.x, across.y, 0.0);
        // Shoulders less than 5 cm apart horizontally: a person seen from the side by a
        // single camera, or a mislabelled joint. Either way the facing is unknown.
        if !horizontal.is_finite() || horizontal.length() < 0.05 {
            return Err(Error::invalid(
                "body frame",
                format!(
                    "the shoulders are {:.3} m apart horizontally; need at least 0.05 m to know which way the person faces",
                    horizontal.length()
                ),
            ));
        }
        let left_axis = horizontal.normalize();
        Ok(BodyFrame {
            forward: left_axis.cross(UP),
            left: left_axis,
            origin: DVec3::new(right.x, right.y, 0.0),
        })
    }

    /// A world point in body coordinates.
    pub fn to_body(&self, p: DVec3) -> DVec3 {
        let d = p - self.origin;
        DVec3::new(d.dot(self.forward), d.dot(self.left), d.z)
    }

    /// A body-frame point in world coordinates.
    pub fn to_world(&self, p: DVec3) -> DVec3 {
        self.origin + p.x * self.forward + p.y * self.left + p.z * UP
    }
}

/// Reflects a body-frame point through the person's sagittal plane (y -> -y): a left arm
/// becomes a right arm.
pub fn mirror(p: DVec3) -> DVec3 {
    DVec3::new(p.x, -p.y, p.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shoulders_facing_world_y_give_a_body_frame_facing_y() {
        // Right shoulder at x = 1, left at x = 0.6: the person's left is world -x, so they
        // face world +y (left turned clockwise from above).
        let frame =
            BodyFrame::from_shoulders(DVec3::new(1.0, 2.0, 1.4), DVec3::new(0.6, 2.0, 1.41))
                .unwrap();
        assert!(frame.forward.abs_diff_eq(DVec3::Y, 1e-12));
        assert!(frame.left.abs_diff_eq(-DVec3::X, 1e-12));
        let shoulder = frame.to_body(DVec3::new(1.0, 2.0, 1.4));
        assert!(shoulder.abs_diff_eq(shoulder_position(1.4), 1e-12));
        let p = DVec3::new(0.3, -0.2, 0.9);
        assert!(frame.to_world(frame.to_body(p)).abs_diff_eq(p, 1e-12));
        // A point in front of the person has positive body x.
        assert!(frame.to_body(DVec3::new(1.0, 2.5, 1.0)).x > 0.0);
    }

    #[test]
    fn shoulders_one_behind_the_other_are_refused() {
        let err = BodyFrame::from_shoulders(DVec3::new(0.0, 0.0, 1.4), DVec3::new(0.0, 0.0, 1.2))
            .unwrap_err();
        assert!(err.to_string().contains("shoulders"), "{err}");
    }
}
