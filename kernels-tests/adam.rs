//! Adam/AdamW against a scalar f64 reference over hundreds of steps; state round trips.

use crate::common::random_vec;
use xembody::checkpoint::Checkpoint;
use xembody::nn::{Optimizer, Param};
use xembody::{Adam, AdamConfig, Device, Tensor};

/// Textbook Adam (Kingma & Ba 2015, Algorithm 1) in f64, with the L2 or decoupled
/// (Loshchilov & Hutter 2019) weight decay, on one scalar.
struct ScalarAdam {
    c: AdamConfig,
    m: f64,
    v: f64,
    t: i32,
}

impl ScalarAdam {
    fn step(&mut self, p: f64, g: f64) -> f64 {
        let c = &self.c;
        let (b1, b2, lr, wd) = (
            c.beta1 as f64,
            c.beta2 as f64,
            c.lr as f64,
            c.weight_decay as f64,
        );
        self.t += 1;
        let g = if c.decoupled { g } else { g + wd * p };
        self.m = b1 * self.m + (1.0 - b1) * g;
        self.v = b2 * self.v + (1.0 - b2) * g * g;
        let m_hat = self.m / (1.0 - b1.powi(self.t));
        let v_hat = self.v / (1.0 - b2.powi(self.t));
        let p = if c.decoupled { p * (1.0 - lr * wd) } else { p };
        p - lr * m_hat / (v_hat.sqrt() + c.eps as f64)
    }
}

/// Loss sum(w * (p - target)^2 + 0.1 p^4) whose gradient the reference computes by hand.
fn loss_and_reference_grad(p: &Tensor, w: &[f32], target: &[f32]) -> (Tensor, Vec<f64>) {
    let dev = p.device().clone();
    let wt = Tensor::from_vec(w.to_vec(), p.shape(), &dev).unwrap();
    let tt = Tensor::from_vec(target.to_vec(), p.shape(), &dev).unwrap();
    let loss = p
        .sub(&tt)
        .unwrap()
        .square()
        .unwrap()
        .mul(&wt)
        .unwrap()
        .add(&p.powf(4.0).unwrap().mul_scalar(0.1).unwrap())
        .unwrap()
        .sum_all()
        .unwrap();
    let pv = p.to_vec().unwrap();
    let g = (0..pv.len())
        .map(|i| 2.0 * w[i] as f64 * (pv[i] - target[i]) as f64 + 0.4 * (pv[i] as f64).powi(3))
        .collect();
    (loss, g)
}

#[test]
fn adam_and_adamw_track_scalar_reference_for_300_steps() {
    let dev = Device::cpu();
    let n = 37;
    let w = random_vec(n, 0.5, 2.0, 90);
    let target = random_vec(n, -1.0, 1.0, 91);
    for config in [
        AdamConfig::adam(0.01),
        AdamConfig {
            weight_decay: 0.05,
            ..AdamConfig::adam(0.02)
        },
        AdamConfig::adamw(0.02, 0.1),
    ] {
        let params = vec![Param::new(
            "w",
            Tensor::var(random_vec(n, -2.0, 2.0, 92), &[n], &dev).unwrap(),
        )];
        let mut adam = Adam::new(config).unwrap();
        let mut refs: Vec<ScalarAdam> = (0..n)
            .map(|_| ScalarAdam {
                c: config,
                m: 0.0,
                v: 0.0,
                t: 0,
            })
            .collect();
        let mut ref_p: Vec<f64> = params[0]
            .get()
            .to_vec()
            .unwrap()
            .iter()
            .map(|&x| x as f64)
            .collect();
        let mut worst = 0.0f64;
        for step in 0..300 {
            let (loss, _) = loss_and_reference_grad(&params[0].get(), &w, &target);
            let grads = loss.backward().unwrap();
            adam.step(&params, &grads).unwrap();
            // Reference fed the f64 gradient at its own f64 parameters.
            for i in 0..n {
                let p = ref_p[i];
                let g = 2.0 * w[i] as f64 * (p - target[i] as f64) + 0.4 * p.powi(3);
                ref_p[i] = refs[i].step(p, g);
            }
            let got = params[0].get().to_vec().unwrap();
            let err = got
                .iter()
                .zip(&ref_p)
                .map(|(&a, b)| (a as f64 - b).abs())
                .fold(0.0, crate::common::worst_of);
            worst = worst.max(err);
            assert!(
                err < 1e-5,
                "{config:?} step {step}: |p - reference| = {err}"
            );
            assert!(params[0].get().is_var());
        }
        assert_eq!(adam.step_count(), 300);
        println!("adam {config:?}: max |p - f64 reference| over 300 steps = {worst:.2e}");
    }
}

#[test]
fn adam_state_round_trips_and_skips_params_without_grad() {
    let dev = Device::cpu();
    let n = 9;
    let w = random_vec(n, 0.5, 2.0, 93);
    let target = random_vec(n, -1.0, 1.0, 94);
    let fresh = || {
        vec![
            Param::new(
                "layer.w",
                Tensor::var(random_vec(n, -1.0, 1.0, 95), &[n], &dev).unwrap(),
            ),
            Param::new("unused", Tensor::var(vec![7.0, 8.0], &[2], &dev).unwrap()),
        ]
    };
    let run = |params: &[Param], adam: &mut dyn Optimizer, steps: usize| {
        for _ in 0..steps {
            let (loss, _) = loss_and_reference_grad(&params[0].get(), &w, &target);
            let grads = loss.backward().unwrap();
            adam.step(params, &grads, 0.05).unwrap();
        }
    };
    let config = AdamConfig::adamw(0.05, 0.01);
    let straight = fresh();
    let mut a = Adam::new(config).unwrap();
    run(&straight, &mut a, 40);

    // Named tensors.
    let resumed = fresh();
    let mut b = Adam::new(config).unwrap();
    run(&resumed, &mut b, 25);
    let saved = b.state_tensors().unwrap();
    let names: Vec<&str> = saved.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        ["adam.step", "adam.m.layer.w", "adam.v.layer.w"],
        "the unused parameter never had a gradient"
    );
    let mut c = Adam::new(config).unwrap();
    c.load_state_tensors(&saved).unwrap();
    assert_eq!(c.step_count(), 25);
    run(&resumed, &mut c, 15);
    assert_eq!(
        straight[0].get().to_vec().unwrap(),
        resumed[0].get().to_vec().unwrap(),
        "resumed run differs"
    );
    assert_eq!(
        straight[1].get().to_vec().unwrap(),
        vec![7.0, 8.0],
        "a param without grad is untouched"
    );

    // Through a checkpoint, as the trainer stores it.
    let via_ck = fresh();
    let mut d = Adam::new(config).unwrap();
    run(&via_ck, &mut d, 25);
    let mut ck = Checkpoint::new();
    ck.put_params(&via_ck).unwrap();
    d.save_state(&mut ck, "opt.").unwrap();
    let reloaded = fresh();
    ck.load_params(&reloaded, &dev).unwrap();
    let mut e = Adam::new(config).unwrap();
    Optimizer::load_state(&mut e, &ck, "opt.", &reloaded, &dev).unwrap();
    run(&reloaded, &mut e, 15);
    assert_eq!(
        straight[0].get().to_vec().unwrap(),
        reloaded[0].get().to_vec().unwrap(),
        "run resumed from a checkpoint differs"
    );

    let mut bad = saved.clone();
    bad.retain(|(n, _)| n != "adam.v.layer.w");
    assert!(
        c.load_state_tensors(&bad).is_err(),
        "m without v is rejected"
    );
    assert!(Adam::new(AdamConfig {
        beta1: 1.0,
        ..config
    })
    .is_err());
}
