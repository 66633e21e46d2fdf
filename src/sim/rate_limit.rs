//! A rate limiter with the semantics of libfranka's `franka::limitRate` for joint
//! positions: the commanded signal is clamped tick by tick so that its velocity,
//! acceleration and jerk (difference quotients at 1 kHz against the previous *limited*
//! command) stay within the Panda's limits.
//!
//! Per joint and tick, with the last limited position p, velocity v and acceleration a
//! (the robot starts at rest), and the limits V, A, J:
//! 1. the commanded velocity is (q_cmd - p) / dt;
//! 2. its jerk ((q_cmd velocity - v) / dt - a) / dt is clamped to [-J, J], giving an
//!    acceleration a + jerk dt;
//! 3. that acceleration is clamped to [max(-A, (J / A)(-V - v)), min(A, (J / A)(V - v))],
//!    which brakes the velocity before it reaches +-V;
//! 4. the limited velocity is v + a dt and the limited position p + v dt.
//!
//! The limiter does not clamp positions (libfranka neither), so a command beyond a joint's
//! range is still refused by the limit check. The limits are the datasheet values less
//! libfranka's `kLimitEps` = 1e-3, as in its `rate_limiting.h`.

use super::interpolate::ControlSamples;
use super::limits::{DDDQ_MAX, DDQ_MAX, DQ_MAX};
use super::panda::DOF;

/// Margin below each datasheet limit the limiter aims for (libfranka's `kLimitEps`).
pub const LIMIT_EPS: f64 = 1e-3;

/// The state the limiter carries from tick to tick for one joint.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointRateState {
    /// Last limited position, rad.
    pub position: f64,
    /// Last limited velocity, rad/s.
    pub velocity: f64,
    /// Last limited acceleration, rad/s^2.
    pub acceleration: f64,
}

/// One tick of the limiter for one joint: the limited state after commanding `commanded`
/// (rad), with the limits `max_velocity`, `max_acceleration`, `max_jerk` and tick `dt` (s).
pub fn limit_tick(
    last: JointRateState,
    commanded: f64,
    (max_velocity, max_acceleration, max_jerk): (f64, f64, f64),
    dt: f64,
) -> JointRateState {
    let commanded_velocity = (commanded - last.position) / dt;
    let jerk = ((commanded_velocity - last.velocity) / dt - last.acceleration) / dt;
    let jerk = jerk.clamp(-max_jerk, max_jerk);
    let ratio = max_jerk / max_acceleration;
    let upper = (ratio * (max_velocity - last.velocity)).min(max_acceleration);
    let lower = (ratio * (-max_velocity - last.velocity)).max(-max_acceleration);
    // `upper >= lower` while |v| <= V, which the limiter itself keeps; max/min keep the
    // clamp well defined for a start state outside the limits.
    let acceleration = (last.acceleration + jerk * dt).min(upper).max(lower);
    let velocity = last.velocity + acceleration * dt;
    JointRateState {
        position: last.position + velocity * dt,
        velocity,
        acceleration,
    }
}

/// The 1 kHz commands of `samples` after the rate limiter, with velocity, acceleration and
/// jerk the limited signal's own difference quotients; synergies pass unchanged.
pub fn limit_rate(samples: &ControlSamples) -> ControlSamples {
    let mut out = samples.clone();
    let Some(first) = samples.q.first() else {
        return out;
    };
    let dt = samples.dt;
    let mut state: [JointRateState; DOF] = std::array::from_fn(|j| JointRateState {
        position: first[j],
        ..JointRateState::default()
    });
    out.qd[0] = [0.0; DOF];
    out.qdd[0] = [0.0; DOF];
    out.qddd[0] = [0.0; DOF];
    for k in 1..samples.len() {
        for j in 0..DOF {
            let limits = (
                DQ_MAX[j] - LIMIT_EPS,
                DDQ_MAX[j] - LIMIT_EPS,
                DDDQ_MAX[j] - LIMIT_EPS,
            );
            let next = limit_tick(state[j], samples.q[k][j], limits, dt);
            out.q[k][j] = next.position;
            out.qd[k][j] = next.velocity;
            out.qdd[k][j] = next.acceleration;
            out.qddd[k][j] = (next.acceleration - state[j].acceleration) / dt;
            state[j] = next;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: (f64, f64, f64) = (2.0, 10.0, 5000.0);
    const DT: f64 = 1e-3;

    fn run(commands: &[f64]) -> Vec<JointRateState> {
        let mut s = JointRateState::default();
        commands
            .iter()
            .map(|c| {
                s = limit_tick(s, *c, LIMITS, DT);
                s
            })
            .collect()
    }

    #[test]
    fn a_small_step_within_the_limits_passes_unchanged() {
        // 1e-9 rad in one tick: velocity 1e-6 rad/s, acceleration 1e-3, jerk 1 rad/s^3.
        let out = run(&[1e-9]);
        assert!((out[0].position - 1e-9).abs() < 1e-18);
    }

    #[test]
    fn a_step_command_is_taken_at_the_jerk_limit_first() {
        // A step of 0.1 rad from rest: the first tick's jerk is (100 / dt - 0) / dt, clamped
        // to 5000, so a = 5000 * 1e-3 = 5 rad/s^2, v = 5e-3 rad/s, p = 5e-6 rad.
        let out = run(&[0.1]);
        assert!((out[0].acceleration - 5.0).abs() < 1e-12);
        assert!((out[0].velocity - 5e-3).abs() < 1e-12);
        assert!((out[0].position - 5e-6).abs() < 1e-15);
        // Second tick: the jerk is still clamped: a = 10 (the acceleration limit, also the
        // safe bound (J / A)(V - v) = 500 * 1.995 is far above), v = 0.015, p = 2e-5.
        let out = run(&[0.1, 0.1]);
        assert!((out[1].acceleration - 10.0).abs() < 1e-12);
        assert!((out[1].velocity - 0.015).abs() < 1e-12);
        assert!((out[1].position - 2e-5).abs() < 1e-15);
    }

    #[test]
    fn a_far_step_never_breaks_a_limit() {
        let out = run(&vec![1.0; 3000]);
        let mut last = JointRateState::default();
        for (k, s) in out.iter().enumerate() {
            assert!(s.velocity.abs() <= LIMITS.0 + 1e-9, "tick {k}: {s:?}");
            assert!(s.acceleration.abs() <= LIMITS.1 + 1e-9, "tick {k}: {s:?}");
            let jerk = (s.acceleration - last.acceleration) / DT;
            assert!(jerk.abs() <= LIMITS.2 + 1e-6, "tick {k}: jerk {jerk}");
            last = *s;
        }
        // It does not settle (the limiter has no look-ahead and overshoots), but it cruises
        // at the velocity limit on the way: accelerating from rest at 10 rad/s^2 takes
        // 0.2 s and 0.2 rad, so 1 rad is not reached before about 0.6 s.
        assert!(out[300].velocity > 1.9);
        assert!(out[300].position < 0.7);
    }

    #[test]
    fn a_ramp_start_is_a_velocity_step_taken_like_a_position_step() {
        // q = t (1 rad/s from the first tick): the first tick's commanded velocity jumps
        // from 0 to 1 rad/s, a jerk of 1e6 rad/s^3, clamped to 5000: the same first tick
        // as a step. libfranka's limiter has no look-ahead, so it then lags and overshoots.
        let commands: Vec<f64> = (1..=100).map(|k| k as f64 * DT).collect();
        let out = run(&commands);
        assert!((out[0].acceleration - 5.0).abs() < 1e-12);
        assert!((out[0].position - 5e-6).abs() < 1e-15);
        assert!(out[99].position < commands[99]);
    }

    #[test]
    fn a_command_inside_the_limits_passes_unchanged() {
        // q = t^2 / 2: velocity up to 1 rad/s, acceleration 1 rad/s^2, first-tick jerk
        // 500 rad/s^3, all inside; the limiter must return it exactly.
        let commands: Vec<f64> = (1..=1000).map(|k| 0.5 * (k as f64 * DT).powi(2)).collect();
        let out = run(&commands);
        for (s, c) in out.iter().zip(&commands) {
            assert!((s.position - c).abs() < 1e-12, "{s:?} vs {c}");
        }
    }

    #[test]
    fn a_ramp_above_the_velocity_limit_is_held_at_the_limit() {
        // 3 rad/s commanded, 2 rad/s allowed: the velocity climbs to 2 and stays there.
        let commands: Vec<f64> = (1..=2000).map(|k| 3.0 * k as f64 * DT).collect();
        let out = run(&commands);
        assert!((out[1999].velocity - 2.0).abs() < 1e-9);
        assert!(out.iter().all(|s| s.velocity <= 2.0 + 1e-12));
    }
}
