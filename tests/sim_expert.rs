//! The scripted expert: its success rate over sampled tasks, and `generate`'s output.

use xembody::data::channels::ROBOT_BALL;
use xembody::data::TaskParams;
use xembody::rng::Rng;
use xembody::sim::expert::{generate, plan};
use xembody::sim::limits::check;
use xembody::sim::perturbation::{delay, joint_offset, moving_average};
use xembody::sim::{Ball, Episode, EpisodeOptions, Panda};

#[test]
fn every_expert_trajectory_passes_the_full_limit_check_with_margin() {
    let (items, _) = generate(12, &Ball::ALL, 5).unwrap();
    for item in &items {
        let report = check(&item.trajectory, item.task.ball).unwrap();
        assert!(report.ok(), "item {}: {report}", item.index);
        // Issue 13: at least 5 % margin on velocity and acceleration.
        let [_, vel, acc, ..] = report.peak_ratio;
        assert!(
            vel <= 0.95 && acc <= 0.95,
            "item {}: {vel} {acc}",
            item.index
        );
    }
}

#[test]
fn the_expert_survives_a_moving_average_a_joint_offset_and_a_delay() {
    // Issue 13's three perturbations, each of which must keep the expert at 90 % or more.
    let panda = Panda::shipped().unwrap();
    let options = EpisodeOptions::default();
    for ball in Ball::ALL {
        let (mut average_ok, mut offset_ok, mut delay_ok) = (0, 0, 0);
        for i in 0..10 {
            let task = TaskParams::sample(&mut Rng::for_item(77, i), ball);
            let p = plan(panda, &task).unwrap();
            let run = |t| {
                Episode::run_with(panda, &t, ball, &options)
                    .unwrap()
                    .success
            };
            average_ok += usize::from(run(moving_average(&p.trajectory, 5).unwrap()));
            offset_ok += usize::from(run(joint_offset(&p.trajectory, 0.05).unwrap()));
            delay_ok += usize::from(run(delay(&p.trajectory, 4).unwrap()));
        }
        assert!(
            average_ok >= 9 && offset_ok >= 9 && delay_ok >= 9,
            "{}: moving average {average_ok}, offset {offset_ok}, delay {delay_ok} of 10",
            ball.name()
        );
    }
}

#[test]
fn expert_succeeds_on_most_sampled_tasks_for_both_balls() {
    let panda = Panda::shipped().unwrap();
    let options = EpisodeOptions::default();
    for ball in Ball::ALL {
        let mut ok = 0;
        let mut apex_min = f64::MAX;
        for i in 0..10 {
            let task = TaskParams::sample(&mut Rng::for_item(2024, i), ball);
            let Ok(p) = plan(panda, &task) else { continue };
            let out = Episode::run_with(panda, &p.trajectory, ball, &options).unwrap();
            if out.success {
                ok += 1;
                // A success really is a toss: released, risen, caught, held.
                let apex = out.apex_above_release.unwrap();
                assert!(apex >= options.min_apex, "{apex}");
                assert!(out.catch_time.unwrap() > out.release_time.unwrap() + 0.15);
                assert!(out.held_at_end && !out.touched_arm && !out.touched_table_or_floor);
                assert!(out.peak_torque() <= 1.0);
                apex_min = apex_min.min(apex);
                // The ball rises about as far as the planned speed allows (v^2 / 2g, with
                // the rise while the palm still carries it after the hand opens).
                let ideal = task.release_speed.powi(2) / (2.0 * 9.81);
                assert!(
                    apex > 0.7 * ideal && apex < 1.6 * ideal,
                    "apex {apex} vs {ideal}"
                );
            }
        }
        assert!(
            ok >= 9,
            "{} ball: only {ok}/10 tosses succeeded",
            ball.name()
        );
        assert!(apex_min < f64::MAX);
    }
}

#[test]
fn generate_is_thread_count_independent_and_records_the_observed_ball() {
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| generate(3, &[Ball::Tennis, Ball::Light], 11))
            .unwrap()
    };
    let (one, stats) = run(1);
    let (two, _) = run(2);
    assert_eq!(one.len(), 3);
    assert_eq!(stats.accepted.values().sum::<usize>(), 3);
    assert!(stats.summary().contains("trajectories/s"));
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.index, b.index);
        assert_eq!(a.task, b.task);
        assert_eq!(a.trajectory, b.trajectory);
    }
    // Each accepted trajectory replays successfully, and its ball channels are the ball
    // the simulation observed, not the plan's ballistic guess.
    let panda = Panda::shipped().unwrap();
    for item in &one {
        let out = Episode::run_with(
            panda,
            &item.trajectory,
            item.task.ball,
            &EpisodeOptions::default(),
        )
        .unwrap();
        assert!(out.success, "{:?}", out.failure);
        let planned = plan(panda, &item.task).unwrap().trajectory;
        let mut differs = false;
        for k in 0..item.trajectory.steps() {
            let rec = &item.trajectory.frame(k)[ROBOT_BALL];
            let sim = &out.executed.frame(k)[ROBOT_BALL];
            for (r, s) in rec.iter().zip(sim) {
                assert!(
                    (r - s).abs() < 1e-4,
                    "frame {k}: recorded {r} vs simulated {s}"
                );
            }
            let plan_ball = &planned.frame(k)[ROBOT_BALL];
            differs |= rec.iter().zip(plan_ball).any(|(r, p)| (r - p).abs() > 1e-4);
            // The commanded joints and synergies are the plan's.
            assert_eq!(&item.trajectory.frame(k)[..9], &planned.frame(k)[..9]);
        }
        assert!(differs, "ball channels equal the plan's guess");
    }
}

#[test]
fn one_solver_iteration_per_tick_gives_the_outcome_of_eight() {
    // The episode's default of one constraint-solver iteration per 1 ms tick
    // (docs/solver-convergence.md) against eight, on tosses that succeed and tosses that
    // fail (a 25-frame moving average flattens the toss): the same outcome, release and
    // catch within 2 ms.
    let panda = Panda::shipped().unwrap();
    let converged = EpisodeOptions {
        solver_iterations: 8,
        ..EpisodeOptions::default()
    };
    let mut outcomes = Vec::new();
    for ball in Ball::ALL {
        for i in 0..2 {
            let task = TaskParams::sample(&mut Rng::for_item(31, i), ball);
            let planned = plan(panda, &task).unwrap().trajectory;
            for t in [planned.clone(), moving_average(&planned, 25).unwrap()] {
                let fast = Episode::run_with(panda, &t, ball, &EpisodeOptions::default()).unwrap();
                let slow = Episode::run_with(panda, &t, ball, &converged).unwrap();
                assert_eq!(fast.failure, slow.failure, "{ball:?} task {i}");
                for (a, b) in [
                    (fast.release_time, slow.release_time),
                    (fast.catch_time, slow.catch_time),
                ] {
                    assert_eq!(a.is_some(), b.is_some());
                    if let (Some(a), Some(b)) = (a, b) {
                        assert!((a - b).abs() <= 0.002, "{ball:?} task {i}: {a} vs {b}");
                    }
                }
                outcomes.push(fast.success);
            }
        }
    }
    // Both kinds of outcome were compared.
    assert!(
        outcomes.contains(&true) && outcomes.contains(&false),
        "{outcomes:?}"
    );
    // Zero iterations is refused with a clear error.
    let task = TaskParams::sample(&mut Rng::for_item(31, 0), Ball::Light);
    let planned = plan(panda, &task).unwrap().trajectory;
    let none = EpisodeOptions {
        solver_iterations: 0,
        ..EpisodeOptions::default()
    };
    let err = Episode::run_with(panda, &planned, Ball::Light, &none).unwrap_err();
    assert!(err.to_string().contains("solver iteration"), "{err}");
}
