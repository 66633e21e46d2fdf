//! The shared training loop: it lowers the loss, resumes exactly, and stops on NaN
//! keeping the last good checkpoint.

use xembody::checkpoint::Checkpoint;
use xembody::nn::{Activation, Mlp, Param, Sgd};
use xembody::rng::Rng;
use xembody::train::{train, LossTerms, LrSchedule, TrainConfig, TrainTask};
use xembody::{Device, Result, Tensor};

/// Fits y = 2 x0 - x1 with a tiny MLP; batches drawn from (seed, step).
struct Regression {
    mlp: Mlp,
    device: Device,
    poison_at: Option<usize>,
    /// Saved as the task's config: a resume with another must be refused.
    config: &'static str,
}

impl Regression {
    fn new(device: &Device) -> Regression {
        let mlp = Mlp::new(
            "reg",
            &[2, 8, 1],
            Activation::Tanh,
            &mut Rng::new(5),
            device,
        )
        .unwrap();
        Regression {
            mlp,
            device: device.clone(),
            poison_at: None,
            config: "regression",
        }
    }

    fn batch(&self, seed: u64) -> Result<(Tensor, Tensor)> {
        let mut rng = Rng::new(seed);
        let x: Vec<f32> = (0..64).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        let y: Vec<f32> = x.chunks(2).map(|p| 2.0 * p[0] - p[1]).collect();
        Ok((
            Tensor::from_vec(x, &[32, 2], &self.device)?,
            Tensor::from_vec(y, &[32, 1], &self.device)?,
        ))
    }
}

impl TrainTask for Regression {
    fn params(&self) -> Vec<Param> {
        self.mlp.params()
    }
    fn term_names(&self) -> Vec<String> {
        vec!["abs_err".into()]
    }
    fn train_loss(&mut self, step: usize) -> Result<LossTerms> {
        let (x, y) = self.batch(1000 + step as u64)?;
        let pred = self.mlp.forward(&x)?;
        let mut total = pred.mse_loss(&y)?;
        if self.poison_at == Some(step) {
            total = total.mul_scalar(f32::NAN)?;
        }
        let abs_err = pred.sub(&y)?.abs()?.mean_all()?;
        Ok(LossTerms {
            total,
            terms: vec![abs_err],
        })
    }
    fn validate(&mut self) -> Result<Vec<f32>> {
        let (x, y) = self.batch(7)?;
        let pred = self.mlp.forward(&x)?;
        Ok(vec![
            pred.mse_loss(&y)?.item()?,
            pred.sub(&y)?.abs()?.mean_all()?.item()?,
        ])
    }
    fn save_extra(&self, ck: &mut Checkpoint) -> Result<()> {
        ck.set_meta("task", self.config);
        Ok(())
    }
    fn device(&self) -> &Device {
        &self.device
    }
}

fn config(dir: &str, steps: usize) -> TrainConfig {
    let out_dir = std::env::temp_dir().join(format!("xembody-train-{}-{dir}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out_dir);
    TrainConfig {
        steps,
        schedule: LrSchedule::WarmupCosine {
            peak: 0.1,
            warmup: 5,
            total: 60,
            floor: 0.1,
        },
        clip_norm: Some(5.0),
        log_every: 1,
        val_every: 10,
        out_dir,
        resume: xembody::train::Resume::Exact,
        progress: false,
    }
}

fn weights(task: &Regression) -> Vec<u32> {
    task.params()
        .iter()
        .flat_map(|p| p.get().to_vec().unwrap())
        .map(f32::to_bits)
        .collect()
}

#[test]
fn training_lowers_loss_and_resume_matches_an_uninterrupted_run() {
    let dev = Device::cpu();
    let mut full = Regression::new(&dev);
    let initial = full.validate().unwrap();
    let cfg = config("full", 60);
    let report = train(&mut full, &mut Sgd::new(0.0, 0.9), &cfg).unwrap();
    assert!(
        report.final_validation[0] < 0.2 * initial[0],
        "{:?} -> {:?}",
        initial,
        report.final_validation
    );
    for f in [
        "checkpoint.safetensors",
        "train.csv",
        "val.csv",
        "train.png",
        "val.png",
    ] {
        assert!(cfg.out_dir.join(f).exists(), "missing {f}");
    }

    // Interrupted at step 30 (a checkpoint is written every 10 steps), then resumed.
    let mut first = Regression::new(&dev);
    let mut cfg_a = config("resumed", 30);
    train(&mut first, &mut Sgd::new(0.0, 0.9), &cfg_a).unwrap();
    cfg_a.steps = 60;
    let mut second = Regression::new(&dev); // fresh weights: everything must come from the checkpoint
    let report = train(&mut second, &mut Sgd::new(0.0, 0.9), &cfg_a).unwrap();
    assert_eq!(report.start_step, 30);
    assert_eq!(
        weights(&second),
        weights(&full),
        "resumed run differs from the uninterrupted one"
    );
    let rows = std::fs::read_to_string(cfg_a.out_dir.join("train.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 61, "one header and one row per step");
}

#[test]
fn a_nan_loss_stops_with_a_clear_error_and_keeps_the_last_good_checkpoint() {
    let dev = Device::cpu();
    let mut task = Regression::new(&dev);
    task.poison_at = Some(25);
    let cfg = config("nan", 60);
    let err = train(&mut task, &mut Sgd::new(0.0, 0.9), &cfg)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("step 25") && err.contains("total") && err.contains("checkpoint"),
        "{err}"
    );
    let ck = Checkpoint::load(&cfg.out_dir.join("checkpoint.safetensors")).unwrap();
    assert_eq!(ck.meta("train.step"), Some("20"));
}

#[test]
fn a_resume_that_does_not_match_the_checkpoint_is_refused() {
    let dev = Device::cpu();
    let cfg = config("mismatch", 30);
    train(&mut Regression::new(&dev), &mut Sgd::new(0.0, 0.9), &cfg).unwrap();
    let before = std::fs::read(cfg.out_dir.join("checkpoint.safetensors")).unwrap();
    // Fewer steps than the checkpoint has.
    let fewer = TrainConfig {
        steps: 20,
        ..cfg.clone()
    };
    let err = train(&mut Regression::new(&dev), &mut Sgd::new(0.0, 0.9), &fewer)
        .unwrap_err()
        .to_string();
    assert!(err.contains("step 30") && err.contains("20 steps"), "{err}");
    // Another config.
    let mut other = Regression::new(&dev);
    other.config = "another regression";
    let longer = TrainConfig {
        steps: 40,
        ..cfg.clone()
    };
    let err = train(&mut other, &mut Sgd::new(0.0, 0.9), &longer)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("task") && err.contains("mix two runs"),
        "{err}"
    );
    // Neither refusal touched the checkpoint.
    assert_eq!(
        std::fs::read(cfg.out_dir.join("checkpoint.safetensors")).unwrap(),
        before
    );
}

#[test]
fn a_kill_after_the_curve_flush_leaves_no_duplicate_rows_and_no_temp_files() {
    let dev = Device::cpu();
    let full_cfg = config("kill-full", 60);
    train(
        &mut Regression::new(&dev),
        &mut Sgd::new(0.0, 0.9),
        &full_cfg,
    )
    .unwrap();
    let full_train = std::fs::read_to_string(full_cfg.out_dir.join("train.csv")).unwrap();
    let full_val = std::fs::read_to_string(full_cfg.out_dir.join("val.csv")).unwrap();

    let mut cfg = config("kill", 30);
    train(&mut Regression::new(&dev), &mut Sgd::new(0.0, 0.9), &cfg).unwrap();
    // What a kill between the curve flush at step 40 and the checkpoint's rename leaves:
    // curve rows beyond the checkpoint (train steps 30..39, validation 40) and the
    // checkpoint's temporary file (a PID above the kernel's maximum never runs).
    let later_train: String = full_train
        .lines()
        .skip(31)
        .take(10)
        .map(|l| format!("{l}\n"))
        .collect();
    let train_csv = cfg.out_dir.join("train.csv");
    let mut text = std::fs::read_to_string(&train_csv).unwrap();
    text.push_str(&later_train);
    std::fs::write(&train_csv, text).unwrap();
    let val_csv = cfg.out_dir.join("val.csv");
    let mut text = std::fs::read_to_string(&val_csv).unwrap();
    text.push_str(full_val.lines().nth(4).unwrap());
    text.push('\n');
    std::fs::write(&val_csv, text).unwrap();
    let temp = cfg.out_dir.join(".checkpoint.safetensors.tmp-4294967295");
    std::fs::write(&temp, b"half a checkpoint").unwrap();

    cfg.steps = 60;
    let report = train(&mut Regression::new(&dev), &mut Sgd::new(0.0, 0.9), &cfg).unwrap();
    assert_eq!(report.start_step, 30);
    assert!(!temp.exists(), "the dead writer's temporary file is left");
    assert_eq!(std::fs::read_to_string(&train_csv).unwrap(), full_train);
    assert_eq!(std::fs::read_to_string(&val_csv).unwrap(), full_val);
}

#[test]
fn a_deliberate_fine_tune_starts_from_the_weights_and_is_recorded() {
    use xembody::train::{Resume, FINE_TUNED_FROM};
    let dev = Device::cpu();
    let cfg = config("fine-tune", 30);
    let mut source = Regression::new(&dev);
    train(&mut source, &mut Sgd::new(0.0, 0.9), &cfg).unwrap();
    let mut other = Regression::new(&dev);
    other.config = "another regression";
    let tune = TrainConfig {
        steps: 20,
        resume: Resume::OrFineTune,
        ..cfg.clone()
    };
    let report = train(&mut other, &mut Sgd::new(0.0, 0.9), &tune).unwrap();
    assert_eq!(
        report.start_step, 0,
        "a fine-tune is a new run of its own steps"
    );
    let ck = Checkpoint::load(&cfg.out_dir.join("checkpoint.safetensors")).unwrap();
    let from = ck.meta(FINE_TUNED_FROM).expect("the fine-tune is recorded");
    assert!(
        from.contains("\"step\":30") && from.contains("task"),
        "{from}"
    );
    assert_eq!(ck.meta("train.step"), Some("20"));
    assert_eq!(ck.meta("task"), Some("another regression"));
    // The fine-tune's own checkpoint then resumes exactly, keeping the record.
    let mut again = Regression::new(&dev);
    again.config = "another regression";
    let longer = TrainConfig {
        steps: 25,
        resume: Resume::Exact,
        ..cfg.clone()
    };
    let report = train(&mut again, &mut Sgd::new(0.0, 0.9), &longer).unwrap();
    assert_eq!(report.start_step, 20);
    let ck = Checkpoint::load(&cfg.out_dir.join("checkpoint.safetensors")).unwrap();
    assert_eq!(ck.meta(FINE_TUNED_FROM), Some(from));
}
