//! The data the Decision Transformer and the paired supervised mapping need beyond the
//! experiment's datasets: the return-labelled robot set and the paired training set.
//! Both are written into the run folder and reused by a later run.

use super::cyclevae_stage::TrainingBudget;
use super::datasets::PairedSet;
use crate::data::dataset::Dataset;
use crate::error::{Error, Result};
use crate::eval::baselines::LabelledSet;
use crate::sim::EpisodeOptions;
use std::path::Path;
use std::time::Instant;

/// The paired supervised upper bound's data size and training budget (its widths are the
/// CycleVAE's; the main job gives it the CycleVAE's budget too).
#[derive(Clone, Copy, Debug)]
pub struct PairedBaseline {
    /// Paired training tasks per ball (generated with seeds of their own).
    pub per_ball: usize,
    /// Optimisation budget.
    pub budget: TrainingBudget,
}

/// Seed offset of the return labelling's perturbations (distinct from every dataset's).
pub const LABEL_SEED_OFFSET: u64 = 6;

/// Reads the paired training set from `data_dir`, or generates and writes it; returns it
/// and whether it was read.
pub fn paired_training_set(
    data_dir: &Path,
    per_ball: usize,
    seed: u64,
    fresh: bool,
) -> Result<(PairedSet, bool)> {
    if per_ball == 0 {
        return Err(Error::invalid(
            "paired training set",
            "needs at least one task per ball",
        ));
    }
    if !fresh && PairedSet::training_exists(data_dir) {
        return Ok((PairedSet::read_training(data_dir)?, true));
    }
    let t = Instant::now();
    let set = PairedSet::training(per_ball, seed)?;
    std::fs::create_dir_all(data_dir).map_err(|e| Error::io(data_dir, e))?;
    set.write_training(data_dir)?;
    println!(
        "paired training set: {} tasks in {:.1} s",
        set.robot.len(),
        t.elapsed().as_secs_f64()
    );
    Ok((set, false))
}

/// Reads the return-labelled set from `dir`, or labels `copies` perturbed copies of each
/// expert trajectory of `robot` in the simulator and writes it; returns it and whether it
/// was read.
pub fn labelled_set(
    robot: &Dataset,
    copies: usize,
    seed: u64,
    dir: &Path,
    fresh: bool,
) -> Result<(LabelledSet, bool)> {
    let seed = seed.wrapping_add(LABEL_SEED_OFFSET);
    if !fresh && LabelledSet::exists(dir) {
        let set = LabelledSet::read(dir)?;
        if set.copies != copies
            || set.seed != seed
            || set.data.len() + set.refused != robot.len() * copies
        {
            return Err(Error::invalid(
                format!("labelled set in {}", dir.display()),
                format!(
                    "was made with {} copies of {} experts (seed {}), this run asks for {copies} copies of {} (seed {seed}); rerun with --fresh or another --out",
                    set.copies,
                    (set.data.len() + set.refused) / set.copies.max(1),
                    set.seed,
                    robot.len()
                ),
            ));
        }
        println!("   {}", set.summary());
        return Ok((set, true));
    }
    let set = LabelledSet::generate(robot, copies, seed, &EpisodeOptions::default())?;
    set.write(dir)?;
    println!("   {}", set.summary());
    Ok((set, false))
}
