//! The Franka Panda's published joint-space limits: what libfranka's 1 kHz controller
//! refuses when a commanded joint signal exceeds them. Values from Franka's
//! "Robot and interface specifications"
//! (<https://frankaemika.github.io/docs/control_parameters.html>). The check of
//! trajectories against them is `sim::limits`.

/// Number of actuated arm joints.
pub const DOF: usize = 7;

/// Standard gravity, m/s^2.
pub const GRAVITY: f64 = 9.81;

/// Lowest joint angles, rad.
pub const Q_MIN: [f64; DOF] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Highest joint angles, rad (joint 4 never reaches 0).
pub const Q_MAX: [f64; DOF] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Largest joint speeds, rad/s.
pub const DQ_MAX: [f64; DOF] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Largest joint accelerations, rad/s^2.
pub const DDQ_MAX: [f64; DOF] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Largest joint jerks, rad/s^3.
pub const DDDQ_MAX: [f64; DOF] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];
/// Largest joint torques, Nm.
pub const TAU_MAX: [f64; DOF] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Largest rate of change of joint torque, Nm/s (libfranka's `kMaxTorqueRate`).
pub const TAU_RATE_MAX: [f64; DOF] = [1000.0; DOF];
