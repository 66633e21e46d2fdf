//! A small CycleVAE training run on synthetic human demos and a robot stand-in: every
//! loss term falls, and resuming from a checkpoint reproduces the uninterrupted run.

use xembody::data::dataset::{Dataset, ItemInfo};
use xembody::data::human::{generate, HumanOptions};
use xembody::data::{Embodiment, Trajectory, ROBOT_DIM, STEPS};
use xembody::model::cyclevae_task::CycleVaeTask;
use xembody::model::{CycleVae, CycleVaeConfig, CycleVaeTerms};
use xembody::rng::Rng;
use xembody::train::{train, LrSchedule, TrainConfig};
use xembody::{Adam, AdamConfig, Device};

/// Smooth robot-like trajectories (sinusoidal joints, a parabolic ball) standing in for the
/// expert's dataset in this test.
fn robot_stand_in(n: usize, seed: u64) -> Dataset {
    let trajs = (0..n)
        .map(|i| {
            let mut rng = Rng::for_item(seed, i as u64);
            let (amp, phase, lift) = (
                rng.range(0.1, 0.5),
                rng.range(0.0, 3.0),
                rng.range(0.2, 0.5),
            );
            let mut v = Vec::with_capacity(STEPS * ROBOT_DIM);
            for t in 0..STEPS {
                let s = t as f64 / (STEPS - 1) as f64;
                for c in 0..ROBOT_DIM {
                    let x = match c {
                        0..=6 => amp * (6.0 * s + phase + c as f64).sin(),
                        7 | 8 => (s * 3.0).fract(),
                        9 | 10 => 0.4 + 0.1 * c as f64,
                        _ => 0.3 + lift * 4.0 * s * (1.0 - s),
                    };
                    v.push(x as f32);
                }
            }
            Trajectory::new(Embodiment::Robot, 0.02, v).unwrap()
        })
        .collect();
    let info = (0..n)
        .map(|i| ItemInfo {
            index: i as u64,
            seed: Some(seed),
            task: None,
            success: true,
            ball: None,
        })
        .collect();
    Dataset::new(trajs, info).unwrap()
}

fn task(model_seed: u64, batch_seed: u64) -> CycleVaeTask {
    task_with(model_seed, batch_seed, |d| d)
}

/// [`task`] with its robot training set passed through `edit` (the model keeps the
/// statistics of the unedited set).
fn task_with(model_seed: u64, batch_seed: u64, edit: impl Fn(Dataset) -> Dataset) -> CycleVaeTask {
    let opts = HumanOptions {
        progress: false,
        ..HumanOptions::default()
    };
    // Validation sets of ~250 each: L_mean of two finite samples has a noise floor of
    // about latent * (1/n_h + 1/n_r) once latents have unit scale, which must sit well
    // below the initial value for the comparison to mean anything.
    let human = generate(600, 11, &opts).unwrap();
    let robot = robot_stand_in(500, 12);
    let (ht, hv) = human.split(0.4, 1).unwrap();
    let (rt, rv) = robot.split(0.5, 1).unwrap();
    let config = CycleVaeConfig {
        hidden: vec![64],
        latent: 6,
        map_hidden: 16,
        top_k: 3,
        // Pinned (not the default) so the KL bound below stays meaningful: the KL settles
        // where its weight balances the reconstruction.
        kl_weight: 1e-2,
        // Pinned at the paper's weight so L_mean and L_cov clearly fall in 200 steps.
        lambda_align: 1.0,
        // On, so that the motion terms are trained (and checked to fall) too.
        motion_weight: 0.1,
        feasibility_weight: 1.0,
        ..CycleVaeConfig::default()
    };
    let model = CycleVae::new(
        config,
        ht.stats().clone(),
        rt.stats().clone(),
        model_seed,
        &Device::cpu(),
    )
    .unwrap();
    CycleVaeTask::new(model, (ht, hv), (edit(rt), rv), (16, 16), batch_seed).unwrap()
}

fn config(name: &str, steps: usize) -> TrainConfig {
    let out_dir =
        std::env::temp_dir().join(format!("xembody-cvae-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out_dir);
    TrainConfig {
        steps,
        schedule: LrSchedule::WarmupCosine {
            peak: 2e-3,
            warmup: 10,
            total: 200,
            floor: 0.1,
        },
        clip_norm: Some(5.0),
        log_every: 10,
        val_every: 50,
        out_dir,
        resume: xembody::train::Resume::Exact,
        progress: false,
    }
}

#[test]
fn a_small_training_run_lowers_every_loss_term() {
    let mut t = task(3, 3);
    let before = t.validation_terms().unwrap();
    train(
        &mut t,
        &mut Adam::new(AdamConfig::adam(2e-3)).unwrap(),
        &config("lower", 200),
    )
    .unwrap();
    let after = t.validation_terms().unwrap();
    let (b, a) = (before.parts(), after.parts());
    for (i, name) in CycleVaeTerms::NAMES.iter().enumerate() {
        let (vb, va) = (b[i].item().unwrap(), a[i].item().unwrap());
        println!("{name}: {vb:.5} -> {va:.5}");
        if *name == "kl_h" || *name == "kl_r" {
            // The KL starts near 0 (an untrained encoder outputs mu ~ 0, logvar ~ 0) and
            // rises as the latent starts to carry information; it must stay bounded.
            assert!(va.is_finite() && va < 50.0, "{name} = {va}");
        } else {
            assert!(va < vb, "{name} did not fall: {vb} -> {va}");
        }
    }
    assert!(after.total.item().unwrap() < 0.8 * before.total.item().unwrap());
}

#[test]
fn resume_gives_the_same_weights_as_an_uninterrupted_run() {
    let weights = |t: &CycleVaeTask| -> Vec<u32> {
        t.model
            .params()
            .iter()
            .flat_map(|p| p.get().to_vec().unwrap())
            .map(f32::to_bits)
            .collect()
    };
    let mut full = task(4, 4);
    train(
        &mut full,
        &mut Adam::new(AdamConfig::adam(2e-3)).unwrap(),
        &config("full", 40),
    )
    .unwrap();
    let mut cfg = config("resume", 20);
    let mut first = task(4, 4);
    cfg.val_every = 10;
    train(
        &mut first,
        &mut Adam::new(AdamConfig::adam(2e-3)).unwrap(),
        &cfg,
    )
    .unwrap();
    cfg.steps = 40;
    let mut second = task(99, 4); // other initial weights: all state must come from the checkpoint
    train(
        &mut second,
        &mut Adam::new(AdamConfig::adam(2e-3)).unwrap(),
        &cfg,
    )
    .unwrap();
    let (a, b) = (weights(&second), weights(&full));
    let differing = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert_eq!(
        differing,
        0,
        "{differing} of {} weights differ after resume",
        a.len()
    );
}

#[test]
fn a_resume_on_other_training_data_is_refused_naming_the_data() {
    let mut cfg = config("other-data", 10);
    cfg.val_every = 10;
    let mut first = task(5, 5);
    let mut adam = Adam::new(AdamConfig::adam(2e-3)).unwrap();
    train(&mut first, &mut adam, &cfg).unwrap();
    let ck = cfg.out_dir.join("checkpoint.safetensors");
    let before = std::fs::read(&ck).unwrap();
    // One joint angle of one robot trajectory moved by 1 mrad: same sizes, same
    // normalisation statistics in the model, other data.
    let mut other = task_with(5, 5, |d| {
        let mut trajectories = d.trajectories().to_vec();
        trajectories[0].values[3] += 1e-3;
        Dataset::new(trajectories, d.info().to_vec()).unwrap()
    });
    cfg.steps = 20;
    let err = train(
        &mut other,
        &mut Adam::new(AdamConfig::adam(2e-3)).unwrap(),
        &cfg,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("cyclevae.train")
            && err.contains("mix two runs")
            && err.contains("checkpoint.safetensors"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&ck).unwrap(),
        before,
        "the refusal touched the checkpoint"
    );
}
