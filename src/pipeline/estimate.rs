//! What another scale of the main job would cost on this machine, extrapolated from the
//! stage times of a run that was done (`stages.json` in its folder).
//!
//! Each stage's time is scaled by the ratio of the work it does at the two scales, counted
//! in the unit its cost grows with: simulated expert trajectories for data, matmul
//! multiply-adds per step times steps for training, simulated trials for the evaluation.
//! The estimate ignores fixed costs and cache effects, so it is a guide (tens of percent),
//! not a measurement.

use super::run::PipelineConfig;
use crate::data::{HUMAN_DIM, ROBOT_DIM};
use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use crate::model::{BehaviorConfig, CycleVaeConfig};
use std::collections::BTreeMap;
use std::path::Path;

/// Per-stage and total estimated seconds of the target scale.
#[derive(Clone, Debug)]
pub struct ScaleEstimate {
    /// Label of the target scale.
    pub target: String,
    /// Label of the measured scale.
    pub measured: String,
    /// (stage, measured seconds, work ratio, estimated seconds).
    pub stages: Vec<(String, f64, f64, f64)>,
}

impl ScaleEstimate {
    /// Sum of the estimated stage times, s.
    pub fn total_seconds(&self) -> f64 {
        self.stages.iter().map(|s| s.3).sum()
    }

    /// One line for the console.
    pub fn summary(&self) -> String {
        format!(
            "estimated time of the {} scale on this machine: {:.0} min (extrapolated from this {} run's stage times)",
            self.target,
            self.total_seconds() / 60.0,
            self.measured
        )
    }

    /// The estimate as a markdown section.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "\n## Estimated time of the {} scale\n\nEach stage of this {} run scaled by the ratio of the work it would do (simulated trajectories, training multiply-adds, trials); a guide, not a measurement.\n\n| stage | measured (s) | work ratio | estimated (s) |\n|---|---|---|---|\n",
            self.target, self.measured
        );
        for (name, secs, ratio, est) in &self.stages {
            s += &format!("| {name} | {secs:.1} | {ratio:.1}x | {est:.0} |\n");
        }
        s + &format!(
            "| total | | | {:.0} ({:.0} min) |\n",
            self.total_seconds(),
            self.total_seconds() / 60.0
        )
    }

    /// Appends [`ScaleEstimate::markdown`] to `report.md` in `run_dir` (rewritten
    /// atomically).
    pub fn append_to_report(&self, run_dir: &Path) -> Result<()> {
        let path = run_dir.join("report.md");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        write_atomic(&path, (text + &self.markdown()).as_bytes())
    }
}

/// Multiply-adds of one CycleVAE training step per trajectory of the batch: both
/// encoders run twice (the input and the cycle's re-encoding), both decoders three times,
/// and the backward costs twice the forward. Counts the flat MLPs (the pipeline's).
fn cyclevae_step_macs(cfg: &CycleVaeConfig) -> f64 {
    let mlp =
        |widths: &[usize]| -> f64 { widths.windows(2).map(|w| (w[0] * w[1]) as f64).sum::<f64>() };
    let vae = |channels: usize| -> (f64, f64) {
        let input = cfg.steps * channels;
        let mut enc = vec![input];
        enc.extend(&cfg.hidden);
        enc.push(2 * cfg.latent);
        let mut dec = vec![cfg.latent];
        dec.extend(cfg.hidden.iter().rev());
        dec.push(input);
        (mlp(&enc), mlp(&dec))
    };
    let (eh, dh) = vae(HUMAN_DIM);
    let (er, dr) = vae(ROBOT_DIM);
    3.0 * (2.0 * (eh + er) + 3.0 * (dh + dr))
}

/// Multiply-adds per token of a transformer step (projections and MLP of every layer).
fn transformer_token_macs(d_model: usize, layers: usize, mlp_width: usize) -> f64 {
    3.0 * layers as f64 * (4.0 * (d_model * d_model) as f64 + 2.0 * (d_model * mlp_width) as f64)
}

fn behavior_macs(cfg: &BehaviorConfig, batch: usize, steps: usize) -> f64 {
    transformer_token_macs(cfg.d_model, cfg.layers, cfg.mlp_width)
        * (batch * cfg.context * steps) as f64
}

fn ratio(target: f64, measured: f64) -> f64 {
    if measured > 0.0 {
        target / measured
    } else {
        1.0
    }
}

/// The work ratio (target / measured) of the stage called `name`.
fn stage_ratio(name: &str, m: &PipelineConfig, t: &PipelineConfig) -> f64 {
    // Expert trajectories simulated: the robot set and both paired sets of each ball.
    let experts = |c: &PipelineConfig| (c.sizes.robot + 2 * c.sizes.paired_per_ball) as f64;
    let cyclevae = |c: &PipelineConfig| {
        cyclevae_step_macs(&c.cyclevae) * (c.budget.batch * c.budget.steps) as f64
    };
    let policy = |p: &crate::eval::baselines::bc::PolicyConfig| {
        transformer_token_macs(p.d_model, p.layers, p.mlp_width) * (p.batch * p.steps) as f64
    };
    if name == "data" {
        ratio(experts(t), experts(m))
    } else if name.starts_with("train CycleVAE") {
        ratio(cyclevae(t), cyclevae(m))
    } else if name == "train behavior transformer" {
        ratio(
            behavior_macs(
                &t.behavior,
                t.behavior_budget.batch,
                t.behavior_budget.steps,
            ),
            behavior_macs(
                &m.behavior,
                m.behavior_budget.batch,
                m.behavior_budget.steps,
            ),
        )
    } else if name.starts_with("train imitation-learning") {
        ratio(policy(&t.bc), policy(&m.bc))
    } else if name.starts_with("train Decision Transformer") {
        ratio(policy(&t.decision.policy), policy(&m.decision.policy))
    } else if name.starts_with("label returns") {
        ratio(
            (t.decision.copies * t.sizes.robot) as f64,
            (m.decision.copies * m.sizes.robot) as f64,
        )
    } else if name.starts_with("paired training data") {
        ratio(t.paired.per_ball as f64, m.paired.per_ball as f64)
    } else if name.starts_with("train paired") {
        let work = |c: &PipelineConfig| {
            cyclevae_step_macs(&c.cyclevae) * (c.paired.budget.batch * c.paired.budget.steps) as f64
        };
        ratio(work(t), work(m))
    } else if name.starts_with("evaluate") {
        ratio(
            t.sizes.paired_per_ball as f64,
            m.sizes.paired_per_ball as f64,
        )
    } else {
        1.0
    }
}

/// The estimated time of `target` from the stage times recorded in `measured.out`.
pub fn paper_scale_estimate(
    measured: &PipelineConfig,
    target: &PipelineConfig,
) -> Result<ScaleEstimate> {
    let path = measured.out.join("stages.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let times: BTreeMap<String, f64> = serde_json::from_str(&text)
        .map_err(|e| Error::format(&path, format!("stage times: {e}")))?;
    let stages = times
        .into_iter()
        .map(|(name, secs)| {
            let r = stage_ratio(&name, measured, target);
            (name, secs, r, secs * r)
        })
        .collect();
    Ok(ScaleEstimate {
        target: target.scale.clone(),
        measured: measured.scale.clone(),
        stages,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclevae_macs_count_the_flat_mlps() {
        // T = 2, one hidden layer of 3, latent 1: human enc 62*3 + 3*2, dec 1*3 + 3*62;
        // robot enc 24*3 + 3*2, dec 1*3 + 3*24.
        let cfg = CycleVaeConfig {
            steps: 2,
            hidden: vec![3],
            latent: 1,
            ..CycleVaeConfig::default()
        };
        let enc = (62.0 * 3.0 + 6.0) + (24.0 * 3.0 + 6.0);
        let dec = (3.0 + 186.0) + (3.0 + 72.0);
        assert_eq!(cyclevae_step_macs(&cfg), 3.0 * (2.0 * enc + 3.0 * dec));
    }
}
