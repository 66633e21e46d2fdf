//! The platform around the arm, as in the paper's experimental setup: a depth camera that
//! detects the ball, the hand-eye calibration that carries its detections into the robot
//! frame, and an extended Kalman filter that tracks the ball in flight and predicts
//! where it comes down.

pub mod ball_tracker;
pub mod ballistic;
pub mod calibration;
pub mod camera;

pub use ball_tracker::{BallEstimate, BallTracker, Intercept, TrackerConfig, UpdateOutcome};
pub use ballistic::Ballistic;
pub use calibration::HandEye;
pub use camera::{DepthCamera, Detection, Intrinsics, Occluder, StereoDepthNoise};
