//! Hand-eye calibration as data: the camera's pose in the robot base frame.
//!
//! A calibration (for example from a hand-eye routine with a marker on the flange) is
//! stored as a small JSON file:
//!
//! ```json
//! {
//!   "parent": "panda_link0",
//!   "child": "camera_color_optical_frame",
//!   "translation": [1.55, 0.35, 0.95],
//!   "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]
//! }
//! ```
//!
//! `translation` (m) and `quaternion_xyzw` (unit, Hamilton convention, as ROS's tf2) give
//! the pose of the camera's optical frame (x right, y down, z forward) in the base frame:
//! a point `p_cam` seen by the camera is at `R p_cam + t` in panda_link0.

use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The frame every calibration maps into.
pub const BASE_FRAME: &str = "panda_link0";

/// The camera's pose in the robot base frame.
#[derive(Clone, Debug, PartialEq)]
pub struct HandEye {
    /// Name of the camera frame (the detections' frame).
    pub camera_frame: String,
    /// Maps camera coordinates into panda_link0.
    pub camera_to_base: Isometry3<f64>,
}

/// The file's layout.
#[derive(Serialize, Deserialize)]
struct HandEyeFile {
    parent: String,
    child: String,
    translation: [f64; 3],
    quaternion_xyzw: [f64; 4],
}

impl HandEye {
    /// A calibration from a pose.
    pub fn new(camera_frame: impl Into<String>, camera_to_base: Isometry3<f64>) -> HandEye {
        HandEye {
            camera_frame: camera_frame.into(),
            camera_to_base,
        }
    }

    /// The camera at `eye` (base frame) with its optical axis towards `target`, image
    /// rows along the world's -z as far as the axis allows (a camera mounted upright).
    pub fn looking_at(eye: Point3<f64>, target: Point3<f64>) -> Result<HandEye> {
        let forward = target - eye;
        if forward.norm() < 1e-9 {
            return Err(Error::invalid("hand-eye", "eye and target coincide"));
        }
        let z = forward.normalize();
        let down = nalgebra::Vector3::new(0.0, 0.0, -1.0);
        let x = down.cross(&z);
        if x.norm() < 1e-6 {
            return Err(Error::invalid(
                "hand-eye",
                "a camera looking straight up or down has no upright orientation",
            ));
        }
        let x = x.normalize();
        let y = z.cross(&x);
        let rotation = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        Ok(HandEye::new(
            "camera_color_optical_frame",
            Isometry3::from_parts(
                Translation3::from(eye.coords),
                UnitQuaternion::from_rotation_matrix(&rotation),
            ),
        ))
    }

    /// A camera-frame point in panda_link0.
    pub fn to_base(&self, p_camera: &Point3<f64>) -> Point3<f64> {
        self.camera_to_base * p_camera
    }

    /// A panda_link0 point in the camera frame.
    pub fn to_camera(&self, p_base: &Point3<f64>) -> Point3<f64> {
        self.camera_to_base.inverse_transform_point(p_base)
    }

    /// Reads a calibration file; errors name the file and the field that is wrong.
    pub fn read(path: &Path) -> Result<HandEye> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        HandEye::parse(&text, path)
    }

    /// The calibration shipped with the crate (`assets/platform/hand_eye.json`): the
    /// camera of the simulated bench, 1.1 m from the toss, in front of and above it,
    /// looking down at about 60 degrees (the ball in flight is above the hand, so the hand
    /// rarely hides it, and the stereo depth error lies mostly along the vertical).
    pub fn bench() -> Result<HandEye> {
        HandEye::parse(
            include_str!("../../assets/platform/hand_eye.json"),
            Path::new("assets/platform/hand_eye.json"),
        )
    }

    /// Parses the text of a calibration file (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<HandEye> {
        HandEye::parse_in(text, path, BASE_FRAME)
    }

    /// Reads a camera pose in another parent frame than panda_link0 (a human recording's
    /// gravity-aligned world, for example); `to_base` then maps into that frame.
    pub fn read_in(path: &Path, parent: &str) -> Result<HandEye> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        HandEye::parse_in(&text, path, parent)
    }

    /// Parses a camera pose whose parent frame must be `parent`.
    pub fn parse_in(text: &str, path: &Path, parent: &str) -> Result<HandEye> {
        let file: HandEyeFile = serde_json::from_str(text)
            .map_err(|e| Error::format(path, format!("not a hand-eye calibration: {e}")))?;
        if file.parent != parent {
            return Err(Error::format(
                path,
                format!("parent frame is {:?}; expected {parent:?}", file.parent),
            ));
        }
        if file.translation.iter().any(|v| !v.is_finite()) {
            return Err(Error::format(path, "translation is not finite"));
        }
        let [x, y, z, w] = file.quaternion_xyzw;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        // A hand-typed or truncated quaternion is renormalised; one far from unit is a
        // different convention or a typo, and guessing would silently rotate the world.
        if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
            return Err(Error::format(
                path,
                format!("quaternion_xyzw has norm {norm:.6}; expected a unit quaternion"),
            ));
        }
        let [tx, ty, tz] = file.translation;
        Ok(HandEye::new(
            file.child,
            Isometry3::from_parts(
                Translation3::new(tx, ty, tz),
                UnitQuaternion::from_quaternion(q),
            ),
        ))
    }

    /// Writes the calibration file atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.write_in(path, BASE_FRAME)
    }

    /// Writes the camera pose with `parent` as its parent frame (see [`HandEye::read_in`]).
    pub fn write_in(&self, path: &Path, parent: &str) -> Result<()> {
        let t = self.camera_to_base.translation.vector;
        let q = self.camera_to_base.rotation.quaternion();
        let file = HandEyeFile {
            parent: parent.into(),
            child: self.camera_frame.clone(),
            translation: [t.x, t.y, t.z],
            quaternion_xyzw: [q.i, q.j, q.k, q.w],
        };
        let text = serde_json::to_string_pretty(&file)
            .map_err(|e| Error::invalid("hand-eye", e.to_string()))?;
        write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn temp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("xembody-handeye-{}-{name}", std::process::id()))
    }

    #[test]
    fn a_known_transform_maps_points_and_survives_the_file() {
        // Camera 1.5 m in front of the base at 1 m height, facing back and down at the
        // workspace: a point on its optical axis lands on the target.
        let eye = Point3::new(1.5, 0.0, 1.0);
        let target = Point3::new(0.5, 0.0, 0.5);
        let cal = HandEye::looking_at(eye, target).unwrap();
        let ahead = Point3::new(0.0, 0.0, (target - eye).norm());
        assert!((cal.to_base(&ahead) - target).norm() < 1e-12);
        // Image x (right) points to the base's +y when the camera faces -x (its right is
        // forward x up = (-1, 0, 0) x (0, 0, 1)), image y (down) has a -z component.
        let right = cal.to_base(&Point3::new(1.0, 0.0, 0.0)) - eye;
        assert!(
            (right - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12,
            "{right}"
        );
        let down = cal.to_base(&Point3::new(0.0, 1.0, 0.0)) - eye;
        assert!(down.z < -0.8 && down.y.abs() < 1e-12, "{down}");
        // Round trip: base -> camera -> base, and through the file.
        let p = Point3::new(0.7, -0.2, 0.45);
        assert!((cal.to_base(&cal.to_camera(&p)) - p).norm() < 1e-12);
        let path = temp("roundtrip.json");
        cal.write(&path).unwrap();
        let back = HandEye::read(&path).unwrap();
        assert_eq!(back.camera_frame, cal.camera_frame);
        assert!((back.to_camera(&p) - cal.to_camera(&p)).norm() < 1e-12);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn the_shipped_calibration_is_the_bench_camera() {
        let shipped = HandEye::bench().unwrap();
        let want =
            HandEye::looking_at(Point3::new(1.2, 0.2, 1.45), Point3::new(0.7, 0.0, 0.5)).unwrap();
        for p in [Point3::new(0.7, 0.0, 0.5), Point3::new(0.5, -0.3, 0.9)] {
            assert!((shipped.to_camera(&p) - want.to_camera(&p)).norm() < 1e-8);
        }
    }

    #[test]
    fn bad_files_name_what_is_wrong() {
        let path = temp("bad.json");
        let cases = [
            (
                r#"{"parent": "world", "child": "cam", "translation": [0,0,0], "quaternion_xyzw": [0,0,0,1]}"#,
                "parent frame",
            ),
            (
                r#"{"parent": "panda_link0", "child": "cam", "translation": [0,0,0], "quaternion_xyzw": [0,0,0,2]}"#,
                "norm 2",
            ),
            (
                r#"{"parent": "panda_link0", "child": "cam", "translation": [0,0]}"#,
                "not a hand-eye",
            ),
        ];
        for (text, needle) in cases {
            std::fs::write(&path, text).unwrap();
            let err = HandEye::read(&path).unwrap_err().to_string();
            assert!(err.contains(needle), "{err}");
            assert!(err.contains("bad.json"), "{err}");
        }
        std::fs::remove_file(&path).unwrap();
        assert!(HandEye::read(&path).is_err());
    }
}
