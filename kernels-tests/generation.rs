//! Generation on the GPU keeps `BehaviorTransformer::generate`'s promise that a
//! demonstration does not depend on how many are generated with it: its bits alone equal
//! its bits in a batch, for a layer within one matmul tile row and for an MLP far deeper.

use super::common::gpu_or_skip;
use xembody::data::{Embodiment, NormStats, Trajectory, DT, HUMAN_DIM};
use xembody::model::{BehaviorConfig, BehaviorTransformer, Sampling};

#[test]
fn gpu_generation_gives_a_demonstration_the_same_bits_alone_and_in_a_batch() {
    let Some(gpu) = gpu_or_skip("generation") else {
        return;
    };
    let stats = NormStats {
        embodiment: Embodiment::Human,
        mean: vec![0.0; HUMAN_DIM],
        std: vec![1.0; HUMAN_DIM],
    };
    let prefixes: Vec<Trajectory> = (0..40)
        .map(|i| {
            let frame = (0..HUMAN_DIM)
                .map(|c| ((i * 31 + c) as f32 * 0.37).sin())
                .collect();
            Trajectory::new(Embodiment::Human, DT, frame).unwrap()
        })
        .collect();
    for (d_model, mlp_width) in [(16, 37), (16, 1000)] {
        let config = BehaviorConfig {
            d_model,
            layers: 1,
            heads: 2,
            mlp_width,
            context: 6,
        };
        let model = BehaviorTransformer::new(config, stats.clone(), 4, &gpu).unwrap();
        let sampling = Sampling::Temperature(1.0);
        let all = model.generate(&prefixes, 5, sampling, 8).unwrap();
        for i in [0usize, 5, 33, 39] {
            let alone = model
                .generate_items(&prefixes[i..i + 1], 5, sampling, 8, i)
                .unwrap();
            assert_eq!(alone[0], all[i], "MLP {mlp_width}: demonstration {i}");
        }
        // And the GPU's demonstrations are the CPU's up to rounding.
        let cpu = BehaviorTransformer::new(config, stats.clone(), 4, &xembody::Device::cpu())
            .unwrap()
            .generate(&prefixes[..3], 5, sampling, 8)
            .unwrap();
        for (g, c) in all.iter().zip(&cpu) {
            let d = g
                .values
                .iter()
                .zip(&c.values)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(d < 1e-3, "MLP {mlp_width}: GPU against CPU by {d}");
        }
    }
    // A prefix of six frames (attended in one pass of six query rows), four heads: the
    // single-sequence rollout against the same sequences in a batch.
    let config = BehaviorConfig {
        d_model: 32,
        layers: 2,
        heads: 4,
        mlp_width: 24,
        context: 9,
    };
    let model = BehaviorTransformer::new(config, stats, 5, &gpu).unwrap();
    let long: Vec<Trajectory> = (0..3)
        .map(|i| {
            let frames = (0..6 * HUMAN_DIM)
                .map(|c| ((i * 7 + c) as f32 * 0.21).cos())
                .collect();
            Trajectory::new(Embodiment::Human, DT, frames).unwrap()
        })
        .collect();
    let sampling = Sampling::Temperature(0.8);
    let all = model.generate(&long, 4, sampling, 2).unwrap();
    for i in 0..3 {
        let alone = model
            .generate_items(&long[i..i + 1], 4, sampling, 2, i)
            .unwrap();
        assert_eq!(alone[0], all[i], "six-frame prefix: demonstration {i}");
    }
}
