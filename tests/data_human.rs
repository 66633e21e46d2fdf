//! The synthetic human demonstrations: geometry, physics, determinism.

use xembody::data::channels::{DT, HUMAN_ANGLES, HUMAN_BALL, HUMAN_DIM, STEPS};
use xembody::data::human::{self, CameraModel, HumanDemo, HumanOptions};
use xembody::data::{Embodiment, TaskParams};
use xembody::rng::Rng;
use xembody::sim::Ball;

fn point(frame: &[f32], i: usize) -> [f64; 3] {
    [
        frame[3 * i] as f64,
        frame[3 * i + 1] as f64,
        frame[3 * i + 2] as f64,
    ]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn ball(frame: &[f32]) -> [f64; 3] {
    let b = HUMAN_BALL.start;
    [frame[b] as f64, frame[b + 1] as f64, frame[b + 2] as f64]
}

/// Keypoint pairs joined by a rigid segment: shoulder-elbow, elbow-wrist, wrist-MCPs,
/// MCP-PIP of both fingers, and the two MCPs (both on the rigid hand).
const BONES: [(usize, usize); 7] = [(0, 1), (1, 2), (2, 3), (2, 4), (3, 5), (4, 6), (3, 4)];

fn demos(n: u64, camera: CameraModel) -> Vec<(TaskParams, HumanDemo)> {
    (0..n)
        .map(|i| {
            let mut rng = Rng::for_item(99, i);
            let task = human::sample_task(&mut rng);
            (
                task,
                human::simulate_demo(&task, &camera, &mut rng).unwrap(),
            )
        })
        .collect()
}

#[test]
fn bone_lengths_are_constant_without_noise_and_spread_by_the_tracker_noise() {
    for (_, d) in demos(50, CameraModel::default().noiseless()) {
        let t = &d.trajectory;
        assert_eq!(
            (t.embodiment, t.steps(), t.dt),
            (Embodiment::Human, STEPS, DT)
        );
        for (a, b) in BONES {
            let lens: Vec<f64> = (0..STEPS)
                .map(|k| dist(point(t.frame(k), a), point(t.frame(k), b)))
                .collect();
            let spread = lens.iter().cloned().fold(f64::MIN, f64::max)
                - lens.iter().cloned().fold(f64::MAX, f64::min);
            assert!(spread < 2e-6, "bone {a}-{b} varies by {spread} m");
        }
        let upper = dist(point(t.frame(0), 0), point(t.frame(0), 1));
        assert!((upper - d.subject.upper_arm).abs() < 1e-6);
    }
    // With noise sigma per coordinate on both ends, a bone's length varies with std
    // sigma * sqrt(2) (the noise component along the bone).
    let sigma = CameraModel::default().keypoint_noise;
    let mut sq = 0.0;
    let mut count = 0.0;
    for (_, d) in demos(50, CameraModel::default()) {
        let t = &d.trajectory;
        for (a, b) in BONES {
            let lens: Vec<f64> = (0..STEPS)
                .map(|k| dist(point(t.frame(k), a), point(t.frame(k), b)))
                .collect();
            let mean = lens.iter().sum::<f64>() / STEPS as f64;
            sq += lens.iter().map(|l| (l - mean).powi(2)).sum::<f64>();
            count += STEPS as f64;
        }
    }
    let std = (sq / count).sqrt();
    // Positions are reported on the tracker's 0.1 mm grid, angles on a 1e-4 rad grid.
    let d = &demos(1, CameraModel::default())[0].1.trajectory;
    for (i, v) in d.values.iter().enumerate() {
        let step = if HUMAN_ANGLES.contains(&(i % HUMAN_DIM)) {
            1e-4
        } else {
            CameraModel::default().position_resolution
        };
        let units = *v as f64 / step;
        assert!(
            (units - units.round()).abs() < 0.02,
            "value {v} is not on the {step} grid"
        );
    }
    let want = sigma * 2f64.sqrt();
    assert!(
        (std - want).abs() < 0.1 * want,
        "bone length std {std} m, expected about {want} m"
    );
}

/// Least-squares fit of x(t) = c0 + c1 t + c2 t^2; returns (c0, c1, c2, max residual).
fn fit_quadratic(ts: &[f64], xs: &[f64]) -> (f64, f64, f64, f64) {
    // Normal equations on a 3x3 system, solved by Cramer's rule (t is centred enough).
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for (&t, &x) in ts.iter().zip(xs) {
        let p = [1.0, t, t * t];
        for i in 0..3 {
            r[i] += p[i] * x;
            for j in 0..3 {
                m[i][j] += p[i] * p[j];
            }
        }
    }
    let det = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    let mut c = [0.0; 3];
    for (k, ck) in c.iter_mut().enumerate() {
        let mut a = m;
        for i in 0..3 {
            a[i][k] = r[i];
        }
        *ck = det(a) / d;
    }
    let res = ts
        .iter()
        .zip(xs)
        .map(|(&t, &x)| (x - c[0] - c[1] * t - c[2] * t * t).abs())
        .fold(0.0, f64::max);
    (c[0], c[1], c[2], res)
}

#[test]
fn ball_is_ballistic_after_release_with_the_task_speed_and_held_before_and_after() {
    for (task, d) in demos(40, CameraModel::default().noiseless()) {
        let t = &d.trajectory;
        let e = d.events;
        let flight: Vec<usize> = (0..STEPS)
            .filter(|&k| k as f64 * DT > e.release && (k as f64) * DT < e.catch)
            .collect();
        assert!(flight.len() >= 12, "flight of {} frames", flight.len());
        // Time measured from release, so c1 is the release velocity and 2 c2 the acceleration.
        let ts: Vec<f64> = flight.iter().map(|&k| k as f64 * DT - e.release).collect();
        let mut acc = [0.0; 3];
        let mut vel = [0.0; 3];
        for axis in 0..3 {
            let xs: Vec<f64> = flight.iter().map(|&k| ball(t.frame(k))[axis]).collect();
            let (_, c1, c2, res) = fit_quadratic(&ts, &xs);
            assert!(res < 1e-5, "ballistic fit residual {res} m");
            acc[axis] = 2.0 * c2;
            vel[axis] = c1;
        }
        let g = d.gravity;
        let err = ((acc[0] - g.x).powi(2) + (acc[1] - g.y).powi(2) + (acc[2] - g.z).powi(2)).sqrt();
        assert!(err < 2e-3, "acceleration {acc:?} vs gravity {g:?}");
        let norm = (acc[0].powi(2) + acc[1].powi(2) + acc[2].powi(2)).sqrt();
        assert!((norm - 9.81).abs() < 2e-3, "|a| = {norm}");
        // Upward speed at release (along -g) is the task's release speed; apex v^2 / 2g above.
        let up = -(vel[0] * g.x + vel[1] * g.y + vel[2] * g.z) / 9.81;
        assert!(
            (up - task.release_speed).abs() < 2e-3,
            "release speed {up} vs {}",
            task.release_speed
        );
        // Held: the ball keeps its place relative to the rigid hand (wrist and index MCP)
        // before release and once the catch has settled.
        let held: Vec<usize> = (0..STEPS)
            .filter(|&k| (k as f64) * DT < e.release || (k as f64) * DT > e.settle)
            .collect();
        for kp in [2, 3, 4] {
            let ds: Vec<f64> = held
                .iter()
                .map(|&k| dist(ball(t.frame(k)), point(t.frame(k), kp)))
                .collect();
            let spread = ds.iter().cloned().fold(f64::MIN, f64::max)
                - ds.iter().cloned().fold(f64::MAX, f64::min);
            assert!(
                spread < 2e-6,
                "ball moves {spread} m relative to keypoint {kp} while held"
            );
        }
        // The ball leaves the hand: mid-flight it is centimetres away from its place in the palm.
        let mid = flight[flight.len() / 2];
        let held_gap = dist(ball(t.frame(0)), point(t.frame(0), 2));
        assert!(dist(ball(t.frame(mid)), point(t.frame(mid), 2)) > held_gap + 0.02);
    }
}

#[test]
fn fingers_open_at_release_and_close_at_catch() {
    for (_, d) in demos(40, CameraModel::default()) {
        let t = &d.trajectory;
        let e = d.events;
        let frame_at = |s: f64| t.frame(((s / DT).round() as usize).min(STEPS - 1));
        let mcp = |f: &[f32]| [f[HUMAN_ANGLES.start + 3], f[HUMAN_ANGLES.start + 4]];
        for f in [frame_at(0.0), frame_at(e.settle + 0.05), frame_at(2.5)] {
            assert!(
                mcp(f).iter().all(|&a| a > 0.55),
                "fingers not closed while holding: {:?}",
                mcp(f)
            );
        }
        let open = frame_at(e.release + 0.17);
        assert!(
            mcp(open).iter().all(|&a| a < 0.3),
            "fingers not open after release: {:?}",
            mcp(open)
        );
    }
}

#[test]
fn generation_is_deterministic_for_a_seed_whatever_the_thread_count() {
    let options = HumanOptions {
        progress: false,
        ..HumanOptions::default()
    };
    let in_pool = |threads: usize, seed: u64| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| human::generate(48, seed, &options).unwrap())
    };
    let one = in_pool(1, 7);
    let three = in_pool(3, 7);
    assert_eq!(one, three);
    assert_eq!(one.len(), 48);
    assert_ne!(one.trajectories()[0], in_pool(1, 8).trajectories()[0]);
    // Item i depends only on (seed, i): a shorter run is a prefix of a longer one.
    let short = human::generate(5, 7, &options).unwrap();
    assert_eq!(short.trajectories(), &one.trajectories()[..5]);
    // Both balls occur and metadata records the task.
    let balls: Vec<Ball> = one.info().iter().map(|i| i.ball.unwrap()).collect();
    assert!(balls.contains(&Ball::Light) && balls.contains(&Ball::Tennis));
    assert!(one
        .info()
        .iter()
        .all(|i| i.success && i.seed == Some(7) && i.task.is_some()));
}

#[test]
fn paired_mode_performs_the_given_tasks() {
    let mut rng = Rng::new(3);
    let tasks: Vec<TaskParams> = (0..6)
        .map(|i| TaskParams::sample(&mut rng, Ball::ALL[i % 2]))
        .collect();
    let options = HumanOptions {
        progress: false,
        ..HumanOptions::default()
    };
    let set = human::generate_paired(&tasks, 11, &options).unwrap();
    assert_eq!(set.len(), 6);
    for (i, (info, task)) in set.info().iter().zip(&tasks).enumerate() {
        assert_eq!(info.task.as_ref(), Some(task));
        assert_eq!(info.index, i as u64);
    }
    assert_eq!(set.item_width(), STEPS * HUMAN_DIM);
}

#[test]
fn infeasible_tasks_are_rejected_with_a_reason() {
    let mut task = TaskParams::sample(&mut Rng::new(1), Ball::Tennis);
    task.release_speed = f64::NAN;
    let err = human::generate_one(&task, &mut Rng::new(1))
        .unwrap_err()
        .to_string();
    assert!(err.contains("release_speed"), "{err}");
    task.release_speed = 7.0; // a 1.4 s flight after release at 0.9 s does not fit in 2.54 s
    let err = human::generate_one(&task, &mut Rng::new(1))
        .unwrap_err()
        .to_string();
    assert!(err.contains("flight"), "{err}");
}
