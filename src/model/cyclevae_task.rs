//! Training a CycleVAE on unpaired human and robot datasets with the shared trainer.

use super::cyclevae::{CycleVae, CycleVaeTerms, LossMode};
use crate::checkpoint::Checkpoint;
use crate::data::dataset::Dataset;
use crate::data::Embodiment;
use crate::error::{Error, Result};
use crate::nn::Param;
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};
use crate::train::{LossTerms, TrainTask};

/// Largest number of validation trajectories per embodiment scored at each validation.
const VALIDATION_CAP: usize = 256;

/// A CycleVAE with its training and validation data.
pub struct CycleVaeTask {
    /// The model being trained.
    pub model: CycleVae,
    human_train: Dataset,
    robot_train: Dataset,
    human_val: Dataset,
    robot_val: Dataset,
    /// Human trajectories per batch.
    pub human_batch: usize,
    /// Robot trajectories per batch.
    pub robot_batch: usize,
    seed: u64,
    /// Sizes and fingerprints of the four sets, recorded in checkpoints so a resume on
    /// other data is refused.
    data_identity: serde_json::Value,
}

impl CycleVaeTask {
    /// Wraps `model` with train/validation splits of each embodiment.
    pub fn new(
        model: CycleVae,
        (human_train, human_val): (Dataset, Dataset),
        (robot_train, robot_val): (Dataset, Dataset),
        batch: (usize, usize),
        seed: u64,
    ) -> Result<CycleVaeTask> {
        for (name, d, e) in [
            ("human training set", &human_train, Embodiment::Human),
            ("human validation set", &human_val, Embodiment::Human),
            ("robot training set", &robot_train, Embodiment::Robot),
            ("robot validation set", &robot_val, Embodiment::Robot),
        ] {
            if d.is_empty() || d.embodiment() != e {
                return Err(Error::invalid(
                    name,
                    format!("needs at least one {} trajectory", e.name()),
                ));
            }
        }
        if batch.0 < 2 || batch.1 < 2 {
            return Err(Error::invalid(
                "batch sizes",
                format!("need >= 2 per embodiment for covariances, got {batch:?}"),
            ));
        }
        let set = |d: &Dataset| serde_json::json!({ "len": d.len(), "fingerprint": format!("{:016x}", d.fingerprint()) });
        let data_identity = serde_json::json!({
            "human_batch": batch.0,
            "robot_batch": batch.1,
            "seed": seed,
            "human_train": set(&human_train),
            "human_val": set(&human_val),
            "robot_train": set(&robot_train),
            "robot_val": set(&robot_val),
        });
        Ok(CycleVaeTask {
            data_identity,
            model,
            human_train,
            robot_train,
            human_val,
            robot_val,
            human_batch: batch.0,
            robot_batch: batch.1,
            seed,
        })
    }

    fn batch_tensor(
        &self,
        data: &Dataset,
        indices: &[usize],
        embodiment: Embodiment,
    ) -> Result<Tensor> {
        let stats = match embodiment {
            Embodiment::Human => &self.model.human_stats,
            Embodiment::Robot => &self.model.robot_stats,
        };
        let values = data.normalized_batch(indices, stats)?;
        Tensor::from_vec(
            values,
            &[indices.len(), data.item_width()],
            self.model.device(),
        )
    }

    /// Indices of step `step`'s unpaired batches, drawn with replacement from both sets
    /// (the human set is larger; each step sees both), a function of (seed, step) only.
    pub fn batch_indices(&self, step: usize) -> (Vec<usize>, Vec<usize>) {
        let mut rng = Rng::for_item(self.seed, step as u64);
        let h = (0..self.human_batch)
            .map(|_| rng.below(self.human_train.len()))
            .collect();
        let r = (0..self.robot_batch)
            .map(|_| rng.below(self.robot_train.len()))
            .collect();
        (h, r)
    }

    /// Terms of training step `step` (sampled latents).
    pub fn step_terms(&self, step: usize) -> Result<CycleVaeTerms> {
        let (hi, ri) = self.batch_indices(step);
        let human = self.batch_tensor(&self.human_train, &hi, Embodiment::Human)?;
        let robot = self.batch_tensor(&self.robot_train, &ri, Embodiment::Robot)?;
        let per_step = ((self.human_batch + self.robot_batch) * self.model.config.latent) as u64;
        let mode = LossMode::Sampled {
            seed: self.seed,
            offset: step as u64 * per_step,
        };
        self.model
            .loss_terms(&human, &robot, mode, self.model.kl_weight_at(step))
    }

    /// Deterministic terms on (up to 256 of) each validation set.
    pub fn validation_terms(&self) -> Result<CycleVaeTerms> {
        let hi: Vec<usize> = (0..self.human_val.len().min(VALIDATION_CAP)).collect();
        let ri: Vec<usize> = (0..self.robot_val.len().min(VALIDATION_CAP)).collect();
        if hi.len() < 2 || ri.len() < 2 {
            return Err(Error::invalid(
                "validation sets",
                "need at least 2 trajectories of each embodiment",
            ));
        }
        let human = self.batch_tensor(&self.human_val, &hi, Embodiment::Human)?;
        let robot = self.batch_tensor(&self.robot_val, &ri, Embodiment::Robot)?;
        crate::tensor::no_grad(|| {
            self.model.loss_terms(
                &human,
                &robot,
                LossMode::Deterministic,
                self.model.config.kl_weight,
            )
        })
    }
}

impl TrainTask for CycleVaeTask {
    fn params(&self) -> Vec<Param> {
        self.model.params()
    }

    fn term_names(&self) -> Vec<String> {
        CycleVaeTerms::NAMES.iter().map(|s| s.to_string()).collect()
    }

    fn train_loss(&mut self, step: usize) -> Result<LossTerms> {
        let terms = self.step_terms(step)?;
        Ok(LossTerms {
            terms: terms.parts(),
            total: terms.total,
        })
    }

    fn validate(&mut self) -> Result<Vec<f32>> {
        let terms = self.validation_terms()?;
        let mut out = vec![terms.total.item()?];
        for t in terms.parts() {
            out.push(t.item()?);
        }
        Ok(out)
    }

    fn save_extra(&self, ck: &mut Checkpoint) -> Result<()> {
        self.model.save_into(ck)?;
        ck.set_meta("cyclevae.train", self.data_identity.to_string());
        Ok(())
    }

    fn device(&self) -> &Device {
        self.model.device()
    }
}
