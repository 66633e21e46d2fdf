//! The platform around the arm, as in the paper's experimental setup: a depth camera that
//! detects the ball, the hand-eye calibration that carries its detections into the robot
//! frame, an extended Kalman filter that tracks the ball in flight and predicts where it
//! comes down, and the adaptive catch planner that re-plans the arm towards that point
//! inside the limits, run in the episode's 1 kHz loop by [`ClosedLoop`].

pub mod ball_tracker;
pub mod ballistic;
pub mod calibration;
pub mod camera;
pub mod catch_planner;
pub mod closed_loop;
pub mod quintic;

pub use ball_tracker::{BallEstimate, BallTracker, Intercept, TrackerConfig, UpdateOutcome};
pub use ballistic::Ballistic;
pub use calibration::HandEye;
pub use camera::{DepthCamera, Detection, Intrinsics, Occluder, StereoDepthNoise};
pub use catch_planner::{CatchPlanner, CatchPlannerConfig, PlanOutcome, PlannerStats};
pub use closed_loop::{AdaptiveCatch, ClosedLoop, PlatformRecord, PredictionError};
