//! Every model the main job trains (or reuses from the run folder), and the data that
//! only the baselines need, made stage by stage in run order.

use super::baselines_stage::{labelled_set, paired_training_set};
use super::behavior_stage::train_behavior;
use super::config::PipelineConfig;
use super::cyclevae_stage::{train_variant, variants, VariantId};
use super::datasets::{Datasets, PairedSet};
use super::stage::{Stage, StageTimes};
use crate::error::{Error, Result};
use crate::eval::baselines::bc::{load_finished_bc, train_bc, RobotPolicy};
use crate::eval::baselines::decision::{train_decision, DecisionTransformer};
use crate::eval::baselines::paired::{train_paired, PairedConfig, PairedMapping};
use crate::eval::baselines::LabelledSet;
use crate::model::{BehaviorTransformer, CycleVae};
use std::path::{Path, PathBuf};

/// The folders of a run.
#[derive(Clone, Debug)]
pub struct RunFolders {
    /// The four datasets and the paired training set.
    pub data: PathBuf,
    /// One folder per CycleVAE variant.
    pub cyclevae: PathBuf,
    /// The behavior transformer.
    pub behavior: PathBuf,
    /// The behaviour-cloning policy.
    pub bc: PathBuf,
    /// The paired supervised mapping.
    pub paired: PathBuf,
    /// The Decision Transformer and its labelled set.
    pub decision: PathBuf,
}

impl RunFolders {
    /// The folders inside the run folder `out`.
    pub fn new(out: &Path) -> RunFolders {
        RunFolders {
            data: out.join("data"),
            cyclevae: out.join("cyclevae"),
            behavior: out.join("behavior"),
            bc: out.join("bc"),
            paired: out.join("paired"),
            decision: out.join("decision_transformer"),
        }
    }

    /// Every trained model's folder (cleared together when a run starts fresh).
    pub fn model_folders(&self) -> [&Path; 5] {
        [
            &self.cyclevae,
            &self.behavior,
            &self.bc,
            &self.paired,
            &self.decision,
        ]
    }
}

/// The trained models of a run.
pub struct TrainedModels {
    /// Every CycleVAE variant, in training order.
    pub cyclevae: Vec<(VariantId, CycleVae)>,
    /// The human behavior transformer.
    pub behavior: BehaviorTransformer,
    /// The imitation-learning (behaviour-cloning) policy.
    pub policy: RobotPolicy,
    /// The paired training set of the supervised upper bound.
    pub paired_train: PairedSet,
    /// The paired supervised mapping.
    pub paired: PairedMapping,
    /// The return-labelled perturbed experts of the Decision Transformer.
    pub labelled: LabelledSet,
    /// The Decision Transformer.
    pub decision: DecisionTransformer,
}

impl TrainedModels {
    /// The trained CycleVAE of `variant`.
    pub fn cyclevae(&self, variant: VariantId) -> Result<&CycleVae> {
        self.cyclevae
            .iter()
            .find(|(v, _)| *v == variant)
            .map(|(_, m)| m)
            .ok_or_else(|| Error::invalid("pipeline", format!("no variant {}", variant.name())))
    }

    /// Trains (or reuses) every model, each as its own stage: the CycleVAE variants, the
    /// behavior transformer, the behaviour-cloning policy, the paired training set and
    /// mapping, the labelled set and the Decision Transformer.
    pub fn train(
        cfg: &PipelineConfig,
        data: &Datasets,
        folders: &RunFolders,
        times: &mut StageTimes,
    ) -> Result<TrainedModels> {
        if cfg.fresh {
            for dir in folders.model_folders() {
                let _ = std::fs::remove_dir_all(dir);
            }
        }
        let device = &cfg.device;
        let mut cyclevae = Vec::new();
        for v in variants(&cfg.cyclevae) {
            let model = times.run(Stage::TrainCycleVae(v.id), || {
                let (m, report) = train_variant(
                    &v,
                    &data.human,
                    &data.robot,
                    cfg.budget,
                    cfg.seed,
                    &folders.cyclevae,
                    device,
                )?;
                Ok((m, report.is_none()))
            })?;
            cyclevae.push((v.id, model));
        }
        let behavior = times.run(Stage::TrainBehavior, || {
            train_behavior(
                cfg.behavior,
                &data.human,
                cfg.behavior_budget,
                cfg.seed,
                &folders.behavior,
                device,
            )
        })?;
        let policy = times.run(Stage::TrainImitation, || {
            if let Some(policy) = load_finished_bc(&cfg.bc, &folders.bc, device)? {
                return Ok((policy, true));
            }
            let (policy, _) = train_bc(&data.robot, &cfg.bc, cfg.seed, &folders.bc, device)?;
            Ok((policy, false))
        })?;
        // The paired supervised upper bound: its own paired tasks, the CycleVAE's widths.
        let paired_train = times.run(Stage::PairedData, || {
            paired_training_set(&folders.data, cfg.paired.per_ball, cfg.seed, cfg.fresh)
        })?;
        let paired_config = PairedConfig::like_cyclevae(
            &cfg.cyclevae,
            cfg.paired.budget.steps,
            cfg.paired.budget.batch,
            cfg.paired.budget.lr,
        );
        let paired = times.run(Stage::TrainPaired, || {
            train_paired(
                &paired_train.human,
                &paired_train.robot,
                &paired_config,
                cfg.seed,
                &folders.paired,
                device,
            )
        })?;
        // The Decision Transformer: perturbed experts labelled with returns in the simulator.
        let labelled = times.run(Stage::LabelReturns, || {
            labelled_set(
                &data.robot,
                cfg.decision.copies,
                cfg.seed,
                &folders.decision.join("labelled"),
                cfg.fresh,
            )
        })?;
        let decision = times.run(Stage::TrainDecision, || {
            train_decision(
                &labelled,
                &cfg.decision,
                cfg.seed,
                &folders.decision,
                device,
            )
        })?;
        Ok(TrainedModels {
            cyclevae,
            behavior,
            policy,
            paired_train,
            paired,
            labelled,
            decision,
        })
    }
}
