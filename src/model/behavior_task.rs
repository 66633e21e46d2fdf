//! Next-frame training of the behavior transformer as a [`TrainTask`] for the shared
//! trainer: inputs are frames `0..T-1` of each demonstration, targets frames `1..T`.

use super::behavior::BehaviorTransformer;
use crate::checkpoint::Checkpoint;
use crate::data::channels::{Embodiment, HUMAN_DIM, STEPS};
use crate::data::dataset::Dataset;
use crate::error::{Error, Result};
use crate::nn::Param;
use crate::rng::Rng;
use crate::tensor::{no_grad, Device, Tensor};
use crate::train::{LossTerms, TrainTask};
use serde::{Deserialize, Serialize};

/// Which loss is minimised (both are always reported).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BehaviorLoss {
    /// Gaussian negative log-likelihood of the next frame (trains mean and variance).
    Nll,
    /// Squared error of the predicted mean (the variance head is left untrained, so
    /// generate with [`super::Sampling::Mean`]).
    Mse,
}

impl std::str::FromStr for BehaviorLoss {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "nll" => Ok(BehaviorLoss::Nll),
            "mse" => Ok(BehaviorLoss::Mse),
            other => Err(Error::invalid(
                "loss",
                format!("{other:?} is not nll or mse"),
            )),
        }
    }
}

/// Most validation demonstrations evaluated per validation (a fixed, leading subset).
const MAX_VALIDATION: usize = 512;
/// Demonstrations per validation forward pass.
const VALIDATION_CHUNK: usize = 64;
/// Mixed into the seed for the batch streams so they differ from initialisation's.
const BATCH_STREAM: u64 = 0x0B47_C4E5;
/// Mixed into the seed for the input-noise streams.
const NOISE_STREAM: u64 = 0x1A9E_7215;

/// Default standard deviation of the training-input noise, normalised units (see
/// [`BehaviorTask::with_input_noise`]). About the model's one-step prediction error
/// (validation MSE 0.003, so an RMS of 0.055). Measured at the paper scale (2,000 steps,
/// 1,000 generated demos at temperature 1): bone-length error 90 mm without noise and
/// 5.4 mm with it (real demos 4.8 mm), ballistic error after release 177 mm and 7.0 mm;
/// mapped through the CycleVAE, 27 and 95 of 100 paired tasks succeed.
pub const DEFAULT_INPUT_NOISE: f32 = 0.05;

/// The behavior transformer with its normalised training and validation demonstrations.
pub struct BehaviorTask {
    model: BehaviorTransformer,
    train: Vec<f32>,
    train_len: usize,
    val: Vec<f32>,
    val_len: usize,
    batch: usize,
    frames: usize,
    loss: BehaviorLoss,
    seed: u64,
    input_noise: f32,
    /// Fingerprints of the training and validation sets, recorded in checkpoints so a
    /// resume on other data is refused.
    fingerprints: (u64, u64),
}

impl BehaviorTask {
    /// A task training `model` on `train` (normalised with the model's statistics, which
    /// should be the training set's), validating on `val`, `batch` demos per step, with
    /// [`DEFAULT_INPUT_NOISE`] on the training inputs.
    pub fn new(
        model: BehaviorTransformer,
        train: &Dataset,
        val: &Dataset,
        batch: usize,
        loss: BehaviorLoss,
        seed: u64,
    ) -> Result<BehaviorTask> {
        for (name, d) in [("training", train), ("validation", val)] {
            if d.embodiment() != Embodiment::Human {
                return Err(Error::invalid(
                    "BehaviorTask",
                    format!("{name} set is {} data", d.embodiment().name()),
                ));
            }
        }
        if batch == 0 {
            return Err(Error::invalid("BehaviorTask", "batch must be > 0"));
        }
        // Sequences as long as the context allows: `context` inputs predict as many targets.
        let frames = (model.config().context + 1).min(STEPS);
        let all = |d: &Dataset, limit: usize| -> Result<(Vec<f32>, usize)> {
            let n = d.len().min(limit);
            let idx: Vec<usize> = (0..n).collect();
            Ok((d.normalized_batch(&idx, model.stats())?, n))
        };
        let (train_values, train_len) = all(train, usize::MAX)?;
        let (val_values, val_len) = all(val, MAX_VALIDATION)?;
        Ok(BehaviorTask {
            fingerprints: (train.fingerprint(), val.fingerprint()),
            model,
            train: train_values,
            train_len,
            val: val_values,
            val_len,
            batch,
            frames,
            loss,
            seed,
            input_noise: DEFAULT_INPUT_NOISE,
        })
    }

    /// Adds Gaussian noise of standard deviation `sigma` (normalised units) to the
    /// training inputs, not the targets: the model learns to predict the clean next frame
    /// from a perturbed history, so in generation it pulls its own errors back instead
    /// of compounding them (a standard remedy for exposure bias). Validation stays clean.
    pub fn with_input_noise(mut self, sigma: f32) -> Result<BehaviorTask> {
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(Error::invalid(
                "BehaviorTask",
                format!("input noise {sigma} must be finite and >= 0"),
            ));
        }
        self.input_noise = sigma;
        Ok(self)
    }

    /// The model being trained.
    pub fn model(&self) -> &BehaviorTransformer {
        &self.model
    }

    /// Inputs (frames `0..frames-1`) and targets (`1..frames`) of the items `indices` of
    /// the flat normalised buffer `values`, `[n, frames - 1, 31]` each.
    fn pairs(&self, values: &[f32], indices: &[usize]) -> Result<(Tensor, Tensor)> {
        let width = STEPS * HUMAN_DIM;
        let span = (self.frames - 1) * HUMAN_DIM;
        let mut x = Vec::with_capacity(indices.len() * span);
        let mut y = Vec::with_capacity(indices.len() * span);
        for &i in indices {
            let item = &values[i * width..(i + 1) * width];
            x.extend_from_slice(&item[..span]);
            y.extend_from_slice(&item[HUMAN_DIM..HUMAN_DIM + span]);
        }
        let shape = [indices.len(), self.frames - 1, HUMAN_DIM];
        let device = self.model.device();
        Ok((
            Tensor::from_vec(x, &shape, device)?,
            Tensor::from_vec(y, &shape, device)?,
        ))
    }

    /// The items of training step `step`: `batch` draws with replacement from the
    /// stream of `(seed, step)`.
    pub fn batch_indices(&self, step: usize) -> Vec<usize> {
        let mut rng = Rng::for_item(self.seed ^ BATCH_STREAM, step as u64);
        (0..self.batch).map(|_| rng.below(self.train_len)).collect()
    }
}

impl TrainTask for BehaviorTask {
    fn params(&self) -> Vec<Param> {
        self.model.params()
    }

    fn term_names(&self) -> Vec<String> {
        vec!["nll".into(), "mse".into()]
    }

    fn train_loss(&mut self, step: usize) -> Result<LossTerms> {
        let idx = self.batch_indices(step);
        let (mut x, y) = self.pairs(&self.train, &idx)?;
        if self.input_noise > 0.0 {
            // Philox noise on the device from the (seed, step) stream, so a run stays
            // reproducible and resumes exactly.
            let noise =
                Tensor::randn(x.shape(), self.seed ^ NOISE_STREAM, step as u64, x.device())?;
            x = x.add(&noise.mul_scalar(self.input_noise)?)?;
        }
        let pred = self.model.forward(&x)?;
        let nll = pred.nll(&y)?;
        let mse = pred.mse(&y)?;
        let total = match self.loss {
            BehaviorLoss::Nll => nll.clone(),
            BehaviorLoss::Mse => mse.clone(),
        };
        Ok(LossTerms {
            total,
            terms: vec![nll, mse],
        })
    }

    fn validate(&mut self) -> Result<Vec<f32>> {
        no_grad(|| {
            let (mut nll, mut mse) = (0.0f64, 0.0f64);
            let all: Vec<usize> = (0..self.val_len).collect();
            for chunk in all.chunks(VALIDATION_CHUNK) {
                let (x, y) = self.pairs(&self.val, chunk)?;
                let pred = self.model.forward(&x)?;
                let w = chunk.len() as f64 / self.val_len as f64;
                nll += pred.nll(&y)?.item()? as f64 * w;
                mse += pred.mse(&y)?.item()? as f64 * w;
            }
            let total = match self.loss {
                BehaviorLoss::Nll => nll,
                BehaviorLoss::Mse => mse,
            };
            Ok(vec![total as f32, nll as f32, mse as f32])
        })
    }

    fn save_extra(&self, ck: &mut Checkpoint) -> Result<()> {
        self.model.save_into(ck)?;
        let train = serde_json::json!({
            "loss": self.loss,
            "batch": self.batch,
            "seed": self.seed,
            "frames": self.frames,
            "input_noise": self.input_noise,
            "train_demos": self.train_len,
            "val_demos": self.val_len,
            "train_fingerprint": format!("{:016x}", self.fingerprints.0),
            "val_fingerprint": format!("{:016x}", self.fingerprints.1),
        });
        ck.set_meta("behavior.train", train.to_string());
        Ok(())
    }

    fn device(&self) -> &Device {
        self.model.device()
    }
}
