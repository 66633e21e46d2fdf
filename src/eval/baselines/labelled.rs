//! Return-labelled robot trajectories: perturbed copies of the expert dataset executed in
//! the simulator, each with the return of its outcome (the Decision Transformer's
//! training set).
//!
//! Copy c of expert item i draws its [`Perturbation`] from `Rng::for_item(seed, i *
//! copies + c)`; episodes run in parallel (rayon) and results are kept in item order, so
//! the set does not depend on the number of threads. The stored trajectory is the
//! commanded (perturbed) one with the ball channels the simulation observed, as in the
//! expert dataset. A perturbed trajectory the simulator refuses (none is expected: the
//! first frame is the expert's) is left out and counted.

use super::perturb::Perturbation;
use super::returns::{episode_return, MAX_RETURN};
use crate::data::dataset::{Dataset, ItemInfo};
use crate::data::mcap::{read_dataset, write_dataset};
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use crate::rng::Rng;
use crate::sim::{Ball, Episode, EpisodeOptions, Panda};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Robot trajectories with the return each earned in the simulator.
#[derive(Clone, Debug)]
pub struct LabelledSet {
    /// The executed trajectories (ball channels as observed) with their metadata
    /// (`success`, `ball`, `index` = position among the attempts).
    pub data: Dataset,
    /// Return of each trajectory (see [`super::returns`]), in `data` order.
    pub returns: Vec<f64>,
    /// Attempts the simulator refused (left out).
    pub refused: usize,
    /// Perturbed copies made of each expert trajectory.
    pub copies: usize,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Wall time of the labelling, s (0 when read from files).
    pub seconds: f64,
}

impl LabelledSet {
    /// Runs `copies` perturbed copies of every item of `experts` (robot trajectories whose
    /// metadata names the ball) and labels each with its return. Shows a progress bar.
    pub fn generate(
        experts: &Dataset,
        copies: usize,
        seed: u64,
        options: &EpisodeOptions,
    ) -> Result<LabelledSet> {
        if copies == 0 {
            return Err(Error::invalid(
                "LabelledSet::generate",
                "copies must be > 0",
            ));
        }
        let balls: Vec<Ball> = experts
            .info()
            .iter()
            .enumerate()
            .map(|(i, info)| {
                info.ball.ok_or_else(|| {
                    Error::invalid(
                        "LabelledSet::generate",
                        format!("expert item {i} does not say which ball it tosses"),
                    )
                })
            })
            .collect::<Result<_>>()?;
        let panda = Panda::shipped()?;
        let total = experts.len() * copies;
        let bar = indicatif::ProgressBar::new(total as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "label returns {bar:40} {pos}/{len} episodes [{elapsed_precise}, eta {eta}]",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let start = Instant::now();
        type Labelled = Option<(Trajectory, f64, bool)>;
        let results: Vec<Result<Labelled>> = (0..total)
            .into_par_iter()
            .map(|k| {
                let item = k / copies;
                let mut rng = Rng::for_item(seed, k as u64);
                let perturbed =
                    Perturbation::sample(&mut rng).apply(&experts.trajectories()[item])?;
                let outcome = Episode::run_with(panda, &perturbed, balls[item], options);
                bar.inc(1);
                Ok(outcome.ok().map(|o| {
                    (
                        o.with_observed_ball(&perturbed),
                        episode_return(&o, options),
                        o.success,
                    )
                }))
            })
            .collect();
        bar.finish_and_clear();
        let (mut trajectories, mut info, mut returns, mut refused) =
            (Vec::new(), Vec::new(), Vec::new(), 0);
        for (k, r) in results.into_iter().enumerate() {
            match r? {
                Some((t, ret, success)) => {
                    trajectories.push(t);
                    returns.push(ret);
                    info.push(ItemInfo {
                        index: k as u64,
                        seed: Some(seed),
                        task: experts.info()[k / copies].task,
                        success,
                        ball: Some(balls[k / copies]),
                    });
                }
                None => refused += 1,
            }
        }
        if trajectories.is_empty() {
            return Err(Error::Sim(format!(
                "the simulator refused all {total} perturbed expert trajectories"
            )));
        }
        Ok(LabelledSet {
            data: Dataset::new(trajectories, info)?,
            returns,
            refused,
            copies,
            seed,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// Fraction of successful trajectories.
    pub fn success_fraction(&self) -> f64 {
        let k = self.data.info().iter().filter(|i| i.success).count();
        k as f64 / self.data.len().max(1) as f64
    }

    /// Smallest, mean and largest return.
    pub fn return_range(&self) -> (f64, f64, f64) {
        let n = self.returns.len().max(1) as f64;
        let (lo, hi, sum) = self.returns.iter().fold(
            (f64::INFINITY, f64::NEG_INFINITY, 0.0),
            |(lo, hi, s), &r| (lo.min(r), hi.max(r), s + r),
        );
        (lo, sum / n, hi)
    }

    /// One-line summary with units.
    pub fn summary(&self) -> String {
        let (lo, mean, hi) = self.return_range();
        format!(
            "{} labelled episodes ({} refused), {:.1} % successful, return min {lo:.3} / mean {mean:.3} / max {hi:.3} (of {MAX_RETURN}), {:.1} s",
            self.data.len(),
            self.refused,
            100.0 * self.success_fraction(),
            self.seconds
        )
    }

    /// The two files of a labelled set in `dir`: the trajectories (MCAP) and the returns
    /// (JSON).
    pub fn paths(dir: &Path) -> [PathBuf; 2] {
        [dir.join("labelled.mcap"), dir.join("returns.json")]
    }

    /// Whether both files exist in `dir`.
    pub fn exists(dir: &Path) -> bool {
        Self::paths(dir).iter().all(|p| p.exists())
    }

    /// Writes the set into `dir` (each file atomically).
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let [traj, ret] = Self::paths(dir);
        write_dataset(&traj, &self.data)?;
        let json = serde_json::json!({
            "returns": self.returns,
            "refused": self.refused,
            "copies": self.copies,
            "seed": self.seed,
            "seconds": self.seconds,
        });
        write_atomic(&ret, json.to_string().as_bytes())
    }

    /// Reads a set written by [`LabelledSet::write`].
    pub fn read(dir: &Path) -> Result<LabelledSet> {
        let [traj, ret] = Self::paths(dir);
        let data = read_dataset(&traj)?;
        let text = std::fs::read_to_string(&ret).map_err(|e| Error::io(&ret, e))?;
        #[derive(serde::Deserialize)]
        struct Stored {
            returns: Vec<f64>,
            refused: usize,
            copies: usize,
            seed: u64,
            seconds: f64,
        }
        let stored: Stored =
            serde_json::from_str(&text).map_err(|e| Error::format(&ret, e.to_string()))?;
        if stored.returns.len() != data.len() || !stored.returns.iter().all(|r| r.is_finite()) {
            return Err(Error::format(
                &ret,
                format!(
                    "{} returns for {} trajectories (or a non-finite return)",
                    stored.returns.len(),
                    data.len()
                ),
            ));
        }
        Ok(LabelledSet {
            data,
            returns: stored.returns,
            refused: stored.refused,
            copies: stored.copies,
            seed: stored.seed,
            seconds: stored.seconds,
        })
    }
}
