//! The baselines produce valid robot trajectories and do what they promise.

use nalgebra::{UnitQuaternion, Vector3};
use xembody::data::channels::{HUMAN_DIM, ROBOT_DIM, STEPS};
use xembody::data::human::{generate, simulate_demo, CameraModel, HumanOptions};
use xembody::data::{Dataset, Embodiment, ItemInfo, TaskParams, Trajectory};
use xembody::eval::baselines::rrt::{distance, rrt_star};
use xembody::eval::baselines::*;
use xembody::rng::Rng;
use xembody::sim::expert::{self, HOLD_SEED};
use xembody::sim::{Ball, Panda};

fn assert_valid_robot(t: &Trajectory) {
    assert_eq!(t.embodiment, Embodiment::Robot);
    assert_eq!(t.steps(), STEPS);
    assert!(t.values.iter().all(|v| v.is_finite()));
}

fn assert_within_limits(t: &Trajectory) {
    let panda = Panda::shipped().unwrap();
    for i in 0..t.steps() {
        let q: [f64; 7] = std::array::from_fn(|j| t.frame(i)[j] as f64);
        assert!(panda.within_limits(&q), "frame {i}: {q:?}");
    }
}

/// Each rollout is a valid robot trajectory within the joint limits that starts at its
/// given initial state.
fn assert_rollouts_start_at(out: &[Trajectory], inits: &[Trajectory]) {
    assert_eq!(out.len(), inits.len());
    for (t, init) in out.iter().zip(inits) {
        assert_valid_robot(t);
        assert_within_limits(t);
        for c in 0..ROBOT_DIM {
            assert!((t.frame(0)[c] - init.frame(0)[c]).abs() < 1e-4);
        }
    }
}

/// A human trajectory whose wrist follows `palm` positions exactly, hand frame = palm frame.
fn human_following(
    palm: &[(Vector3<f64>, UnitQuaternion<f64>)],
    flex: impl Fn(usize) -> f32,
) -> Trajectory {
    let mut values = Vec::new();
    for (t, (p, r)) in palm.iter().enumerate() {
        let mut f = vec![0.0f32; HUMAN_DIM];
        let index = p + r * Vector3::new(0.08, 0.01, 0.0);
        let middle = p + r * Vector3::new(0.08, -0.01, 0.0);
        let elbow = p - r * Vector3::new(0.25, 0.0, 0.0);
        let ball = p + Vector3::new(0.0, 0.0, 0.03);
        for (k, v) in [
            (3, elbow),
            (6, *p),
            (9, index),
            (12, middle),
            (15, index),
            (18, middle),
            (28, ball),
        ] {
            f[k] = v.x as f32;
            f[k + 1] = v.y as f32;
            f[k + 2] = v.z as f32;
        }
        f[24..28].fill(flex(t));
        values.extend(f);
    }
    Trajectory::new(Embodiment::Human, 0.02, values).unwrap()
}

#[test]
fn retargeting_reproduces_a_known_wrist_path_in_palm_space() {
    let panda = Panda::shipped().unwrap();
    let mut rng = Rng::new(3);
    let task = TaskParams::sample(&mut rng, Ball::Light);
    let plan = expert::plan(panda, &task).unwrap();
    let palm: Vec<_> = (0..STEPS)
        .map(|t| {
            let q: [f64; 7] = std::array::from_fn(|j| plan.trajectory.frame(t)[j] as f64);
            let pose = panda.palm_pose(&q);
            (pose.translation.vector, pose.rotation)
        })
        .collect();
    let demo = human_following(&palm, |t| if t < 40 { 1.0 } else { 0.2 });
    let retargeter = Retargeter {
        map: WorkspaceMap::translation(Vector3::zeros()),
        human_mean_rotation: UnitQuaternion::identity(),
        robot_mean_rotation: UnitQuaternion::identity(),
        flexion_open: 0.2,
        flexion_closed: 1.0,
        seed: HOLD_SEED,
        options: RetargetOptions {
            smooth: false,
            ..RetargetOptions::default()
        },
    };
    assert!((retargeter.flexion_threshold() - 0.6).abs() < 1e-12);
    let robot = retargeter.retarget(&demo).unwrap();
    assert_valid_robot(&robot);
    assert_within_limits(&robot);
    let (mut worst_p, mut worst_r) = (0.0f64, 0.0f64);
    for (t, (p, r)) in palm.iter().enumerate() {
        let f = robot.frame(t);
        let q: [f64; 7] = std::array::from_fn(|j| f[j] as f64);
        let pose = panda.palm_pose(&q);
        worst_p = worst_p.max((pose.translation.vector - p).norm());
        worst_r = worst_r.max(pose.rotation.angle_to(r));
        let s1 = if t < 40 { 1.0 } else { 0.0 };
        assert!((f[7] - s1).abs() < 1e-6, "synergy at frame {t}: {}", f[7]);
        assert_eq!(f[8], 0.0);
        // Ball channels go through the same map (here the identity).
        assert!(((f[11] as f64) - (p.z + 0.03)).abs() < 1e-5);
    }
    assert!(worst_p < 2e-3, "palm off the wrist path by {worst_p} m");
    assert!(worst_r < 0.01, "palm rotated {worst_r} rad off");
}

fn small_datasets() -> (Dataset, Dataset) {
    let opts = HumanOptions {
        progress: false,
        ..HumanOptions::default()
    };
    let human = generate(24, 11, &opts).unwrap();
    let (items, _) = expert::generate(3, &Ball::ALL, 12).unwrap();
    let robot = Dataset::new(
        items.iter().map(|i| i.trajectory.clone()).collect(),
        items
            .iter()
            .map(|i| ItemInfo::generated(i.index, 12, i.task, true))
            .collect(),
    )
    .unwrap();
    (human, robot)
}

#[test]
fn calibrated_retargeting_gives_valid_trajectories() {
    let (human, robot) = small_datasets();
    let r = Retargeter::calibrate(&human, &robot, RetargetOptions::default()).unwrap();
    // Held fingers flex about 0.7-1.3 rad, open ones 0-0.25 rad (the demo model's ranges).
    assert!(
        r.flexion_open > 0.0 && r.flexion_open < 0.35,
        "{}",
        r.flexion_open
    );
    assert!(
        r.flexion_closed > 0.7 && r.flexion_closed < 1.3,
        "{}",
        r.flexion_closed
    );
    // The Panda's palm only moves along the vertical toss line (the human's wrist also
    // moves sideways), so its spread is about half the wrist's.
    assert!(r.map.scale > 0.3 && r.map.scale < 1.5, "{}", r.map.scale);
    for demo in human.trajectories().iter().take(3) {
        let t = r.retarget(demo).unwrap();
        assert_valid_robot(&t);
        assert_within_limits(&t);
        // Holding at the start, open at some point in the middle.
        assert!(t.frame(0)[7] > 0.6, "{}", t.frame(0)[7]);
        assert!((0..STEPS).any(|i| t.frame(i)[7] < 0.4));
    }
    assert!(r.retarget(&robot.trajectories()[0]).is_err());
}

#[test]
fn rrt_star_avoids_an_obstacle_and_connects_the_configurations() {
    let panda = Panda::shipped().unwrap();
    let start = HOLD_SEED;
    let mut goal = HOLD_SEED;
    goal[0] += 2.0;
    let mid: [f64; 7] = std::array::from_fn(|j| 0.5 * (start[j] + goal[j]));
    let palm_mid = panda.palm_pose(&mid).translation.vector;
    let mut collision = CollisionModel::default();
    assert!(collision.config_free(panda, &start) && collision.config_free(panda, &goal));
    collision.spheres.push((palm_mid, 0.06));
    assert!(collision.config_free(panda, &start) && collision.config_free(panda, &goal));
    let config = RrtConfig {
        iterations: 1500,
        ..RrtConfig::default()
    };
    assert!(!collision.edge_free(panda, &start, &goal, config.edge_resolution));
    let path = rrt_star(panda, &collision, &start, &goal, &config, &mut Rng::new(1)).unwrap();
    assert_eq!(path.first(), Some(&start));
    assert_eq!(path.last(), Some(&goal));
    assert!(path.len() >= 3);
    for w in path.windows(2) {
        assert!(distance(&w[0], &w[1]) <= config.neighbour_radius + 1e-9);
        assert!(collision.edge_free(panda, &w[0], &w[1], config.edge_resolution));
    }
    assert!(rrt::path_length(&path) > distance(&start, &goal));
    // A goal inside the obstacle is refused.
    assert!(rrt_star(panda, &collision, &start, &mid, &config, &mut Rng::new(1)).is_err());
}

#[test]
fn rrt_planner_tosses_through_the_demo_key_points() {
    let mut rng = Rng::new(5);
    let task = TaskParams::sample(&mut rng, Ball::Light);
    let demo = simulate_demo(&task, &CameraModel::default(), &mut rng).unwrap();
    // The read-off release and catch are within a few frames of the true events.
    let read = demo_task(&demo.trajectory).unwrap();
    assert!(
        (read.release_time - demo.events.release).abs() < 0.07,
        "{read:?} vs {:?}",
        demo.events
    );
    assert!(
        (read.catch_time - demo.events.catch).abs() < 0.07,
        "{read:?} vs {:?}",
        demo.events
    );
    let plan = RrtPlanner::default()
        .plan(&demo.trajectory, Ball::Light, 9)
        .unwrap();
    assert_valid_robot(&plan.trajectory);
    assert_eq!(plan.trajectory.values.len(), STEPS * ROBOT_DIM);
    let [hold, dip, _release, brake, catch] = plan.key_configurations;
    assert_eq!(plan.path_to_dip.first(), Some(&hold));
    assert_eq!(plan.path_to_dip.last(), Some(&dip));
    assert_eq!(plan.path_to_catch.first(), Some(&brake));
    assert_eq!(plan.path_to_catch.last(), Some(&catch));
    // Starts at the hold, ends waiting at the catch, hand closed at both ends, open between.
    let t = &plan.trajectory;
    let q = |i: usize| -> [f64; 7] { std::array::from_fn(|j| t.frame(i)[j] as f64) };
    assert!(distance(&q(0), &hold) < 1e-6);
    assert!(distance(&q(STEPS - 1), &catch) < 1e-5);
    assert_eq!(t.frame(0)[7], 1.0);
    assert_eq!(t.frame(STEPS - 1)[7], 1.0);
    let r = (read.release_time / 0.02).round() as usize;
    assert_eq!(t.frame(r + 2)[7], 0.0);
    assert!(
        plan.release_speed >= rrt::MIN_RELEASE_SPEED * 0.5
            && plan.release_speed <= rrt::MAX_RELEASE_SPEED
    );
}

#[test]
fn behaviour_cloning_learns_and_rolls_out_valid_trajectories() {
    use xembody::eval::baselines::bc::BcTask;
    use xembody::train::TrainTask;
    let (items, _) = expert::generate(3, &[Ball::Light], 21).unwrap();
    let robot = Dataset::new(
        items.iter().map(|i| i.trajectory.clone()).collect(),
        items
            .iter()
            .map(|i| ItemInfo::generated(i.index, 21, i.task, true))
            .collect(),
    )
    .unwrap();
    let config = PolicyConfig {
        d_model: 16,
        layers: 1,
        heads: 2,
        mlp_width: 32,
        batch: 3,
        steps: 40,
        lr: 3e-3,
    };
    let device = xembody::Device::cpu();
    let fresh = RobotPolicy::new(&config, robot.stats().clone(), 4, &device).unwrap();
    let before = BcTask::new(fresh, &robot, 3, 4)
        .unwrap()
        .validate()
        .unwrap()[0];
    let dir = std::env::temp_dir().join(format!("xembody-bc-{}", std::process::id()));
    let (policy, seconds) = train_bc(&robot, &config, 4, &dir, &device).unwrap();
    assert!(seconds > 0.0);
    let after = BcTask::new(policy.clone(), &robot, 3, 4)
        .unwrap()
        .validate()
        .unwrap()[0];
    assert!(after < 0.5 * before, "next-frame MSE {before} -> {after}");
    let out = policy.rollout(robot.trajectories()).unwrap();
    assert_eq!(out.len(), 3);
    assert_rollouts_start_at(&out, robot.trajectories());
    std::fs::remove_dir_all(&dir).unwrap();
}

fn expert_dataset(n: usize, seed: u64) -> Dataset {
    let (items, _) = expert::generate(n, &Ball::ALL, seed).unwrap();
    Dataset::new(
        items.iter().map(|i| i.trajectory.clone()).collect(),
        items
            .iter()
            .map(|i| ItemInfo::generated(i.index, seed, i.task, true))
            .collect(),
    )
    .unwrap()
}

#[test]
fn return_of_an_expert_episode_matches_its_outcome_by_hand() {
    use xembody::sim::{Episode, EpisodeOptions};
    let robot = expert_dataset(1, 31);
    let options = EpisodeOptions::default();
    let out = Episode::run(&robot.trajectories()[0], Ball::Light, &options).unwrap();
    assert!(out.success, "{:?}", out.failure);
    let apex = out.apex_above_release.unwrap();
    let err = out.catch_position_error.unwrap();
    // R = 1 + 0.5 min(apex / 0.06 m, 1) + 0.5 (1 - err / 0.03 m).
    let by_hand = 1.0 + 0.5 * (apex / 0.06).min(1.0) + 0.5 * (1.0 - err / 0.03);
    let r = episode_return(&out, &options);
    assert!((r - by_hand).abs() < 1e-12, "{r} vs {by_hand}");
    assert!(r > 1.0 && r <= MAX_RETURN);
}

#[test]
fn decision_transformer_trains_on_labelled_perturbations_and_rolls_out_valid_trajectories() {
    use xembody::eval::baselines::bc::BcTask;
    use xembody::rng::Rng;
    use xembody::sim::{Episode, EpisodeOptions};
    use xembody::train::TrainTask;
    let robot = expert_dataset(3, 41);
    let options = EpisodeOptions::default();
    let labelled = LabelledSet::generate(&robot, 2, 9, &options).unwrap();
    assert_eq!(labelled.data.len() + labelled.refused, 6);
    // Item k is copy k % 2 of expert k / 2, perturbed with the stream (9, k): rerunning it
    // gives the stored return (and the first frame is the expert's).
    let k = 3;
    let stored = labelled
        .data
        .info()
        .iter()
        .position(|i| i.index == k as u64)
        .unwrap();
    let again = Perturbation::sample(&mut Rng::for_item(9, k as u64))
        .apply(&robot.trajectories()[k / 2])
        .unwrap();
    assert_eq!(again.frame(0), robot.trajectories()[k / 2].frame(0));
    let ball = robot.info()[k / 2].ball.unwrap();
    let out = Episode::run(&again, ball, &options).unwrap();
    assert_eq!(episode_return(&out, &options), labelled.returns[stored]);
    assert_eq!(out.success, labelled.data.info()[stored].success);
    // Written and read back bit-exactly.
    let files = std::env::temp_dir().join(format!("xembody-labelled-{}", std::process::id()));
    labelled.write(&files).unwrap();
    let read = LabelledSet::read(&files).unwrap();
    assert_eq!(read.returns, labelled.returns);
    assert_eq!(read.data.trajectories(), labelled.data.trajectories());
    assert_eq!((read.copies, read.seed), (2, 9));
    std::fs::remove_dir_all(&files).unwrap();

    let config = DecisionConfig {
        policy: PolicyConfig {
            d_model: 16,
            layers: 1,
            heads: 2,
            mlp_width: 32,
            batch: 4,
            steps: 40,
            lr: 3e-3,
        },
        copies: 2,
    };
    let device = xembody::Device::cpu();
    let conditions: Vec<f32> = labelled
        .returns
        .iter()
        .map(|r| (r / MAX_RETURN) as f32)
        .collect();
    let loss = |policy: RobotPolicy| {
        BcTask::conditioned(policy, &labelled.data, conditions.clone(), 4, 4)
            .unwrap()
            .validate()
            .unwrap()[0]
    };
    let fresh = RobotPolicy::conditioned(
        "dt",
        &config.policy,
        labelled.data.stats().clone(),
        1,
        4,
        &device,
    )
    .unwrap();
    let before = loss(fresh);
    let dir = std::env::temp_dir().join(format!("xembody-dt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (dt, reused) = train_decision(&labelled, &config, 4, &dir, &device).unwrap();
    assert!(!reused);
    let after = loss(dt.policy.clone());
    assert!(after < 0.5 * before, "next-frame MSE {before} -> {after}");
    // The target is the best return of the labelled set.
    let best = labelled.returns.iter().copied().fold(0.0, f64::max);
    assert_eq!(dt.target_return, best);
    let out = dt.generate(robot.trajectories()).unwrap();
    assert_eq!(out.len(), 3);
    assert_rollouts_start_at(&out, robot.trajectories());
    // The return conditions the rollout.
    let low = dt.generate_for_return(robot.trajectories(), 0.0).unwrap();
    assert_ne!(low[0].values, out[0].values);
    // A finished checkpoint is reloaded, not retrained, and generates the same frames.
    let (again, reused) = train_decision(&labelled, &config, 4, &dir, &device).unwrap();
    assert!(reused);
    assert_eq!(again.target_return, dt.target_return);
    assert_eq!(
        again.generate(robot.trajectories()).unwrap()[1].values,
        out[1].values
    );
    // A policy without a return is refused by the conditioned rollout.
    assert!(dt.policy.rollout(robot.trajectories()).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn paired_mapping_fits_its_pairs_and_maps_to_valid_trajectories() {
    use xembody::pipeline::PairedSet;
    let pairs = PairedSet::generate(2, 51, 52).unwrap();
    assert_eq!(pairs.human.len(), 4);
    let config = PairedConfig {
        hidden: vec![32],
        latent: 6,
        map_hidden: 8,
        steps: 60,
        batch: 4,
        lr: 3e-3,
    };
    let device = xembody::Device::cpu();
    let dir = std::env::temp_dir().join(format!("xembody-paired-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (model, reused) =
        train_paired(&pairs.human, &pairs.robot, &config, 6, &dir, &device).unwrap();
    assert!(!reused);
    // Joint RMSE against the paired expert, trained vs freshly initialised (same widths).
    let fresh = PairedMapping::new(
        config.clone(),
        model.human_stats.clone(),
        model.robot_stats.clone(),
        6,
        &device,
    )
    .unwrap();
    let rmse = |m: &PairedMapping| {
        let out = m.human_to_robot(pairs.human.trajectories()).unwrap();
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (o, e) in out.iter().zip(pairs.robot.trajectories()) {
            assert_valid_robot(o);
            for t in 0..STEPS {
                for j in 0..7 {
                    sum += ((o.frame(t)[j] - e.frame(t)[j]) as f64).powi(2);
                    n += 1;
                }
            }
        }
        (sum / n as f64).sqrt()
    };
    let (before, after) = (rmse(&fresh), rmse(&model));
    assert!(after < 0.5 * before, "joint RMSE {before} -> {after} rad");
    // Reloaded from its finished checkpoint: the same outputs.
    let (again, reused) =
        train_paired(&pairs.human, &pairs.robot, &config, 6, &dir, &device).unwrap();
    assert!(reused);
    assert_eq!(
        again
            .human_to_robot(&pairs.human.trajectories()[..1])
            .unwrap()[0]
            .values,
        model
            .human_to_robot(&pairs.human.trajectories()[..1])
            .unwrap()[0]
            .values
    );
    // Unpaired data is refused.
    assert!(train_paired(
        &pairs.human,
        &pairs.robot.subset(&[0]).unwrap(),
        &config,
        6,
        &dir,
        &device
    )
    .is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}
