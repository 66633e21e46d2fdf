//! The human behavior transformer: causal masking, KV-cache generation against full
//! recomputation, gradients against finite differences, learning a periodic motion,
//! checkpoints, drift figures against closed forms, and the no-expert path's plumbing.

use xembody::checkpoint::Checkpoint;
use xembody::data::channels::{Embodiment, DT, HUMAN_DIM, ROBOT_DIM, STEPS};
use xembody::data::human::{simulate_demo, CameraModel};
use xembody::data::{Dataset, ItemInfo, NormStats, TaskParams, Trajectory};
use xembody::model::drift::{ballistic_rms, bone_lengths, detect_flight};
use xembody::model::{
    drift_report, synthesize_batch, synthesize_without_expert, BehaviorConfig, BehaviorLoss,
    BehaviorTask, BehaviorTransformer, EmbodimentMap, Sampling, SynthesisOptions,
};
use xembody::rng::Rng;
use xembody::sim::Ball;
use xembody::train::{train, LrSchedule, TrainConfig, TrainTask};
use xembody::{Adam, AdamConfig, Device, Result, Tensor};

fn tiny_config(context: usize) -> BehaviorConfig {
    BehaviorConfig {
        d_model: 16,
        layers: 2,
        heads: 2,
        mlp_width: 32,
        context,
    }
}

/// Statistics with a spread per channel, so normalisation is not the identity.
fn some_stats() -> NormStats {
    NormStats {
        embodiment: Embodiment::Human,
        mean: (0..HUMAN_DIM).map(|c| 0.1 * c as f64 - 1.0).collect(),
        std: (0..HUMAN_DIM).map(|c| 0.05 + 0.01 * c as f64).collect(),
    }
}

fn random_values(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| rng.gaussian(0.0, 1.0) as f32).collect()
}

/// Largest |a - b|; a NaN on either side (not both) counts as infinite, so it fails.
fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            if x == y || (x.is_nan() && y.is_nan()) {
                0.0
            } else if x.is_finite() && y.is_finite() {
                (x - y).abs()
            } else {
                f32::INFINITY
            }
        })
        .fold(0.0, f32::max)
}

#[test]
fn changing_a_later_frame_leaves_earlier_outputs_unchanged() {
    let dev = Device::cpu();
    let model = BehaviorTransformer::new(tiny_config(12), some_stats(), 3, &dev).unwrap();
    let (b, t, cut) = (2, 10, 5);
    let x = random_values(b * t * HUMAN_DIM, 1);
    let mut x2 = x.clone();
    for i in 0..b {
        for k in (cut + 1)..t {
            for c in 0..HUMAN_DIM {
                x2[(i * t + k) * HUMAN_DIM + c] += 0.7;
            }
        }
    }
    let run = |v: Vec<f32>| {
        let out = model
            .forward(&Tensor::from_vec(v, &[b, t, HUMAN_DIM], &dev).unwrap())
            .unwrap();
        (out.mean.to_vec().unwrap(), out.logvar.to_vec().unwrap())
    };
    let (m1, l1) = run(x);
    let (m2, l2) = run(x2);
    let rows = |v: &[f32], ks: std::ops::Range<usize>| -> Vec<f32> {
        (0..b)
            .flat_map(|i| {
                let ks = ks.clone();
                ks.flat_map(move |k| (0..HUMAN_DIM).map(move |c| (i * t + k) * HUMAN_DIM + c))
            })
            .map(|j| v[j])
            .collect()
    };
    // Outputs at positions 0..=cut see only unchanged frames: identical.
    assert_eq!(rows(&m1, 0..cut + 1), rows(&m2, 0..cut + 1));
    assert_eq!(rows(&l1, 0..cut + 1), rows(&l2, 0..cut + 1));
    // Position cut + 1 sees the change (its own frame and the attention over it).
    let later = max_abs_diff(&rows(&l1, cut + 1..t), &rows(&l2, cut + 1..t));
    assert!(later > 1e-3, "later outputs did not change ({later})");
}

fn prefixes(n: usize, frames: usize, seed: u64) -> Vec<Trajectory> {
    let stats = some_stats();
    (0..n)
        .map(|i| {
            let mut v = random_values(frames * HUMAN_DIM, seed + i as u64);
            stats.denormalize_in_place(&mut v).unwrap();
            Trajectory::new(Embodiment::Human, DT, v).unwrap()
        })
        .collect()
}

#[test]
fn kv_cache_generation_equals_recomputing_the_whole_prefix() {
    let dev = Device::cpu();
    let model = BehaviorTransformer::new(tiny_config(12), some_stats(), 4, &dev).unwrap();
    let pre = prefixes(3, 3, 10);
    for sampling in [Sampling::Mean, Sampling::Temperature(0.8)] {
        let cached = model.generate(&pre, 9, sampling, 77).unwrap();
        let full = model.generate_recomputing(&pre, 9, sampling, 77).unwrap();
        assert_eq!(cached.len(), 3);
        for (a, b) in cached.iter().zip(&full) {
            assert_eq!(a.steps(), 12);
            assert_eq!(a.embodiment, Embodiment::Human);
            let d = max_abs_diff(&a.values, &b.values);
            assert!(d < 1e-4, "{sampling:?}: cached vs recomputed differ by {d}");
        }
        for (a, p) in cached.iter().zip(&pre) {
            let d = max_abs_diff(&a.values[..3 * HUMAN_DIM], &p.values);
            assert!(d < 1e-5, "prefix changed by {d}");
        }
    }
    // Sampling varies demonstrations; the mean mode and another seed differ.
    let s1 = model
        .generate(&pre, 9, Sampling::Temperature(1.0), 1)
        .unwrap();
    let s2 = model
        .generate(&pre, 9, Sampling::Temperature(1.0), 2)
        .unwrap();
    assert!(max_abs_diff(&s1[0].values, &s2[0].values) > 1e-3);
    // Demonstration i's noise does not depend on the batch it is generated in.
    let alone = model
        .generate(&pre[..1], 9, Sampling::Temperature(1.0), 1)
        .unwrap();
    assert_eq!(alone[0], s1[0]);
    let rest = model
        .generate_items(&pre[1..], 9, Sampling::Temperature(1.0), 1, 1)
        .unwrap();
    assert_eq!(rest, s1[1..]);
    // Also across the internal batches of a long call (32 demos each on the CPU).
    let many = prefixes(40, 1, 50);
    let all = model
        .generate(&many, 3, Sampling::Temperature(1.0), 8)
        .unwrap();
    let tail = model
        .generate_items(&many[35..], 3, Sampling::Temperature(1.0), 8, 35)
        .unwrap();
    assert_eq!(tail, all[35..]);
    // Too long for the context, mixed prefix lengths: clear errors.
    let err = model
        .generate(&pre, 11, Sampling::Mean, 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("context"), "{err}");
    let mixed = vec![pre[0].clone(), prefixes(1, 2, 5).remove(0)];
    assert!(model.generate(&mixed, 2, Sampling::Mean, 0).is_err());
}

#[test]
fn gradients_match_finite_differences_on_a_tiny_model() {
    let dev = Device::cpu();
    let config = BehaviorConfig {
        d_model: 8,
        layers: 1,
        heads: 2,
        mlp_width: 16,
        context: 5,
    };
    let model = BehaviorTransformer::new(config, some_stats(), 9, &dev).unwrap();
    let (b, t) = (2, 4);
    let x = Tensor::from_vec(
        random_values(b * t * HUMAN_DIM, 20),
        &[b, t, HUMAN_DIM],
        &dev,
    )
    .unwrap();
    let y = Tensor::from_vec(
        random_values(b * t * HUMAN_DIM, 21),
        &[b, t, HUMAN_DIM],
        &dev,
    )
    .unwrap();
    // NLL uses both heads; the MSE term weights the mean path differently.
    let loss = |m: &BehaviorTransformer| -> f64 {
        let p = m.forward(&x).unwrap();
        let l = p.nll(&y).unwrap().add(&p.mse(&y).unwrap()).unwrap();
        l.item().unwrap() as f64
    };
    let p = model.forward(&x).unwrap();
    let grads = p
        .nll(&y)
        .unwrap()
        .add(&p.mse(&y).unwrap())
        .unwrap()
        .backward()
        .unwrap();
    let mut checked = 0;
    for param in model.params() {
        let value = param.get();
        let g = grads
            .get(&value)
            .unwrap_or_else(|| panic!("{} has no gradient", param.name()))
            .to_vec()
            .unwrap();
        let base = value.to_vec().unwrap();
        let n = base.len();
        // A few elements per parameter; the position table only has rows 0..t in use.
        let used = if param.name() == "behavior.position" {
            t * config.d_model
        } else {
            n
        };
        for &j in &[0, used / 3, used - 1] {
            let h = 1e-2f32;
            let mut plus = base.clone();
            plus[j] += h;
            param
                .set(Tensor::from_vec(plus, value.shape(), &dev).unwrap())
                .unwrap();
            let lp = loss(&model);
            let mut minus = base.clone();
            minus[j] -= h;
            param
                .set(Tensor::from_vec(minus, value.shape(), &dev).unwrap())
                .unwrap();
            let lm = loss(&model);
            param.set(value.clone()).unwrap();
            let fd = (lp - lm) / (2.0 * h as f64);
            let an = g[j] as f64;
            assert!(
                (fd - an).abs() <= 2e-3 + 3e-2 * an.abs(),
                "{}[{j}]: autograd {an:.6} vs finite difference {fd:.6}",
                param.name()
            );
            checked += 1;
        }
    }
    assert!(checked >= 3 * 15, "checked {checked} elements");
}

/// Demonstrations whose channels are sinusoids of period 16 frames with a random phase per
/// demo (and a fixed per-channel amplitude, offset and phase shift), plus small noise.
fn periodic_dataset(n: usize, seed: u64) -> Dataset {
    let mut trajectories = Vec::new();
    let mut info = Vec::new();
    for i in 0..n {
        let mut rng = Rng::for_item(seed, i as u64);
        let phase = rng.range(0.0, std::f64::consts::TAU);
        let mut v = Vec::with_capacity(STEPS * HUMAN_DIM);
        for k in 0..STEPS {
            for c in 0..HUMAN_DIM {
                let w = std::f64::consts::TAU / 16.0;
                let a = 0.05 + 0.01 * c as f64;
                let x = 0.2 * c as f64 + a * (w * k as f64 + phase + 0.3 * c as f64).sin();
                v.push((x + rng.gaussian(0.0, 0.002)) as f32);
            }
        }
        trajectories.push(Trajectory::new(Embodiment::Human, DT, v).unwrap());
        let task = TaskParams::sample(&mut rng, Ball::Tennis);
        info.push(ItemInfo::generated(i as u64, seed, task, true));
    }
    Dataset::new(trajectories, info).unwrap()
}

#[test]
fn a_small_model_learns_a_periodic_motion() {
    let dev = Device::cpu();
    let train_set = periodic_dataset(64, 1);
    let val_set = periodic_dataset(16, 2);
    let config = BehaviorConfig {
        d_model: 32,
        layers: 2,
        heads: 2,
        mlp_width: 64,
        context: 24,
    };
    let model = BehaviorTransformer::new(config, train_set.stats().clone(), 5, &dev).unwrap();
    let mut task =
        BehaviorTask::new(model, &train_set, &val_set, 16, BehaviorLoss::Nll, 7).unwrap();
    // "Next frame = this frame" error, in normalised units: what the untrained model predicts.
    let stats = train_set.stats();
    let mut still = 0.0;
    let mut count = 0;
    for t in val_set.trajectories() {
        let z = stats.normalize(t).unwrap();
        for k in 0..config.context {
            for c in 0..HUMAN_DIM {
                still += (z.values[(k + 1) * HUMAN_DIM + c] - z.values[k * HUMAN_DIM + c]).powi(2)
                    as f64;
                count += 1;
            }
        }
    }
    let still = still / count as f64;
    let out_dir =
        std::env::temp_dir().join(format!("xembody-behavior-learn-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out_dir);
    let steps = 150;
    let cfg = TrainConfig {
        steps,
        schedule: LrSchedule::WarmupCosine {
            peak: 3e-3,
            warmup: 10,
            total: steps,
            floor: 0.1,
        },
        clip_norm: Some(1.0),
        log_every: 10,
        val_every: 50,
        out_dir: out_dir.clone(),
        resume: xembody::train::Resume::Never,
        progress: false,
    };
    let mut adam = Adam::new(AdamConfig::adam(3e-3)).unwrap();
    let report = train(&mut task, &mut adam, &cfg).unwrap();
    let (nll, mse) = (
        report.final_validation[1] as f64,
        report.final_validation[2] as f64,
    );

    assert!(
        mse < 0.02 * still,
        "validation mse {mse} vs stand-still {still}"
    );
    assert!(nll < -1.0, "validation nll {nll}");

    // Generation continues the motion: the mean rollout from 4 true frames tracks the
    // true continuation far better than standing still at the 4th frame.
    let truth = &val_set.trajectories()[0];
    let prefix = Trajectory::new(
        Embodiment::Human,
        DT,
        truth.values[..4 * HUMAN_DIM].to_vec(),
    )
    .unwrap();
    let gen = task
        .model()
        .generate(&[prefix], 20, Sampling::Mean, 0)
        .unwrap()
        .remove(0);
    let (mut err, mut still_err) = (0.0f64, 0.0f64);
    for k in 4..24 {
        for c in 0..HUMAN_DIM {
            let s = stats.std[c];
            let truth_v = truth.values[k * HUMAN_DIM + c] as f64;
            err += ((gen.values[k * HUMAN_DIM + c] as f64 - truth_v) / s).powi(2);
            still_err += ((truth.values[3 * HUMAN_DIM + c] as f64 - truth_v) / s).powi(2);
        }
    }

    assert!(
        err < 0.02 * still_err,
        "rollout error {err} vs stand-still {still_err}"
    );
    std::fs::remove_dir_all(&out_dir).unwrap();
}

#[test]
fn checkpoint_round_trip_gives_the_same_model() {
    let dev = Device::cpu();
    let model = BehaviorTransformer::new(tiny_config(8), some_stats(), 11, &dev).unwrap();
    let dir = std::env::temp_dir().join(format!("xembody-behavior-ck-{}", std::process::id()));
    let path = dir.join("model.safetensors");
    let mut ck = Checkpoint::new();
    model.save_into(&mut ck).unwrap();
    ck.save(&path).unwrap();
    let back = BehaviorTransformer::load(&path, &dev).unwrap();
    assert_eq!(back.config(), model.config());
    assert_eq!(back.stats(), model.stats());
    let x = Tensor::from_vec(
        random_values(2 * 5 * HUMAN_DIM, 3),
        &[2, 5, HUMAN_DIM],
        &dev,
    )
    .unwrap();
    let (a, b) = (model.forward(&x).unwrap(), back.forward(&x).unwrap());
    assert_eq!(a.mean.to_vec().unwrap(), b.mean.to_vec().unwrap());
    assert_eq!(a.logvar.to_vec().unwrap(), b.logvar.to_vec().unwrap());
    let pre = prefixes(2, 1, 4);
    assert_eq!(
        model
            .generate(&pre, 7, Sampling::Temperature(1.0), 5)
            .unwrap(),
        back.generate(&pre, 7, Sampling::Temperature(1.0), 5)
            .unwrap()
    );
    // A checkpoint without the behavior metadata is refused, naming the file.
    let mut other = Checkpoint::new();
    other.set_meta("cyclevae.config", "{}");
    other.save(&path).unwrap();
    let err = BehaviorTransformer::load(&path, &dev)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("model.safetensors") && err.contains("behavior.config"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn drift_is_zero_on_exact_demos_and_matches_the_closed_form_for_wrong_gravity() {
    // Noise-free, level camera: rigid bones and an exactly ballistic ball.
    let camera = CameraModel {
        tilt_sigma: 0.0,
        ..CameraModel::default().noiseless()
    };
    let mut rng = Rng::new(3);
    let mut demos = Vec::new();
    for i in 0..4 {
        let task = TaskParams::sample(&mut rng, Ball::ALL[i % 2]);
        let demo = simulate_demo(&task, &camera, &mut rng).unwrap();
        let flight = detect_flight(&demo.trajectory).expect("flight detected");
        let start = flight.start as f64 * DT;
        // Detection lags the release by the few frames the ball needs to clear the hand,
        // and ends before the catch.
        assert!(
            start >= demo.events.release && start < demo.events.release + 0.1,
            "{start} vs {:?}",
            demo.events
        );
        assert!((flight.end as f64 - 1.0) * DT <= demo.events.catch + 1e-9);
        demos.push(demo.trajectory);
    }
    let r = drift_report(&demos, 1).unwrap();
    assert_eq!(r.released, 4);
    assert!(r.bone_error_max_mm < 1e-3, "{r}");
    assert_eq!(r.runaway_demos, 0, "{r}");
    // Stretch one demo's forearm in one frame: wrist and hand slide along elbow -> wrist,
    // so that bone grows by exactly the shift and no other bone changes.
    let stretched = |demo: &Trajectory, frame: usize, shift_m: f32| {
        let mut v: Vec<f32> = (0..demo.steps())
            .flat_map(|k| demo.frame(k).to_vec())
            .collect();
        let f = &mut v[frame * HUMAN_DIM..(frame + 1) * HUMAN_DIM];
        let dir: Vec<f32> = (0..3).map(|c| f[6 + c] - f[3 + c]).collect();
        let len = dir.iter().map(|x| x * x).sum::<f32>().sqrt();
        for keypoint in 2..7 {
            for c in 0..3 {
                f[3 * keypoint + c] += shift_m * dir[c] / len;
            }
        }
        Trajectory::new(Embodiment::Human, DT, v).unwrap()
    };
    for (shift_mm, runaway) in [(40.0f32, 0usize), (60.0, 1)] {
        let mut set = demos.clone();
        set[2] = stretched(&demos[2], 70, shift_mm * 1e-3);
        let r = drift_report(&set, 1).unwrap();
        assert_eq!(r.runaway_demos, runaway, "shift {shift_mm} mm: {r}");
        assert!((r.bone_error_max_mm - shift_mm as f64).abs() < 0.01, "{r}");
    }
    assert!(r.ballistic_rms_max_mm < 1e-3, "{r}");
    assert!(r.ballistic_early_rms_mean_mm < 1e-3, "{r}");

    // A hand-made demo: palm fixed, ball held 5 cm above it, tossed at frame 20 with
    // half of gravity, caught back at frame 60.
    let mut v = Vec::new();
    let g_half = 0.5 * 9.81;
    for k in 0..STEPS {
        let mut frame = vec![0.0f32; HUMAN_DIM];
        for (j, x) in [0.0, 0.1, 0.3, 0.4, 0.42, 0.45, 0.47].iter().enumerate() {
            frame[3 * j] = *x;
            frame[3 * j + 2] = 1.0;
        }
        let s = (k as f64 - 20.0) * DT;
        let lift = if (20..60).contains(&k) {
            2.0 * s - 0.5 * g_half * s * s
        } else {
            0.0
        };
        frame[28] = ((0.3 + 0.4 + 0.42) / 3.0) as f32;
        frame[30] = (1.05 + lift.max(0.0)) as f32;
        v.extend(frame);
    }
    let demo = Trajectory::new(Embodiment::Human, DT, v).unwrap();
    let flight = detect_flight(&demo).unwrap();
    let n = flight.len() as f64;
    // Residual of a s^2 after the best line over n equally spaced points (discrete
    // Legendre polynomial of degree 2): RMS = a dt^2 sqrt((n^2 - 1)(n^2 - 4) / 180).
    let a = 0.5 * (9.81 - g_half);
    let want = a * DT * DT * ((n * n - 1.0) * (n * n - 4.0) / 180.0).sqrt();
    let got = ballistic_rms(&demo, flight);
    assert!((got - want).abs() < 1e-6 + 1e-3 * want, "{got} vs {want}");
    assert!(
        want > 0.005,
        "the case must be far from ballistic ({want} m)"
    );
    assert_eq!(bone_lengths(demo.frame(0))[0], 0.1f32 as f64);
}

/// A fixed linear stand-in for the CycleVAE: the human frame is a base pose shifted by
/// the robot's first joint; the robot frame repeats human channels 0..12 plus 1.
struct LinearMap {
    base: Vec<f32>,
}

impl EmbodimentMap for LinearMap {
    fn robot_to_human(&self, trajectories: &[Trajectory]) -> Result<Vec<Trajectory>> {
        trajectories
            .iter()
            .map(|t| {
                let v = (0..t.steps())
                    .flat_map(|k| {
                        let q = t.frame(k)[0];
                        self.base.iter().map(move |b| b + q)
                    })
                    .collect();
                Trajectory::new(Embodiment::Human, t.dt, v)
            })
            .collect()
    }
    fn human_to_robot(&self, demos: &[Trajectory]) -> Result<Vec<Trajectory>> {
        demos
            .iter()
            .map(|d| {
                let v = (0..d.steps())
                    .flat_map(|k| {
                        d.frame(k)[..ROBOT_DIM]
                            .iter()
                            .map(|x| x + 1.0)
                            .collect::<Vec<_>>()
                    })
                    .collect();
                Trajectory::new(Embodiment::Robot, d.dt, v)
            })
            .collect()
    }
}

#[test]
fn no_expert_synthesis_keeps_the_mapped_prefix_and_maps_back() {
    let dev = Device::cpu();
    let stats = some_stats();
    let model = BehaviorTransformer::new(tiny_config(STEPS), stats.clone(), 2, &dev).unwrap();
    let map = LinearMap {
        base: stats.mean.iter().map(|&m| m as f32).collect(),
    };
    let state: Vec<f32> = (0..ROBOT_DIM).map(|c| 0.05 * c as f32).collect();
    let robot = synthesize_without_expert(&map, &model, &state, 9).unwrap();
    assert_eq!(robot.embodiment, Embodiment::Robot);
    assert_eq!(robot.steps(), STEPS);

    let starts: Vec<Trajectory> = (0..3)
        .map(|i| {
            let s: Vec<f32> = (0..ROBOT_DIM)
                .map(|c| 0.05 * c as f32 + 0.1 * i as f32)
                .collect();
            Trajectory::new(Embodiment::Robot, DT, s).unwrap()
        })
        .collect();
    let out = synthesize_batch(&map, &model, &starts, &SynthesisOptions::default(), 9).unwrap();
    assert_eq!(out.len(), 3);
    // Item 0 of the batch is the single call (same noise element), robot side included.
    assert_eq!(out[0].robot, robot);
    for (i, s) in out.iter().enumerate() {
        assert_eq!(s.human.steps(), STEPS);
        // The prefix is the mapped human frame of the held initial state.
        let q = starts[i].frame(0)[0];
        let want: Vec<f32> = map.base.iter().map(|b| b + q).collect();
        assert!(max_abs_diff(s.human.frame(0), &want) < 1e-5);
        // The robot side is the mapping of the completed demonstration.
        assert_eq!(
            s.robot,
            map.human_to_robot(std::slice::from_ref(&s.human)).unwrap()[0]
        );
    }
    // A three-frame prefix of a moving robot is held, mapped, and three frames kept.
    let mut moving = Vec::new();
    for k in 0..3 {
        moving.extend((0..ROBOT_DIM).map(|c| 0.01 * c as f32 + 0.2 * k as f32));
    }
    let moving = Trajectory::new(Embodiment::Robot, DT, moving).unwrap();
    let options = SynthesisOptions {
        prefix_frames: 3,
        sampling: Sampling::Mean,
        first_item: 0,
    };
    let s = synthesize_batch(&map, &model, &[moving], &options, 0)
        .unwrap()
        .remove(0);
    for k in 0..3 {
        let want: Vec<f32> = map.base.iter().map(|b| b + 0.2 * k as f32).collect();
        assert!(max_abs_diff(s.human.frame(k), &want) < 1e-5, "frame {k}");
    }
    let err = synthesize_without_expert(&map, &model, &state[..11], 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("11 values"), "{err}");
}

#[test]
fn the_task_trains_on_shifted_frames_and_reports_both_losses() {
    let dev = Device::cpu();
    let data = periodic_dataset(6, 4);
    let model =
        BehaviorTransformer::new(tiny_config(STEPS), data.stats().clone(), 1, &dev).unwrap();
    let mut task = BehaviorTask::new(model, &data, &data, 2, BehaviorLoss::Mse, 3).unwrap();
    assert_eq!(task.batch_indices(5), task.batch_indices(5));
    assert_ne!(task.batch_indices(5), task.batch_indices(6));
    let terms = task.train_loss(0).unwrap();
    let mse = terms.terms[1].item().unwrap();
    assert_eq!(terms.total.item().unwrap(), mse);
    // Validation by hand: the model on frames 0..127 against frames 1..128 of every demo.
    let v = task.validate().unwrap();
    let idx: Vec<usize> = (0..6).collect();
    let z = data.normalized_batch(&idx, data.stats()).unwrap();
    let w = STEPS * HUMAN_DIM;
    let x: Vec<f32> = z
        .chunks(w)
        .flat_map(|d| d[..(STEPS - 1) * HUMAN_DIM].to_vec())
        .collect();
    let y: Vec<f32> = z.chunks(w).flat_map(|d| d[HUMAN_DIM..].to_vec()).collect();
    let shape = [6, STEPS - 1, HUMAN_DIM];
    let p = task
        .model()
        .forward(&Tensor::from_vec(x, &shape, &dev).unwrap())
        .unwrap();
    let y = Tensor::from_vec(y, &shape, &dev).unwrap();
    assert!((v[2] - p.mse(&y).unwrap().item().unwrap()).abs() < 1e-5);
    assert!((v[1] - p.nll(&y).unwrap().item().unwrap()).abs() < 1e-4);
    assert_eq!(v[0], v[2]);
}

/// Input noise perturbs the training inputs reproducibly per step and leaves validation
/// (clean inputs) alone.
#[test]
fn input_noise_is_reproducible_per_step_and_spares_validation() {
    let dev = Device::cpu();
    let data = periodic_dataset(6, 4);
    let task = |sigma: f32| {
        let model =
            BehaviorTransformer::new(tiny_config(STEPS), data.stats().clone(), 1, &dev).unwrap();
        BehaviorTask::new(model, &data, &data, 2, BehaviorLoss::Mse, 3)
            .unwrap()
            .with_input_noise(sigma)
            .unwrap()
    };
    let loss =
        |t: &mut BehaviorTask, step: usize| t.train_loss(step).unwrap().total.item().unwrap();
    let (mut clean, mut zero, mut noisy) = (task(0.0), task(0.0), task(0.5));
    assert_eq!(loss(&mut clean, 0).to_bits(), loss(&mut zero, 0).to_bits());
    let a = loss(&mut noisy, 0);
    assert_eq!(
        a.to_bits(),
        loss(&mut noisy, 0).to_bits(),
        "same step, same noise"
    );
    assert_ne!(a, loss(&mut clean, 0), "noise changes the training loss");
    // Steps 0 and 1 share no noise: with the same batch drawn twice they would still differ.
    let mut noisy_b = task(0.5);
    assert_ne!(loss(&mut noisy_b, 1), loss(&mut clean, 1));
    assert_eq!(noisy.validate().unwrap(), clean.validate().unwrap());
    let model =
        BehaviorTransformer::new(tiny_config(STEPS), data.stats().clone(), 1, &dev).unwrap();
    let bad = BehaviorTask::new(model, &data, &data, 2, BehaviorLoss::Mse, 3)
        .unwrap()
        .with_input_noise(-1.0);
    assert!(bad.is_err());
}

#[test]
fn the_wgpu_device_gives_the_cpu_results() {
    // Any wgpu adapter will do, including a software one (lavapipe) on machines without a GPU.
    let Ok(gpu) = Device::gpu_soft() else {
        eprintln!("no wgpu adapter: GPU comparison not run");
        return;
    };
    let cpu = Device::cpu();
    let model = BehaviorTransformer::new(tiny_config(12), some_stats(), 6, &cpu).unwrap();
    let mut ck = Checkpoint::new();
    model.save_into(&mut ck).unwrap();
    let on_gpu = BehaviorTransformer::from_checkpoint(&ck, &gpu).unwrap();
    let (b, t) = (3, 7);
    let x = random_values(b * t * HUMAN_DIM, 12);
    let y = random_values(b * t * HUMAN_DIM, 13);
    let run = |m: &BehaviorTransformer, dev: &Device| {
        let xt = Tensor::from_vec(x.clone(), &[b, t, HUMAN_DIM], dev).unwrap();
        let yt = Tensor::from_vec(y.clone(), &[b, t, HUMAN_DIM], dev).unwrap();
        let p = m.forward(&xt).unwrap();
        let loss = p.nll(&yt).unwrap();
        let grads = loss.backward().unwrap();
        let g: Vec<f32> = m
            .params()
            .iter()
            .flat_map(|q| grads.get(&q.get()).unwrap().to_vec().unwrap())
            .collect();
        (p.mean.to_vec().unwrap(), loss.item().unwrap(), g)
    };
    let (m_cpu, l_cpu, g_cpu) = run(&model, &cpu);
    let (m_gpu, l_gpu, g_gpu) = run(&on_gpu, &gpu);
    assert!(max_abs_diff(&m_cpu, &m_gpu) < 1e-4, "{}", gpu.describe());
    assert!((l_cpu - l_gpu).abs() < 1e-4);
    assert!(max_abs_diff(&g_cpu, &g_gpu) < 1e-3);
    let pre = prefixes(2, 2, 30);
    let a = model
        .generate(&pre, 6, Sampling::Temperature(1.0), 3)
        .unwrap();
    let c = on_gpu
        .generate(&pre, 6, Sampling::Temperature(1.0), 3)
        .unwrap();
    for (u, v) in a.iter().zip(&c) {
        assert!(max_abs_diff(&u.values, &v.values) < 1e-3);
    }
}

#[test]
fn training_resumes_exactly_from_its_checkpoint() {
    let dev = Device::cpu();
    let data = periodic_dataset(8, 6);
    let config = tiny_config(16);
    let run = |steps: usize, dir: &std::path::Path| -> Vec<u32> {
        let model = BehaviorTransformer::new(config, data.stats().clone(), 2, &dev).unwrap();
        let mut task = BehaviorTask::new(model, &data, &data, 4, BehaviorLoss::Nll, 5).unwrap();
        let cfg = TrainConfig {
            steps,
            schedule: LrSchedule::WarmupCosine {
                peak: 1e-3,
                warmup: 2,
                total: 6,
                floor: 0.1,
            },
            clip_norm: Some(1.0),
            log_every: 1,
            val_every: 3,
            out_dir: dir.to_path_buf(),
            resume: xembody::train::Resume::Exact,
            progress: false,
        };
        train(
            &mut task,
            &mut Adam::new(AdamConfig::adam(1e-3)).unwrap(),
            &cfg,
        )
        .unwrap();
        task.params()
            .iter()
            .flat_map(|p| p.get().to_vec().unwrap())
            .map(f32::to_bits)
            .collect()
    };
    let base = std::env::temp_dir().join(format!("xembody-behavior-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let full = run(6, &base.join("full"));
    run(3, &base.join("split"));
    let resumed = run(6, &base.join("split"));
    assert_eq!(
        resumed, full,
        "resumed run differs from the uninterrupted one"
    );
    // The checkpoint carries what rebuilding the model needs.
    let ck = Checkpoint::load(&base.join("split").join("checkpoint.safetensors")).unwrap();
    assert!(ck.meta("behavior.config").is_some() && ck.meta("behavior.train").is_some());
    assert_eq!(ck.meta("train.step"), Some("6"));
    std::fs::remove_dir_all(&base).unwrap();
}

/// Layers deeper than one gemm block (an MLP of 1000, a width of 520): a demonstration
/// still has the same bits alone as in a batch, in either decode chunk of a long call.
#[test]
fn wide_models_generate_each_demonstration_as_it_would_alone() {
    let dev = Device::cpu();
    for (d_model, mlp_width) in [(16, 1000), (520, 64)] {
        let config = BehaviorConfig {
            d_model,
            layers: 1,
            heads: 2,
            mlp_width,
            context: 6,
        };
        let model = BehaviorTransformer::new(config, some_stats(), 4, &dev).unwrap();
        let many = prefixes(40, 1, 50);
        let all = model
            .generate(&many, 5, Sampling::Temperature(1.0), 8)
            .unwrap();
        for i in [0usize, 5, 33, 39] {
            let alone = model
                .generate_items(&many[i..i + 1], 5, Sampling::Temperature(1.0), 8, i)
                .unwrap();
            assert_eq!(
                alone[0], all[i],
                "width {d_model}, MLP {mlp_width}: demo {i}"
            );
        }
        let full = model
            .generate_recomputing(&many[..3], 5, Sampling::Temperature(1.0), 8)
            .unwrap();
        for (a, b) in all.iter().zip(&full) {
            let d = max_abs_diff(&a.values, &b.values);
            assert!(
                d < 1e-3,
                "width {d_model}: cached vs recomputed differ by {d}"
            );
        }
    }
}

/// One demonstration alone (the fused single-sequence rollout) has the bits it has in a
/// batch (the tensor path), for prefixes whose attention runs row by row (1 and 4 frames)
/// and in tiles (6), for heads of 16 (the grouped AVX-512 kernel) and of 8, filling the
/// whole context.
#[test]
fn a_demonstration_alone_has_its_batch_bits_for_every_prefix_length() {
    let dev = Device::cpu();
    for (d_model, heads) in [(64, 4), (24, 3)] {
        let config = BehaviorConfig {
            d_model,
            layers: 2,
            heads,
            mlp_width: 48,
            context: 10,
        };
        let model = BehaviorTransformer::new(config, some_stats(), 9, &dev).unwrap();
        for p in [1usize, 4, 6] {
            let pre = prefixes(5, p, 20 + p as u64);
            let steps = 11 - p;
            for sampling in [Sampling::Mean, Sampling::Temperature(0.9)] {
                let all = model.generate(&pre, steps, sampling, 3).unwrap();
                for i in [0usize, 4] {
                    let alone = model
                        .generate_items(&pre[i..i + 1], steps, sampling, 3, i)
                        .unwrap();
                    assert_eq!(
                        alone[0], all[i],
                        "width {d_model}, {heads} heads, prefix {p}, {sampling:?}: demo {i}"
                    );
                }
            }
        }
    }
}
