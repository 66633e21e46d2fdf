//! The adaptive catch in the simulated episode: a mis-aimed palm is brought onto the
//! predicted intercept inside the limits and catches; the same seed gives the same
//! episode.

use nalgebra::Vector3;
use xembody::data::{TaskParams, Trajectory};
use xembody::platform::catch_planner::{acceleration_room, cup_step};
use xembody::platform::AdaptiveCatch;
use xembody::rng::Rng;
use xembody::sim::expert::{cup_tool, plan};
use xembody::sim::interpolate::ControlSamples;
use xembody::sim::limits::check;
use xembody::sim::{Ball, Episode, EpisodeOptions, Panda, DOF};

/// An expert toss, and the time its ball is released and caught open loop.
fn expert(ball: Ball, item: u64) -> (Trajectory, f64, f64) {
    let panda = Panda::shipped().unwrap();
    let task = TaskParams::sample(&mut Rng::for_item(7, item), ball);
    let traj = plan(panda, &task).unwrap().trajectory;
    let out = Episode::run_with(panda, &traj, ball, &EpisodeOptions::default()).unwrap();
    assert!(out.success, "{:?}", out.failure);
    (traj, out.release_time.unwrap(), out.catch_time.unwrap())
}

/// `traj` with its cup moved sideways by `miss` m (about the base's z axis) from just after the release
/// to before the catch: a smooth joint offset (the planner's own least-squares step at
/// the catch posture), so the palm arrives `miss` beside where the ball comes down.
fn mis_aimed(traj: &Trajectory, ball: Ball, release: f64, catch: f64, miss: f64) -> Trajectory {
    let panda = Panda::shipped().unwrap();
    let frame_of = |t: f64| ((t / traj.dt).round() as usize).min(traj.steps() - 1);
    let at_catch = traj.frame(frame_of(catch));
    let q: [f64; DOF] = std::array::from_fn(|j| at_catch[j] as f64);
    let samples = ControlSamples::from_trajectory(traj, 1000.0).unwrap();
    let window = (release * 1000.0) as usize..(catch * 1000.0) as usize;
    let room = acceleration_room(&samples, window);
    let tool = cup_tool(panda, ball);
    // Sideways: along the circle about the base's z axis through the cup.
    let cup = (panda.forward_kinematics(&q) * tool).translation.vector;
    let sideways = Vector3::new(-cup.y, cup.x, 0.0).normalize() * miss;
    let step = cup_step(panda, &tool, &q, &sideways, 1e-2, &room);
    let (from, to) = (release + 0.02, catch - 0.06);
    let mut out = traj.clone();
    let dim = out.dim();
    for (f, frame) in out.values.chunks_mut(dim).enumerate() {
        let u = ((f as f64 * traj.dt - from) / (to - from)).clamp(0.0, 1.0);
        let blend = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
        for j in 0..DOF {
            frame[j] += (blend * step[j]) as f32;
        }
    }
    out
}

#[test]
fn a_palm_five_centimetres_off_is_brought_onto_the_intercept_and_catches() {
    let panda = Panda::shipped().unwrap();
    for (ball, item) in [(Ball::Light, 0), (Ball::Tennis, 1)] {
        let (traj, release, catch) = expert(ball, item);
        let off = mis_aimed(&traj, ball, release, catch, 0.05);
        // The mis-aimed command is itself inside the limits: only the aim is wrong.
        let limits = check(&off, ball).unwrap();
        assert!(limits.ok(), "{ball:?}: {limits}");
        let open = Episode::run_with(panda, &off, ball, &EpisodeOptions::default()).unwrap();
        assert!(!open.success, "{ball:?}: a 5 cm miss caught open loop");
        let options = EpisodeOptions {
            adaptive_catch: Some(AdaptiveCatch::bench(3).unwrap()),
            ..EpisodeOptions::default()
        };
        let closed = Episode::run_with(panda, &off, ball, &options).unwrap();
        let record = closed.platform.as_ref().unwrap();
        println!(
            "{ball:?}: open loop {:?}; closed loop {:?}, {} fused, {} plans of {} updates, {:.2} ms per update (max {:.2})",
            open.failure,
            closed.failure,
            record.fused,
            record.planner.planned,
            record.planner.updates,
            1e3 * record.planner.seconds / record.planner.updates.max(1) as f64,
            1e3 * record.planner.max_seconds
        );
        assert!(closed.success, "{ball:?}: {:?}", closed.failure);
        assert!(
            closed.aborted.is_none() && closed.limits.ok(),
            "{}",
            closed.limits
        );
        assert!(record.planner.planned >= 1);
        assert!(closed.catch_position_error.unwrap() < 0.03);
    }
}

#[test]
fn the_same_seed_gives_the_same_closed_loop_episode() {
    let panda = Panda::shipped().unwrap();
    let (traj, ..) = expert(Ball::Tennis, 2);
    let options = EpisodeOptions {
        adaptive_catch: Some(AdaptiveCatch::bench(9).unwrap()),
        ..EpisodeOptions::default()
    };
    let a = Episode::run_with(panda, &traj, Ball::Tennis, &options).unwrap();
    let b = Episode::run_with(panda, &traj, Ball::Tennis, &options).unwrap();
    assert_eq!(a.executed.values, b.executed.values);
    assert_eq!(a.catch_time, b.catch_time);
    let (ra, rb) = (a.platform.unwrap(), b.platform.unwrap());
    assert_eq!(ra.predictions, rb.predictions);
    assert_eq!((ra.fused, ra.missed), (rb.fused, rb.missed));
    assert!(a.success, "{:?}", a.failure);
}
