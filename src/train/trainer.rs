//! The training loop shared by every model: schedule, clipping, NaN guard, curves,
//! progress, atomic checkpoints and exact resume.
//!
//! Exact resume relies on the task drawing each step's batch and noise from
//! `(seed, step)` alone (never from state carried between steps), so a run resumed
//! from a checkpoint at step s repeats what an uninterrupted run did after step s.

use super::clip::clip_grad_norm;
use super::curves::CurveLog;
use super::schedule::LrSchedule;
use crate::checkpoint::Checkpoint;
use crate::error::{Error, Result};
use crate::fsutil::remove_stale_temps;
use crate::nn::{Optimizer, Param};
use crate::tensor::{Device, Tensor};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Named loss terms of one batch; `total` is what is differentiated.
pub struct LossTerms {
    /// The scalar to minimise.
    pub total: Tensor,
    /// Scalars reported alongside, in the order of [`TrainTask::term_names`].
    pub terms: Vec<Tensor>,
}

/// A model plus its data, as the trainer sees it.
pub trait TrainTask {
    /// The trainable parameters.
    fn params(&self) -> Vec<Param>;
    /// Names of the reported terms (not including the total).
    fn term_names(&self) -> Vec<String>;
    /// Loss of training step `step` (the batch must be a function of the seed and `step`).
    fn train_loss(&mut self, step: usize) -> Result<LossTerms>;
    /// Validation values of the terms (total first, then the terms).
    fn validate(&mut self) -> Result<Vec<f32>>;
    /// Adds what is needed to rebuild the model (config, normalisation) to a checkpoint.
    fn save_extra(&self, ck: &mut Checkpoint) -> Result<()>;
    /// The device the model lives on.
    fn device(&self) -> &Device;
}

/// The metadata keys in which a checkpoint differs from what `task` would save now (its
/// config, loss weights, normalisation statistics, data sizes and fingerprints): empty
/// when the checkpoint belongs to this run.
fn differing_keys(ck: &Checkpoint, task: &dyn TrainTask) -> Result<Vec<String>> {
    let mut now = Checkpoint::new();
    task.save_extra(&mut now)?;
    Ok(now
        .meta_keys()
        .filter(|k| now.meta(k) != ck.meta(k))
        .map(str::to_string)
        .collect())
}

/// Metadata key recording that a run started from another run's weights.
pub const FINE_TUNED_FROM: &str = "train.fine_tuned_from";

/// What to do with a checkpoint already in the run folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resume {
    /// Ignore it and train from scratch (it is overwritten at the first validation).
    Never,
    /// Continue it exactly when it belongs to this run (same config, loss weights, data
    /// and not beyond the steps asked for); refuse it with a message naming what
    /// differs otherwise.
    Exact,
    /// As [`Resume::Exact`] for a checkpoint of this run; one of another run (other
    /// config or data, same shapes) gives its weights as the start of a new run of
    /// `steps` steps with a fresh optimiser, recorded under [`FINE_TUNED_FROM`].
    OrFineTune,
}

impl Resume {
    /// The mode a command's `--fresh` and `--fine-tune` flags ask for.
    pub fn from_flags(fresh: bool, fine_tune: bool) -> Resume {
        match (fresh, fine_tune) {
            (true, _) => Resume::Never,
            (false, true) => Resume::OrFineTune,
            (false, false) => Resume::Exact,
        }
    }
}

/// How long and how to train.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    /// Total optimiser steps.
    pub steps: usize,
    /// Learning rate per step.
    pub schedule: LrSchedule,
    /// Clip the global gradient norm to this value.
    pub clip_norm: Option<f32>,
    /// Steps between rows of the training curve.
    pub log_every: usize,
    /// Steps between validations (and checkpoints).
    pub val_every: usize,
    /// Folder for `checkpoint.safetensors`, `train.csv`, `val.csv` and the PNG curves.
    pub out_dir: PathBuf,
    /// What to do with a checkpoint already in `out_dir`.
    pub resume: Resume,
    /// Show a progress bar.
    pub progress: bool,
}

impl TrainConfig {
    /// The usual run: linear warm-up over 5 % of the steps, cosine decay to 5 % of `peak`,
    /// the global gradient norm clipped to `clip_norm`, a curve row every 5 steps, ten
    /// validations (each writing a checkpoint), resuming from `out_dir`, a progress bar.
    pub fn warmup_cosine(steps: usize, peak: f32, clip_norm: f32, out_dir: PathBuf) -> TrainConfig {
        TrainConfig {
            steps,
            schedule: LrSchedule::WarmupCosine {
                peak,
                warmup: (steps / 20).max(1),
                total: steps,
                floor: 0.05,
            },
            clip_norm: Some(clip_norm),
            log_every: 5,
            val_every: (steps / 10).max(1),
            out_dir,
            resume: Resume::Exact,
            progress: true,
        }
    }
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct TrainReport {
    /// Step the run started from (non-zero after a resume).
    pub start_step: usize,
    /// Steps completed in total.
    pub steps: usize,
    /// Last validation values (total first).
    pub final_validation: Vec<f32>,
    /// Validation term names (total first).
    pub names: Vec<String>,
    /// Wall time of this run, seconds.
    pub seconds: f64,
    /// Where the final checkpoint is.
    pub checkpoint: PathBuf,
}

/// The checkpoint file inside a run folder.
pub fn checkpoint_path(out_dir: &Path) -> PathBuf {
    out_dir.join("checkpoint.safetensors")
}

/// Loads the checkpoint at `ck_path` into `params` (and `opt`, for an exact resume) as
/// `cfg.resume` allows; returns the step to continue from and the fine-tune record to
/// keep in later checkpoints.
fn resume_from(
    ck_path: &Path,
    task: &dyn TrainTask,
    opt: &mut dyn Optimizer,
    params: &[Param],
    cfg: &TrainConfig,
) -> Result<(usize, Option<String>)> {
    let device = task.device().clone();
    let ck = Checkpoint::load(ck_path)?;
    let differing = differing_keys(&ck, task)?;
    let step: usize = ck
        .meta("train.step")
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| Error::format(ck_path, "checkpoint has no train.step"))?;
    if !differing.is_empty() && cfg.resume != Resume::OrFineTune {
        return Err(Error::format(
            ck_path,
            format!(
                "resuming would mix two runs: {} differ from this run's (another config, loss weight or training data); start fresh, write to another folder, or fine-tune from these weights deliberately",
                differing.join(", ")
            ),
        ));
    }
    ck.load_params(params, &device)
        .map_err(|e| Error::format(ck_path, e.to_string()))?;
    if !differing.is_empty() {
        let from = serde_json::json!({ "step": step, "differing": differing });
        return Ok((0, Some(from.to_string())));
    }
    if step > cfg.steps {
        return Err(Error::format(
            ck_path,
            format!(
                "the checkpoint is at step {step}, beyond the {} steps asked for; resuming would write a lower step over later weights (ask for at least {step} steps, or start fresh)",
                cfg.steps
            ),
        ));
    }
    opt.load_state(&ck, "optim.", params, &device)?;
    Ok((step, ck.meta(FINE_TUNED_FROM).map(str::to_string)))
}

/// Seconds between two progress lines of a run whose output is not a terminal.
const LOG_LINE_SECONDS: f64 = 10.0;

/// `   step 400 of 1000: loss 0.1234 (validation 0.1301), 12 s, about 18 s left`: steps
/// `(first of this run, done, all)`, losses `(training, validation)`, seconds so far.
fn progress_line(
    (first, done, all): (usize, usize, usize),
    (train, val): (f32, f32),
    seconds: f64,
) -> String {
    let left = seconds / (done - first).max(1) as f64 * (all - done) as f64;
    format!("   step {done} of {all}: loss {train:.4} (validation {val:.4}), {seconds:.0} s, about {left:.0} s left")
}

/// Trains `task` with `opt` as `cfg` says.
pub fn train(
    task: &mut dyn TrainTask,
    opt: &mut dyn Optimizer,
    cfg: &TrainConfig,
) -> Result<TrainReport> {
    if cfg.log_every == 0 || cfg.val_every == 0 {
        return Err(Error::invalid(
            "TrainConfig",
            "log_every and val_every must be > 0",
        ));
    }
    std::fs::create_dir_all(&cfg.out_dir).map_err(|e| Error::io(&cfg.out_dir, e))?;
    let ck_path = checkpoint_path(&cfg.out_dir);
    let params = task.params();
    let (train_csv, val_csv) = (cfg.out_dir.join("train.csv"), cfg.out_dir.join("val.csv"));
    // A run killed while writing leaves its temporary files; they are never renamed.
    for file in [&ck_path, &train_csv, &val_csv] {
        remove_stale_temps(file)?;
    }
    let (start_step, fine_tuned_from) = if cfg.resume != Resume::Never && ck_path.exists() {
        resume_from(&ck_path, task, opt, &params, cfg)?
    } else {
        (0, None)
    };
    let mut names = vec!["total".to_string()];
    names.extend(task.term_names());
    let mut train_cols: Vec<&str> = names.iter().map(String::as_str).collect();
    train_cols.extend(["lr", "grad_norm"]);
    // Train rows are logged under the index of the step they took (0-based), validation
    // rows under the count of steps done: a checkpoint at step s covers train rows below s
    // and validation rows up to s. Later rows belong to an interrupted run that is redone.
    let mut train_log = CurveLog::open(&train_csv, &train_cols, start_step)?;
    let val_cols: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut val_log = CurveLog::open(&val_csv, &val_cols, start_step + 1)?;

    let save = |task: &dyn TrainTask, opt: &dyn Optimizer, step: usize| -> Result<()> {
        let mut ck = Checkpoint::new();
        ck.put_params(&params)?;
        opt.save_state(&mut ck, "optim.")?;
        task.save_extra(&mut ck)?;
        ck.set_meta("train.step", step.to_string());
        if let Some(from) = &fine_tuned_from {
            ck.set_meta(FINE_TUNED_FROM, from.clone());
        }
        ck.save(&ck_path)
    };

    let bar = if cfg.progress {
        indicatif::ProgressBar::new(cfg.steps as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps ({eta} left) {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(start_step as u64);
    let started = Instant::now();
    // The bar draws only on a terminal; into a log file, a line at a validation when
    // LOG_LINE_SECONDS have passed since the last one, so a long run still shows progress.
    let log_lines = cfg.progress && !std::io::stderr().is_terminal();
    let mut last_line = started;
    let mut last_val = Vec::new();
    for step in start_step..cfg.steps {
        let lr = cfg.schedule.at(step);
        let LossTerms { total, terms } = task.train_loss(step)?;
        // One read-back for all reported scalars.
        let mut scalars: Vec<Tensor> = vec![total.reshape(&[1])?];
        for t in &terms {
            scalars.push(t.reshape(&[1])?);
        }
        let refs: Vec<&Tensor> = scalars.iter().collect();
        let values = Tensor::cat(&refs, 0)?.to_vec()?;
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite(format!(
                "step {step}: loss term {} = {}; stopped, last good checkpoint: {}",
                names[i],
                values[i],
                if ck_path.exists() {
                    ck_path.display().to_string()
                } else {
                    "none yet".into()
                }
            )));
        }
        let mut grads = total.backward()?;
        let grad_norm = match cfg.clip_norm {
            Some(max) => clip_grad_norm(&params, &mut grads, max)?,
            None => super::clip::global_grad_norm(&params, &grads)?,
        };
        if !grad_norm.is_finite() {
            return Err(Error::NonFinite(format!(
                "step {step}: gradient norm {grad_norm}; stopped before the update"
            )));
        }
        opt.step(&params, &grads, lr)?;
        if step % cfg.log_every == 0 || step + 1 == cfg.steps {
            let mut row: Vec<f64> = values.iter().map(|&v| v as f64).collect();
            row.extend([lr as f64, grad_norm as f64]);
            train_log.push(step, &row)?;
            bar.set_message(format!("loss {:.4}", values[0]));
        }
        bar.inc(1);
        let done = step + 1;
        if done % cfg.val_every == 0 || done == cfg.steps {
            last_val = task.validate()?;
            let row: Vec<f64> = last_val.iter().map(|&v| v as f64).collect();
            val_log.push(done, &row)?;
            train_log.flush()?;
            val_log.flush()?;
            save(task, opt, done)?;
            if log_lines && last_line.elapsed().as_secs_f64() >= LOG_LINE_SECONDS {
                last_line = Instant::now();
                let steps = (start_step, done, cfg.steps);
                let losses = (values[0], last_val.first().copied().unwrap_or(f32::NAN));
                println!(
                    "{}",
                    progress_line(steps, losses, started.elapsed().as_secs_f64())
                );
            }
        }
    }
    bar.finish_and_clear();
    if last_val.is_empty() {
        last_val = task.validate()?;
        save(task, opt, cfg.steps)?;
    }
    if train_log.rows().len() > 1 {
        train_log.plot(&cfg.out_dir.join("train.png"), "training loss", &[])?;
    }
    if val_log.rows().len() > 1 {
        val_log.plot(&cfg.out_dir.join("val.png"), "validation loss", &[])?;
    }
    Ok(TrainReport {
        start_step,
        steps: cfg.steps,
        final_validation: last_val,
        names,
        seconds: started.elapsed().as_secs_f64(),
        checkpoint: ck_path,
    })
}

#[cfg(test)]
mod tests {
    use super::progress_line;

    #[test]
    fn the_progress_line_estimates_what_is_left_from_this_runs_own_steps() {
        assert_eq!(
            progress_line((0, 400, 1000), (0.12341, 0.13009), 12.0),
            "   step 400 of 1000: loss 0.1234 (validation 0.1301), 12 s, about 18 s left"
        );
        // Resumed at step 200: 200 steps in 10 s, so 600 more take about 30 s.
        assert!(
            progress_line((200, 400, 1000), (1.0, 1.0), 10.0).ends_with("10 s, about 30 s left")
        );
    }
}
