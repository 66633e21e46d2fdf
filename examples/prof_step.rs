use std::time::Instant;
use xembody::data::normalize::NormStats;
use xembody::data::{Embodiment, HUMAN_DIM, ROBOT_DIM, STEPS};
use xembody::model::{CycleVae, CycleVaeConfig, LossMode};
use xembody::nn::Optimizer;
use xembody::rng::Rng;
use xembody::{Adam, AdamConfig, Device, Tensor};
fn unit(e: Embodiment) -> NormStats {
    NormStats {
        embodiment: e,
        mean: vec![0.0; e.dim()],
        std: vec![1.0; e.dim()],
    }
}
fn main() {
    let device = Device::cpu();
    let model = CycleVae::new(
        CycleVaeConfig::default(),
        unit(Embodiment::Human),
        unit(Embodiment::Robot),
        1,
        &device,
    )
    .unwrap();
    let mut rng = Rng::new(2);
    let mut data = |n: usize| {
        Tensor::from_vec(
            (0..n).map(|_| rng.normal() as f32).collect(),
            &[128, n / 128],
            &device,
        )
        .unwrap()
    };
    let human = data(128 * STEPS * HUMAN_DIM);
    let robot = data(128 * STEPS * ROBOT_DIM);
    let mut adam = Adam::new(AdamConfig::adam(1e-4)).unwrap();
    let params = model.params();
    for i in 0..4 {
        let t0 = Instant::now();
        let terms = model
            .loss_terms(
                &human,
                &robot,
                LossMode::Sampled {
                    seed: 1,
                    offset: i * 8192,
                },
                0.01,
            )
            .unwrap();
        let v = terms.total.item().unwrap();
        let t1 = Instant::now();
        let grads = terms.total.backward().unwrap();
        let t2 = Instant::now();
        Optimizer::step(&mut adam, &params, &grads, 1e-4).unwrap();
        let t3 = Instant::now();
        println!(
            "fwd {:.1} ms  bwd {:.1} ms  adam {:.1} ms  loss {v}",
            (t1 - t0).as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3,
            (t3 - t2).as_secs_f64() * 1e3
        );
    }
}
