//! The stages of the main job and their wall times. Times of stages that did their work
//! are kept in `stages.json` in the run folder (keyed by [`Stage::label`]), so a later run
//! that reuses a stage's outputs can still report what the stage originally cost.

use super::cyclevae_stage::VariantId;
use super::resident_memory;
use crate::error::Result;
use crate::fsutil::write_atomic;
use crate::tensor::Device;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One stage of the main job, in run order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Generate (or read) the four datasets.
    Data,
    /// Train one CycleVAE variant.
    TrainCycleVae(VariantId),
    /// Train the human behavior transformer.
    TrainBehavior,
    /// Train the behaviour-cloning policy.
    TrainImitation,
    /// Generate (or read) the paired training set of the supervised upper bound.
    PairedData,
    /// Train the paired supervised mapping.
    TrainPaired,
    /// Label perturbed expert copies with returns in the simulator.
    LabelReturns,
    /// Train the Decision Transformer.
    TrainDecision,
    /// Latent alignment: MMD and t-SNE before and after.
    LatentAlignment,
    /// Every method on the paired evaluation tasks in the simulator.
    Evaluate,
    /// results.csv and the figures.
    Report,
}

impl Stage {
    /// Every stage, in run order.
    pub fn all() -> Vec<Stage> {
        let mut stages = vec![Stage::Data];
        stages.extend(VariantId::ALL.map(Stage::TrainCycleVae));
        stages.extend([
            Stage::TrainBehavior,
            Stage::TrainImitation,
            Stage::PairedData,
            Stage::TrainPaired,
            Stage::LabelReturns,
            Stage::TrainDecision,
            Stage::LatentAlignment,
            Stage::Evaluate,
            Stage::Report,
        ]);
        stages
    }

    /// The name printed on the console, in the report and in `stages.json`.
    pub fn label(self) -> String {
        match self {
            Stage::Data => "data".into(),
            Stage::TrainCycleVae(v) => format!("train CycleVAE {}", v.name()),
            Stage::TrainBehavior => "train behavior transformer".into(),
            Stage::TrainImitation => "train imitation-learning policy (behaviour cloning)".into(),
            Stage::PairedData => "paired training data (supervised upper bound)".into(),
            Stage::TrainPaired => "train paired supervised mapping".into(),
            Stage::LabelReturns => "label returns (perturbed experts in the simulator)".into(),
            Stage::TrainDecision => "train Decision Transformer".into(),
            Stage::LatentAlignment => "latent alignment (MMD, t-SNE)".into(),
            Stage::Evaluate => "evaluate methods in the simulator".into(),
            Stage::Report => "report and figures".into(),
        }
    }

    /// The stage whose [`Stage::label`] is `label` (reading `stages.json`), if any.
    pub fn from_label(label: &str) -> Option<Stage> {
        Stage::all().into_iter().find(|s| s.label() == label)
    }
}

/// One stage's row of the report.
#[derive(Clone, Debug, PartialEq)]
pub struct StageRow {
    /// The stage.
    pub stage: Stage,
    /// Seconds it took in this run.
    pub seconds: f64,
    /// Whether it reused existing outputs.
    pub reused: bool,
    /// Seconds it took when its work was done, if known.
    pub original: Option<f64>,
    /// What `seconds` is made of when it is not one wall time (a sharded stage's).
    pub note: Option<String>,
}

/// Wall time of each stage of a run, for the report.
#[derive(Debug)]
pub struct StageTimes {
    /// The stages of this run, in run order.
    pub rows: Vec<StageRow>,
    /// Seconds of each stage (by label) the last time it did its work.
    computed: BTreeMap<String, f64>,
    file: PathBuf,
}

impl StageTimes {
    /// The times recorded in `out/stages.json` (none when it is missing or unreadable).
    pub fn load(out: &Path) -> StageTimes {
        let file = out.join("stages.json");
        let computed = std::fs::read_to_string(&file)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        StageTimes {
            rows: Vec::new(),
            computed,
            file,
        }
    }

    /// Runs `f` (which returns its value and whether it reused existing outputs) as
    /// `stage`, printing and recording its wall time.
    pub fn run<T>(&mut self, stage: Stage, f: impl FnOnce() -> Result<(T, bool)>) -> Result<T> {
        let name = stage.label();
        let t = Instant::now();
        println!("== {name}");
        let peak_resets = resident_memory::reset_peak();
        let (value, reused) = f()?;
        let secs = t.elapsed().as_secs_f64();
        // The stage's peak, then the host pool's buffers it leaves behind are freed: the
        // next stage works on other shapes and would only add its own (up to 1 GiB each).
        // (A GPU's pool is not released here: the stage runner does not hold the device.)
        let peak = resident_memory::peak_resident_bytes();
        let released = Device::cpu().release_cached_memory()?;
        let mib = |bytes: u64| bytes as f64 / (1u64 << 20) as f64;
        let memory = match peak {
            Some(p) if peak_resets => format!(", peak resident {:.0} MiB", mib(p)),
            Some(p) => format!(", peak resident of the process so far {:.0} MiB", mib(p)),
            None => String::new(),
        };
        println!(
            "   {name}: {secs:.1} s{}{memory}, {:.0} MiB of pooled buffers released",
            if reused {
                " (reused existing outputs)"
            } else {
                ""
            },
            mib(released)
        );
        let original = if reused {
            self.computed.get(&name).copied()
        } else {
            self.computed.insert(name, secs);
            Some(secs)
        };
        self.rows.push(StageRow {
            stage,
            seconds: secs,
            reused,
            original,
            note: None,
        });
        self.save()?;
        Ok(value)
    }

    /// Records `stage` as done by shards elsewhere, one wall time per shard: the stage's
    /// time is their sum (what one process would have spent), its row names the shards and
    /// the longest.
    pub fn record_shards(&mut self, stage: Stage, shard_seconds: &[f64]) -> Result<()> {
        let secs: f64 = shard_seconds.iter().sum();
        let longest = shard_seconds.iter().copied().fold(0.0, f64::max);
        println!(
            "== {}: {secs:.1} s in {} shards (longest {longest:.1} s)",
            stage.label(),
            shard_seconds.len()
        );
        self.computed.insert(stage.label(), secs);
        self.rows.push(StageRow {
            stage,
            seconds: secs,
            reused: false,
            original: Some(secs),
            note: Some(format!(
                "sum of {} shards' wall times, longest {longest:.1}",
                shard_seconds.len()
            )),
        });
        self.save()
    }

    /// Writes the computed times to `stages.json`.
    fn save(&self) -> Result<()> {
        if let Ok(text) = serde_json::to_string_pretty(&self.computed) {
            write_atomic(&self.file, text.as_bytes())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_label_names_one_stage() {
        let all = Stage::all();
        assert_eq!(all.len(), 15);
        for s in &all {
            assert_eq!(Stage::from_label(&s.label()), Some(*s));
        }
        assert_eq!(
            Stage::TrainCycleVae(VariantId::NoCov).label(),
            "train CycleVAE no_cov"
        );
        assert_eq!(Stage::from_label("train CycleVAE"), None);
    }

    #[test]
    fn a_reused_stage_reports_its_recorded_time() {
        let dir = std::env::temp_dir().join(format!("xembody-stages-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut times = StageTimes::load(&dir);
        assert_eq!(times.run(Stage::Data, || Ok((7, false))).unwrap(), 7);
        let recorded = times.rows[0].seconds;
        let mut again = StageTimes::load(&dir);
        again.run(Stage::Data, || Ok(((), true))).unwrap();
        again.run(Stage::Report, || Ok(((), true))).unwrap();
        assert_eq!(again.rows[0].original, Some(recorded));
        assert!(again.rows[0].reused);
        assert_eq!(again.rows[1].original, None);
        // A sharded stage counts the sum of its shards' times, as a later run reads it.
        again
            .record_shards(Stage::Evaluate, &[1.5, 4.0, 2.5])
            .unwrap();
        let row = &again.rows[2];
        assert_eq!(
            (row.seconds, row.reused, row.original),
            (8.0, false, Some(8.0))
        );
        assert!(row.note.as_deref().unwrap().contains("3 shards"));
        let mut later = StageTimes::load(&dir);
        later.run(Stage::Evaluate, || Ok(((), true))).unwrap();
        assert_eq!(later.rows[0].original, Some(8.0));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
