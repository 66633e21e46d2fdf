//! The camera frame a demonstration is observed in, and the tracker's measurement noise.
//!
//! A depth-camera pose tracker reports keypoints in its own frame. Rigs differ from one
//! recording to the next, so every demonstration is seen through a slightly different
//! rigid transform of the body frame: a yaw about the vertical, a small tilt (a camera that
//! is not perfectly level) and an offset. Frames stay gravity-aligned up to that tilt, as
//! trackers that fuse an IMU report them.

use glam::{DQuat, DVec3};

use crate::rng::Rng;

/// How much the camera frame and the measurement noise vary between demonstrations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraModel {
    /// Yaw of the camera about the vertical, uniform in +-this, rad.
    pub yaw_range: f64,
    /// Standard deviation of the camera's pitch and roll, rad.
    pub tilt_sigma: f64,
    /// Offset of the body frame's origin in the camera frame, uniform in +-this per axis, m.
    pub offset_range: f64,
    /// Standard deviation of the Gaussian noise on each keypoint coordinate, m.
    pub keypoint_noise: f64,
    /// Standard deviation of the Gaussian noise on each ball coordinate, m.
    pub ball_noise: f64,
    /// Step positions are reported in (trackers report fixed-point millimetres or finer), m;
    /// 0 reports them unrounded. Short decimals also keep JSON files small.
    pub position_resolution: f64,
    /// Step the tracker's joint angles are reported in, rad; 0 reports them unrounded.
    pub angle_resolution: f64,
}

impl Default for CameraModel {
    /// A few millimetres of keypoint noise, as reported for depth-camera skeleton trackers
    /// at about 1 to 2 m range; rig placement varying by +-20 degrees and +-10 cm.
    fn default() -> Self {
        Self {
            yaw_range: 0.35,
            tilt_sigma: 0.03,
            offset_range: 0.10,
            keypoint_noise: 0.003,
            ball_noise: 0.002,
            position_resolution: 1e-4,
            angle_resolution: 1e-4,
        }
    }
}

impl CameraModel {
    /// A noise-free camera that reports exact values (for checking the model's geometry
    /// and physics exactly).
    pub fn noiseless(self) -> Self {
        Self {
            keypoint_noise: 0.0,
            ball_noise: 0.0,
            position_resolution: 0.0,
            angle_resolution: 0.0,
            ..self
        }
    }

    /// Rounds `x` to a multiple of `step` (unchanged for `step` 0).
    pub fn quantize(x: f64, step: f64) -> f64 {
        if step > 0.0 {
            (x / step).round() * step
        } else {
            x
        }
    }
}

/// A rigid transform from the body frame to one demonstration's camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFrame {
    /// Rotation from body to camera axes.
    pub rotation: DQuat,
    /// Position of the body frame's origin in the camera frame, m.
    pub translation: DVec3,
}

impl CameraFrame {
    /// Draws a camera placement from `model`.
    pub fn sample(model: &CameraModel, rng: &mut Rng) -> Self {
        let yaw = rng.range(-model.yaw_range, model.yaw_range);
        let pitch = rng.gaussian(0.0, model.tilt_sigma);
        let roll = rng.gaussian(0.0, model.tilt_sigma);
        let r = model.offset_range;
        let translation = DVec3::new(rng.range(-r, r), rng.range(-r, r), rng.range(-r, r));
        let rotation = DQuat::from_rotation_z(yaw)
            * DQuat::from_rotation_y(pitch)
            * DQuat::from_rotation_x(roll);
        Self {
            rotation,
            translation,
        }
    }

    /// A body-frame point in camera coordinates.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// A body-frame direction in camera coordinates.
    pub fn rotate(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }
}
