//! The simulator's results are pinned: a fixed batch of episodes (scripted-expert tosses
//! per ball, as planned and perturbed until some fail, open loop, through the rate limiter
//! and with the adaptive catch) must give the same outcome and the same state bits as the
//! code they were recorded from. A speed-up of the simulation that changes what it
//! computes fails here (issue 18 item 3).
//!
//! To re-record after an intended change of the physics, run this test with
//! `--show-output`, check that every outcome is still the one in [`PINNED`], and copy the
//! printed table (say in the commit which bits moved and why).

use xembody::data::channels::ROBOT_DIM;
use xembody::data::{TaskParams, Trajectory};
use xembody::eval::execution::Execution;
use xembody::rng::Rng;
use xembody::sim::expert::plan;
use xembody::sim::perturbation::Perturbation;
use xembody::sim::{Ball, Episode, EpisodeOptions, EpisodeOutcome, Panda};

/// One pinned episode: its label, its outcome ("success" or the failure's name) and the
/// hash of its state bits (see [`state_hash`]).
type Pin = (&'static str, &'static str, u64);

/// Recorded at 87f13e3 (before the simulation speed-up of issue 18 item 3). The two
/// "limit" episodes were re-recorded when the limit check's inverse dynamics became the
/// recursive Newton-Euler algorithm: the torque recorded with their abort moved in its
/// last bits; with that value left out of the hash, all 24 hashes were unchanged. All 24
/// were re-recorded when the flange and the hand were folded into link 7's rigid body
/// (`sim::fold_fixed`: the same rigid assembly in fewer multibody links, so rounding
/// moved every state's bits); every outcome stayed the one recorded here. All 24 again
/// when the feedforward became the recursive Newton-Euler sum (`feedforward_torques`): the
/// peak torque fractions moved in their last bits; with them left out of the hash, all 24
/// hashes were unchanged, so every executed state kept its bits.
const PINNED: [Pin; 24] = [
    (
        "light task0 as planned, open loop",
        "success",
        0x59c35c3c868b3db3,
    ),
    (
        "light task1 as planned, open loop",
        "success",
        0xa4941f95b4430d2e,
    ),
    (
        "light task2 as planned, open loop",
        "success",
        0x7abaa831159e9c23,
    ),
    (
        "light task0 25-frame moving average, open loop",
        "limit",
        0xbd8402b519867df5,
    ),
    (
        "light task0 +0.12 rad on every joint, open loop",
        "touched something else",
        0x11bb0e123e8167bc,
    ),
    (
        "light task0 10-frame delay, open loop",
        "success",
        0xedc624ecba06c0b9,
    ),
    (
        "light task0 +0.5 rad on every joint, open loop",
        "touched something else",
        0x67f493c294ae6157,
    ),
    (
        "light task2 hand never opens, open loop",
        "not released",
        0x4e3bb02f56e61b1a,
    ),
    (
        "light task2 hand never closes again, open loop",
        "touched something else",
        0xffff65d479c96dbc,
    ),
    (
        "light task1 as planned, rate limiter",
        "success",
        0x4133cf6efcddf208,
    ),
    (
        "light task0 as planned, adaptive catch",
        "success",
        0x45b552c77500e813,
    ),
    (
        "light task0 10-frame delay, adaptive catch",
        "success",
        0x96b14dc4bcdd0213,
    ),
    (
        "tennis task0 as planned, open loop",
        "success",
        0x61092f26d209a06e,
    ),
    (
        "tennis task1 as planned, open loop",
        "success",
        0xa46c38f742fd51a4,
    ),
    (
        "tennis task2 as planned, open loop",
        "success",
        0xfb2f307a7288600a,
    ),
    (
        "tennis task0 25-frame moving average, open loop",
        "limit",
        0x152437b5c4893914,
    ),
    (
        "tennis task0 +0.12 rad on every joint, open loop",
        "success",
        0xf5360fe2c603d8bc,
    ),
    (
        "tennis task0 10-frame delay, open loop",
        "success",
        0x921732dfbc095926,
    ),
    (
        "tennis task0 +0.5 rad on every joint, open loop",
        "touched something else",
        0x98511998b2c50d2b,
    ),
    (
        "tennis task2 hand never opens, open loop",
        "not released",
        0x0f4f64d9c3a52d9e,
    ),
    (
        "tennis task2 hand never closes again, open loop",
        "touched something else",
        0x3e3f294fb56077d9,
    ),
    (
        "tennis task1 as planned, rate limiter",
        "success",
        0xc5b6c8748ae1f160,
    ),
    (
        "tennis task0 as planned, adaptive catch",
        "success",
        0xde815ea9efa0b6e1,
    ),
    (
        "tennis task0 10-frame delay, adaptive catch",
        "success",
        0x9b887168d2527279,
    ),
];

/// FNV-1a over 64-bit words.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn f64(&mut self, v: f64) {
        self.word(v.to_bits());
    }
    fn opt(&mut self, v: Option<f64>) {
        match v {
            None => self.word(u64::MAX),
            Some(v) => self.f64(v),
        }
    }
}

/// Hash of everything an episode computed from the physics, bit for bit: the executed
/// frames (measured joints and the ball at the 128 frame times, f32), the ball-height
/// record (every 5 ms, f64), release, apex, flight, catch, contacts, peak torques and
/// tracking errors, the command as executed, and the adaptive catch's detections,
/// predictions and first plan (its wall-clock timings excluded).
fn state_hash(out: &EpisodeOutcome) -> u64 {
    let mut h = Fnv::new();
    h.word(u64::from(out.success));
    for v in out.executed.values.iter().chain(&out.commanded.values) {
        h.word(u64::from(v.to_bits()));
    }
    for (t, z) in &out.ball_height {
        h.f64(*t);
        h.f64(*z);
    }
    for v in [
        out.release_time,
        out.release_height,
        out.apex_above_release,
        out.catch_time,
        out.catch_position_error,
    ] {
        h.opt(v);
    }
    h.f64(out.longest_flight);
    h.f64(out.rise_in_palm);
    h.f64(out.sim_time);
    h.word(u64::from(out.touched_table_or_floor));
    h.word(u64::from(out.touched_arm));
    h.word(u64::from(out.held_at_end));
    for v in out
        .peak_torque_fraction
        .iter()
        .chain(&out.peak_tracking_error)
    {
        h.f64(*v);
    }
    if let Some(a) = &out.aborted {
        h.word(a.joint as u64);
        h.f64(a.start);
        h.f64(a.value);
    }
    if let Some(p) = &out.platform {
        h.word(p.fused as u64);
        h.word(p.rejected as u64);
        h.word(p.missed as u64);
        h.word(p.first_plan_tick.map_or(u64::MAX, |t| t as u64));
        for (t, tc, c) in &p.predictions {
            h.f64(*t);
            h.f64(*tc);
            for v in c.coords.iter() {
                h.f64(*v);
            }
        }
    }
    h.0
}

/// One episode of the batch: label, ball, trajectory, execution and trial index (which
/// seeds the adaptive catch's camera noise).
type Run = (String, Ball, Trajectory, Execution, usize);

/// The fixed batch: (label, ball, trajectory, execution). Per ball: three sampled tasks
/// as planned (open loop); the first task under a 25-frame moving average, a 0.12 rad
/// joint offset, a 10-frame delay and a 0.5 rad offset (tosses that fail in different
/// ways); the third task with the hand never opening, and never closing again after
/// the release; the second task through the rate limiter; the first task and its delayed toss
/// with the adaptive catch.
fn batch(panda: &Panda) -> Vec<Run> {
    let mut out = Vec::new();
    for ball in Ball::ALL {
        let planned: Vec<_> = (0..3)
            .map(|i| {
                let task = TaskParams::sample(&mut Rng::for_item(18, i), ball);
                plan(panda, &task).unwrap().trajectory
            })
            .collect();
        let name = ball.name();
        for (i, t) in planned.iter().enumerate() {
            out.push((
                format!("{name} task{i} as planned, open loop"),
                ball,
                t.clone(),
                Execution::OpenLoop,
                i,
            ));
        }
        for p in [
            Perturbation::MovingAverage(25),
            Perturbation::JointOffset(0.12),
            Perturbation::Delay(10),
            Perturbation::JointOffset(0.5),
        ] {
            out.push((
                format!("{name} task0 {}, open loop", p.name()),
                ball,
                p.apply(&planned[0]).unwrap(),
                Execution::OpenLoop,
                0,
            ));
        }
        // The hand: never opened, and opened but never closed again.
        let mut closed = planned[2].clone();
        let mut open_after = planned[2].clone();
        let mut released = false;
        for (c, o) in closed
            .values
            .chunks_mut(ROBOT_DIM)
            .zip(open_after.values.chunks_mut(ROBOT_DIM))
        {
            c[7] = 1.0;
            released |= o[7] < 0.4;
            if released {
                o[7] = 0.0;
            }
        }
        out.push((
            format!("{name} task2 hand never opens, open loop"),
            ball,
            closed,
            Execution::OpenLoop,
            2,
        ));
        out.push((
            format!("{name} task2 hand never closes again, open loop"),
            ball,
            open_after,
            Execution::OpenLoop,
            2,
        ));
        out.push((
            format!("{name} task1 as planned, rate limiter"),
            ball,
            planned[1].clone(),
            Execution::RateLimiter,
            1,
        ));
        out.push((
            format!("{name} task0 as planned, adaptive catch"),
            ball,
            planned[0].clone(),
            Execution::AdaptiveCatch,
            0,
        ));
        out.push((
            format!("{name} task0 10-frame delay, adaptive catch"),
            ball,
            Perturbation::Delay(10).apply(&planned[0]).unwrap(),
            Execution::AdaptiveCatch,
            0,
        ));
    }
    out
}

#[test]
fn a_fixed_batch_of_episodes_keeps_its_outcomes_and_state_bits() {
    let panda = Panda::shipped().unwrap();
    let base = EpisodeOptions::default();
    let mut got: Vec<(String, String, u64)> = Vec::new();
    for (label, ball, traj, execution, trial) in batch(panda) {
        let options = execution.episode_options(&base, ball, trial).unwrap();
        let out = Episode::run_with(panda, &traj, ball, &options).unwrap();
        // The evaluation's path, with the limit check computed once per trajectory,
        // computes the same episode.
        let commands = xembody::sim::CheckedCommands::new(&traj, ball).unwrap();
        assert_eq!(
            commands.report(),
            &xembody::sim::limits::check(&traj, ball).unwrap()
        );
        let checked = Episode::run_checked(&traj, ball, &options, &commands).unwrap();
        assert_eq!(
            state_hash(&checked),
            state_hash(&out),
            "{label}: run_checked differs from run_with"
        );
        let outcome = match out.failure {
            None => "success".to_string(),
            Some(f) => f.name().to_string(),
        };
        got.push((label, outcome, state_hash(&out)));
    }
    println!("pinned episodes (label, outcome, state hash):");
    for (label, outcome, hash) in &got {
        println!("    ({label:?}, {outcome:?}, 0x{hash:016x}),");
    }
    // The batch exercises success and several failure reasons.
    assert!(got.iter().any(|g| g.1 == "success"), "{got:?}");
    assert!(
        got.iter()
            .filter(|g| g.1 != "success")
            .map(|g| &g.1)
            .collect::<std::collections::BTreeSet<_>>()
            .len()
            >= 2,
        "{got:?}"
    );
    assert_eq!(got.len(), PINNED.len(), "batch size changed");
    // Outcomes first (what results.csv is made of), then the bits.
    for ((label, outcome, _), (pl, po, _)) in got.iter().zip(PINNED.iter()) {
        assert_eq!(label, pl, "batch order changed");
        assert_eq!(outcome, po, "{label}: outcome changed");
    }
    for ((label, _, hash), (_, _, ph)) in got.iter().zip(PINNED.iter()) {
        assert_eq!(
            *hash, *ph,
            "{label}: state bits changed (0x{hash:016x} vs 0x{ph:016x})"
        );
    }
}
