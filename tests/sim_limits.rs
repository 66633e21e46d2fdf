//! The limit check at 1 kHz and the bad-input errors of the episode runner.

use xembody::data::channels::Embodiment;
use xembody::data::Trajectory;
use xembody::sim::limits::{check, time_scale, DQ_MAX};
use xembody::sim::{Ball, Episode, EpisodeOptions, LimitKind};

const HOME: [f32; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.0];

/// Joint 2 swinging by `amp` rad at `hz` around HOME, 128 frames every `dt` s.
fn swing(amp: f64, hz: f64, dt: f64) -> Trajectory {
    let mut v = Vec::new();
    for i in 0..128 {
        let t = i as f64 * dt;
        let mut q = HOME;
        q[1] += (amp * (std::f64::consts::TAU * hz * t).sin()) as f32;
        v.extend_from_slice(&q);
        v.extend_from_slice(&[1.0, 0.0, 0.4, 0.0, 0.3]);
    }
    Trajectory::new(Embodiment::Robot, dt, v).unwrap()
}

#[test]
fn slow_motion_passes_and_fast_motion_is_reported() {
    // 0.2 rad at 0.5 Hz: peak speed 0.63 rad/s, acceleration 2.0 rad/s^2, jerk 6.2 rad/s^3.
    let slow = check(&swing(0.2, 0.5, 0.02), Ball::Light).unwrap();
    assert!(slow.ok(), "{slow}");
    assert!((slow.peak_ratio[1] - 0.2 * std::f64::consts::TAU * 0.5 / DQ_MAX[1]).abs() < 0.01);
    // 0.5 rad at 2 Hz: peak speed 6.28 rad/s > 2.175, acceleration 79 rad/s^2 > 7.5.
    let fast = check(&swing(0.5, 2.0, 0.02), Ball::Light).unwrap();
    assert!(!fast.ok());
    let v = fast
        .violations
        .iter()
        .find(|v| v.kind == LimitKind::Velocity)
        .unwrap();
    assert_eq!(v.joint, 1);
    assert!(
        (v.value.abs() - 0.5 * std::f64::consts::TAU * 2.0).abs() < 0.1,
        "{v}"
    );
    assert_eq!(v.limit.abs(), DQ_MAX[1]);
    assert!(fast.count(LimitKind::Acceleration) > 0);
    // 79 rad/s^2 on joint 2 needs far more than its 87 Nm (its inertia is over 1 kg m^2),
    // and a 2 Hz swing changes that torque faster than 1000 Nm/s.
    assert!(fast.count(LimitKind::Torque) > 0, "{fast}");
    assert!(fast.count(LimitKind::TorqueRate) > 0, "{fast}");
    // The first breach is where a 1 kHz controller would abort: no later than any worst
    // value, and a velocity breach starts before the peak speed of its stretch.
    let first = fast.first().unwrap();
    assert!(fast
        .violations
        .iter()
        .all(|v| v.start >= first.start && v.start <= v.time));
    assert_eq!(fast.count(LimitKind::Position), 0);
    // Only joint 2 moves (its acceleration loads the other joints' torques through the
    // mass matrix, so only the kinematic limits are joint 2's alone).
    let kinematic = [
        LimitKind::Position,
        LimitKind::Velocity,
        LimitKind::Acceleration,
        LimitKind::Jerk,
    ];
    assert!(fast
        .violations
        .iter()
        .filter(|v| kinematic.contains(&v.kind))
        .all(|v| v.joint == 1));
    // Time scaling makes it legal.
    let (scaled, k) = time_scale(&swing(0.5, 2.0, 0.02)).unwrap();
    assert!(k > 1.0);
    assert!(check(&scaled, Ball::Light).unwrap().ok());
}

#[test]
fn position_violation_names_joint_four_bound() {
    let mut t = swing(0.0, 1.0, 0.02);
    for f in 60..70 {
        t.values[f * 12 + 3] = 0.0; // joint 4 above its q_max of -0.0698
    }
    let r = check(&t, Ball::Light).unwrap();
    let v = r
        .violations
        .iter()
        .find(|v| v.kind == LimitKind::Position)
        .unwrap();
    assert_eq!(v.joint, 3);
    assert_eq!(v.limit, -0.0698);
}

#[test]
fn episode_rejects_bad_input() {
    let human = Trajectory::new(Embodiment::Human, 0.02, vec![0.0; 31 * 4]).unwrap();
    let err = Episode::run(&human, Ball::Light, &EpisodeOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("robot"), "{err}");
    let mut nan = swing(0.1, 1.0, 0.02);
    nan.values[5 * 12 + 2] = f32::NAN;
    let err = Episode::run(&nan, Ball::Light, &EpisodeOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("frame 5") && err.contains("panda_joint3"),
        "{err}"
    );
    let mut short = swing(0.1, 1.0, 0.02);
    short.values.truncate(12 * 5 + 3);
    assert!(Episode::run(&short, Ball::Light, &EpisodeOptions::default()).is_err());
}

#[test]
fn a_robot_that_never_opens_its_hand_fails_as_not_released() {
    let out = Episode::run(
        &swing(0.05, 0.5, 0.02),
        Ball::Tennis,
        &EpisodeOptions::default(),
    )
    .unwrap();
    assert!(!out.success);
    assert_eq!(out.failure.map(|f| f.name()), Some("not released"));
    assert!(out.held_at_end && !out.touched_table_or_floor);
    assert_eq!(out.executed.steps(), 128);
}

#[test]
fn a_velocity_breach_at_one_tick_aborts_the_episode_there_with_reason_limit() {
    // Joint 1 speeds up smoothly to 2.3 rad/s (limit 2.175) from t = 1 s over 0.25 s (peak
    // acceleration 13.8 of 15 rad/s^2), cruises and slows down again: only the velocity
    // limit breaks, from where 2.3 s(u) = 2.175 on the smooth step s.
    let dt = 0.02;
    let (v_top, ramp) = (2.3, 0.25);
    let speed = |t: f64| {
        let s = |u: f64| {
            let u = u.clamp(0.0, 1.0);
            u * u * (3.0 - 2.0 * u)
        };
        v_top * (s((t - 1.0) / ramp) - s((t - 1.4) / ramp))
    };
    let mut t = swing(0.0, 0.5, dt);
    let mut q = 0.0;
    for f in 0..128 {
        t.values[f * 12] = q as f32;
        // Position by the trapezoid rule on a fine grid.
        for k in 0..100 {
            let tk = f as f64 * dt + (k as f64 + 0.5) * dt / 100.0;
            q += speed(tk) * dt / 100.0;
        }
    }
    let report = check(&t, Ball::Tennis).unwrap();
    let first = report
        .first()
        .cloned()
        .expect("the fast segment breaks a limit");
    assert_eq!(
        (first.joint, first.kind),
        (0, LimitKind::Velocity),
        "{report}"
    );
    // u with 3u^2 - 2u^3 = 2.175 / 2.3, by bisection.
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..50 {
        let mid: f64 = 0.5 * (lo + hi);
        if mid * mid * (3.0 - 2.0 * mid) < DQ_MAX[0] / v_top {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let expected = 1.0 + ramp * lo;
    assert!(
        (first.start - expected).abs() < 3e-3,
        "{} vs {expected}",
        first.start
    );
    let out = Episode::run(&t, Ball::Tennis, &EpisodeOptions::default()).unwrap();
    assert!(!out.success);
    assert_eq!(out.failure.map(|f| f.name()), Some("limit"));
    assert_eq!(out.aborted.as_ref(), Some(&first));
    // The simulation stopped at the breach's tick (1 kHz), not at the end.
    assert!(
        (out.sim_time - first.start).abs() < 1.5e-3,
        "{} vs {}",
        out.sim_time,
        first.start
    );
}

#[test]
fn an_arm_resting_for_a_second_still_follows_its_command() {
    // rapier puts a body to sleep after 0.5 s at rest; a sleeping arm ignored its motors.
    let mut t = swing(0.0, 0.5, 0.02);
    for f in 60..128 {
        let s = ((f - 60) as f32 / 67.0).min(1.0);
        t.values[f * 12 + 3] += 0.2 * s * s * (3.0 - 2.0 * s);
    }
    let out = Episode::run(&t, Ball::Tennis, &EpisodeOptions::default()).unwrap();
    assert!(out.aborted.is_none(), "{:?}", out.aborted);
    let last = out.executed.frame(127)[3];
    assert!(
        (last - t.frame(127)[3]).abs() < 0.01,
        "{last} vs {}",
        t.frame(127)[3]
    );
}
