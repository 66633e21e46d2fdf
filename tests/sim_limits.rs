//! The limit check at 1 kHz and the bad-input errors of the episode runner.

use xembody::data::channels::Embodiment;
use xembody::data::Trajectory;
use xembody::sim::interpolate::ControlSamples;
use xembody::sim::limits::{
    check, check_samples, check_samples_from, first_breach_from, DDQ_MAX, DQ_MAX,
};
use xembody::sim::Panda;
use xembody::sim::{Ball, Episode, EpisodeOptions, LimitKind};

const HOME: [f32; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.0];

/// Joint 2 swinging by `amp` rad as `amp (1 - cos(2 pi hz t))` from HOME, `cycles` whole
/// periods over 128 frames every `dt` s (so it starts and ends at rest); returns it with
/// its frequency `hz`.
fn swing(amp: f64, cycles: f64, dt: f64) -> (Trajectory, f64) {
    let hz = cycles / (127.0 * dt);
    let mut v = Vec::new();
    for i in 0..128 {
        let t = i as f64 * dt;
        let mut q = HOME;
        q[1] += (amp * (1.0 - (std::f64::consts::TAU * hz * t).cos())) as f32;
        v.extend_from_slice(&q);
        v.extend_from_slice(&[1.0, 0.0, 0.4, 0.0, 0.3]);
    }
    (Trajectory::new(Embodiment::Robot, dt, v).unwrap(), hz)
}

/// Joint 1 at a constant 0.5 rad/s from the first of 128 frames every `dt` s to the last
/// (the others at HOME): inside every limit but for the steps from and to rest.
fn constant_speed(dt: f64) -> Trajectory {
    let mut t = swing(0.0, 1.0, dt).0;
    for f in 0..128 {
        t.values[f * 12] = (0.5 * f as f64 * dt) as f32;
    }
    t
}

#[test]
fn slow_motion_passes_and_fast_motion_is_reported() {
    // 0.2 rad at 0.39 Hz: peak speed 0.49 rad/s, acceleration 1.2 rad/s^2.
    let (slow, hz) = swing(0.2, 1.0, 0.02);
    let slow = check(&slow, Ball::Light).unwrap();
    assert!(slow.ok(), "{slow}");
    assert!((slow.peak_ratio[1] - 0.2 * std::f64::consts::TAU * hz / DQ_MAX[1]).abs() < 0.01);
    // 0.5 rad at 1.97 Hz: peak speed 6.2 rad/s > 2.175, acceleration 76 rad/s^2 > 7.5.
    let (fast, hz) = swing(0.5, 5.0, 0.02);
    let fast = check(&fast, Ball::Light).unwrap();
    assert!(!fast.ok());
    let v = fast
        .violations
        .iter()
        .find(|v| v.kind == LimitKind::Velocity)
        .unwrap();
    assert_eq!(v.joint, 1);
    assert!(
        (v.value.abs() - 0.5 * std::f64::consts::TAU * hz).abs() < 0.1,
        "{v}"
    );
    assert_eq!(v.limit.abs(), DQ_MAX[1]);
    assert!(fast.count(LimitKind::Acceleration) > 0);
    // 76 rad/s^2 on joint 2 needs far more than its 87 Nm (its inertia is over 1 kg m^2),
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
}

#[test]
fn a_trajectory_that_starts_or_ends_moving_breaks_the_acceleration_limit_there() {
    // Joint 1 moves at a constant 0.5 rad/s from the first frame to the last: well inside
    // the velocity limit, but the arm rests before the first command and holds the last,
    // so the speed is a step from and to zero at the two ends: 0.5 rad/s in 1 ms.
    let dt = 0.02;
    let t = constant_speed(dt);
    let report = check(&t, Ball::Light).unwrap();
    let steps: Vec<_> = report
        .violations
        .iter()
        .filter(|v| v.kind == LimitKind::Acceleration)
        .collect();
    assert_eq!(steps.len(), 2, "{report}");
    let end = 127.0 * dt;
    for (v, at) in steps.iter().zip([0.0, end]) {
        assert_eq!(v.joint, 0);
        assert!((v.time - at).abs() < 1e-9, "{v}");
        assert!((v.value.abs() - 0.5 / 1e-3).abs() < 1.0, "{v}");
        assert_eq!(v.limit.abs(), DDQ_MAX[0]);
    }
    assert_eq!(report.first().map(|v| v.time), Some(0.0));
    // Between the ends the motion is a straight line: nothing else is broken.
    assert_eq!(report.violations.len(), 2, "{report}");
}

#[test]
fn a_check_from_a_later_tick_sees_only_that_part_of_the_motion() {
    // The same constant-speed motion checked from tick 500, as an online re-plan checks
    // its window: the step from rest at tick 0 is not part of it, the stop at the end is,
    // and the torque rate at tick 500 comes from tick 499 (no false step from zero).
    let dt = 0.02;
    let t = constant_speed(dt);
    let panda = Panda::shipped().unwrap();
    let samples = ControlSamples::from_trajectory(&t, 1000.0).unwrap();
    let window = check_samples_from(panda, &samples, Ball::Light, 500);
    assert_eq!(window.violations.len(), 1, "{window}");
    let stop = &window.violations[0];
    assert_eq!(stop.kind, LimitKind::Acceleration);
    assert!((stop.time - 127.0 * dt).abs() < 1e-9, "{stop}");
    // From tick 0 it is the whole check.
    assert_eq!(
        check_samples_from(panda, &samples, Ball::Light, 0),
        check_samples(panda, &samples, Ball::Light)
    );
    // A window past the end is empty.
    assert!(check_samples_from(panda, &samples, Ball::Light, samples.len() + 5).ok());
}

#[test]
fn position_violation_names_joint_four_bound() {
    let mut t = swing(0.0, 1.0, 0.02).0;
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
    let mut nan = swing(0.1, 1.0, 0.02).0;
    nan.values[5 * 12 + 2] = f32::NAN;
    let err = Episode::run(&nan, Ball::Light, &EpisodeOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("frame 5") && err.contains("panda_joint3"),
        "{err}"
    );
    let mut short = swing(0.1, 1.0, 0.02).0;
    short.values.truncate(12 * 5 + 3);
    assert!(Episode::run(&short, Ball::Light, &EpisodeOptions::default()).is_err());
}

#[test]
fn a_robot_that_never_opens_its_hand_fails_as_not_released() {
    let out = Episode::run(
        &swing(0.05, 1.0, 0.02).0,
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
    let mut t = swing(0.0, 1.0, dt).0;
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
    let mut t = swing(0.0, 1.0, 0.02).0;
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

#[test]
fn the_first_breach_is_the_first_violation_of_the_check() {
    // On a fast swing (velocity, acceleration, torque breaches), a slow one (none) and a
    // motion that starts moving (a step from rest), from several starting ticks.
    let panda = Panda::shipped().unwrap();
    let (fast, _) = swing(0.5, 5.0, 0.02);
    let (slow, _) = swing(0.2, 1.0, 0.02);
    let moving = constant_speed(0.02);
    for traj in [&fast, &slow, &moving] {
        let samples = ControlSamples::from_trajectory(traj, 1000.0).unwrap();
        for first in [0, 1, 300, 1700, samples.len() - 1] {
            let report = check_samples_from(panda, &samples, Ball::Tennis, first);
            let want = report.first().map(|v| {
                let at = report
                    .violations
                    .iter()
                    .filter(|w| (w.start - v.start).abs() < 1e-12)
                    .map(|w| (w.joint, w.kind))
                    .collect::<Vec<_>>();
                ((v.start * 1000.0).round() as usize, at)
            });
            let got = first_breach_from(panda, &samples, Ball::Tennis, first);
            match (want, got) {
                (None, None) => {}
                (Some((tick, at)), Some((t, joint, kind))) => {
                    assert_eq!(t, tick, "from {first}");
                    assert!(
                        at.contains(&(joint, kind)),
                        "from {first}: {joint} {kind:?} not in {at:?}"
                    );
                }
                (w, g) => panic!("from {first}: check {w:?}, first breach {g:?}"),
            }
        }
    }
}
