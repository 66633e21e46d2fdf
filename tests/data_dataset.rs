//! Dataset: construction checks, normalisation, splits, flat batches.

use xembody::data::channels::{DT, HUMAN_DIM, ROBOT_DIM, STEPS};
use xembody::data::human::{self, HumanOptions};
use xembody::data::normalize::STD_FLOOR;
use xembody::data::{Dataset, Embodiment, ItemInfo, NormStats, Trajectory};

fn humans(n: usize) -> Dataset {
    human::generate(
        n,
        21,
        &HumanOptions {
            progress: false,
            ..HumanOptions::default()
        },
    )
    .unwrap()
}

fn info(i: u64) -> ItemInfo {
    ItemInfo {
        index: i,
        seed: None,
        task: None,
        success: true,
        ball: None,
    }
}

fn robot(fill: f32, steps: usize, dt: f64) -> Trajectory {
    Trajectory::new(Embodiment::Robot, dt, vec![fill; steps * ROBOT_DIM]).unwrap()
}

#[test]
fn rejects_mixed_embodiments_lengths_and_time_steps() {
    let h = humans(1).trajectories()[0].clone();
    let err = Dataset::new(vec![robot(0.0, STEPS, DT), h], vec![info(0), info(1)])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("mixed embodiments") && err.contains("human"),
        "{err}"
    );
    let err = Dataset::new(
        vec![robot(0.0, STEPS, DT), robot(0.0, 64, DT)],
        vec![info(0), info(1)],
    )
    .unwrap_err();
    assert!(err.to_string().contains("64 steps"), "{err}");
    let err = Dataset::new(
        vec![robot(0.0, STEPS, DT), robot(0.0, STEPS, 0.01)],
        vec![info(0), info(1)],
    )
    .unwrap_err();
    assert!(err.to_string().contains("mixed time steps"), "{err}");
    let err = Dataset::new(vec![robot(0.0, STEPS, DT)], vec![]).unwrap_err();
    assert!(err.to_string().contains("metadata"), "{err}");
    assert!(Dataset::new(vec![], vec![]).is_err());
}

#[test]
fn statistics_are_per_channel_over_all_frames_and_normalisation_round_trips() {
    let set = humans(20);
    let s = set.stats();
    assert_eq!(s.dim(), HUMAN_DIM);
    // Recompute channel 7 (elbow z) by hand over every frame.
    let xs: Vec<f64> = set
        .trajectories()
        .iter()
        .flat_map(|t| t.channel(7))
        .map(|v| v as f64)
        .collect();
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let std = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
    assert!((s.mean[7] - mean).abs() < 1e-12 && (s.std[7] - std).abs() < 1e-12);
    assert!(s.std.iter().all(|&v| v >= STD_FLOOR));

    // Normalised data has zero mean and unit std per channel; denormalising gives it back.
    let all: Vec<usize> = (0..set.len()).collect();
    let z = set.normalized_batch(&all, s).unwrap();
    assert_eq!(z.len(), set.len() * STEPS * HUMAN_DIM);
    for c in [0, 7, 22, 30] {
        let col: Vec<f64> = z.chunks_exact(HUMAN_DIM).map(|f| f[c] as f64).collect();
        let m = col.iter().sum::<f64>() / col.len() as f64;
        let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / col.len() as f64;
        assert!(
            m.abs() < 1e-5 && (v - 1.0).abs() < 1e-4,
            "channel {c}: mean {m}, var {v}"
        );
    }
    let t = &set.trajectories()[3];
    let back = s.denormalize(&s.normalize(t).unwrap()).unwrap();
    for (a, b) in back.values.iter().zip(&t.values) {
        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{a} vs {b}");
    }
    let mut flat = z.clone();
    s.denormalize_in_place(&mut flat).unwrap();
    let raw = set.batch(&all).unwrap();
    assert!(flat
        .iter()
        .zip(&raw)
        .all(|(a, b)| (a - b).abs() <= 1e-6 * b.abs().max(1.0)));
    let from = Dataset::trajectories_from_batch(Embodiment::Human, DT, &raw).unwrap();
    assert_eq!(from, set.trajectories());
}

#[test]
fn constant_channels_get_the_floor_not_a_division_by_zero() {
    let set = Dataset::new(
        vec![robot(0.5, STEPS, DT), robot(0.5, STEPS, DT)],
        vec![info(0), info(1)],
    )
    .unwrap();
    assert!(set.stats().std.iter().all(|&s| s == STD_FLOOR));
    let z = set.normalized_batch(&[0], set.stats()).unwrap();
    assert!(z.iter().all(|&v| v == 0.0));
    let other = NormStats::from_trajectories(Embodiment::Human, humans(1).trajectories()).unwrap();
    assert!(set.normalized_batch(&[0], &other).is_err());
}

#[test]
fn split_is_deterministic_disjoint_and_complete() {
    let set = humans(40);
    let (train, val) = set.split_indices(0.2, 5).unwrap();
    assert_eq!((train.len(), val.len()), (32, 8));
    assert_eq!(
        set.split_indices(0.2, 5).unwrap(),
        (train.clone(), val.clone())
    );
    assert_ne!(set.split_indices(0.2, 6).unwrap().1, val);
    let mut all: Vec<usize> = train.iter().chain(&val).copied().collect();
    all.sort_unstable();
    assert_eq!(all, (0..40).collect::<Vec<_>>());
    let (tr, va) = set.split(0.2, 5).unwrap();
    assert_eq!(va.trajectories()[0], set.trajectories()[val[0]]);
    assert_eq!(va.info()[1].index, val[1] as u64);
    assert_eq!(tr.len() + va.len(), set.len());
    // A tiny fraction still gives one validation item; bad fractions are refused.
    assert_eq!(set.split_indices(0.001, 1).unwrap().1.len(), 1);
    assert!(set.split_indices(1.0, 1).is_err());
    assert!(set
        .batch(&[40])
        .unwrap_err()
        .to_string()
        .contains("out of range"));
}
