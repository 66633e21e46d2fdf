//! A dataset: trajectories of one embodiment with per-item metadata and normalisation.

use super::channels::{Embodiment, STEPS};
use super::normalize::NormStats;
use super::trajectory::Trajectory;
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::task::Ball;
use crate::task::TaskParams;

/// What is known about one trajectory of a dataset besides its values.
#[derive(Clone, Debug, PartialEq)]
pub struct ItemInfo {
    /// Position of the item in the run that made it (stable across splits and files).
    pub index: u64,
    /// Seed of the generating run, if generated (the item's stream is `Rng::for_item(seed, index)`).
    pub seed: Option<u64>,
    /// The task performed, if known (recorded data may not have it).
    pub task: Option<TaskParams>,
    /// Whether the toss-and-catch succeeded.
    pub success: bool,
    /// The ball tossed, if known.
    pub ball: Option<Ball>,
}

impl ItemInfo {
    /// Metadata of a generated item that performed `task`.
    pub fn generated(index: u64, seed: u64, task: TaskParams, success: bool) -> Self {
        Self {
            index,
            seed: Some(seed),
            task: Some(task),
            success,
            ball: Some(task.ball),
        }
    }
}

/// Trajectories of one embodiment, all [`STEPS`] frames at the same time step, with
/// per-item metadata and the per-channel normalisation statistics of all their frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    embodiment: Embodiment,
    dt: f64,
    trajectories: Vec<Trajectory>,
    info: Vec<ItemInfo>,
    stats: NormStats,
}

impl Dataset {
    /// Builds a dataset, checking that every trajectory has the same embodiment, [`STEPS`]
    /// frames and the same `dt`, and that there is one metadata entry per trajectory.
    pub fn new(trajectories: Vec<Trajectory>, info: Vec<ItemInfo>) -> Result<Self> {
        let first = trajectories.first().ok_or_else(|| {
            Error::invalid("Dataset::new", "a dataset needs at least one trajectory")
        })?;
        let (embodiment, dt) = (first.embodiment, first.dt);
        if info.len() != trajectories.len() {
            return Err(Error::invalid(
                "Dataset::new",
                format!(
                    "{} trajectories but {} metadata entries",
                    trajectories.len(),
                    info.len()
                ),
            ));
        }
        for (i, t) in trajectories.iter().enumerate() {
            if t.embodiment != embodiment {
                return Err(Error::invalid(
                    "Dataset::new",
                    format!(
                        "mixed embodiments: trajectory 0 is {}, trajectory {i} is {}",
                        embodiment.name(),
                        t.embodiment.name()
                    ),
                ));
            }
            if t.steps() != STEPS {
                return Err(Error::invalid(
                    "Dataset::new",
                    format!(
                        "trajectory {i} has {} steps, datasets hold {STEPS}-step trajectories",
                        t.steps()
                    ),
                ));
            }
            if t.dt != dt {
                return Err(Error::invalid(
                    "Dataset::new",
                    format!(
                        "mixed time steps: trajectory 0 has dt = {dt} s, trajectory {i} has {} s",
                        t.dt
                    ),
                ));
            }
        }
        let stats = NormStats::from_trajectories(embodiment, &trajectories)?;
        Ok(Self {
            embodiment,
            dt,
            trajectories,
            info,
            stats,
        })
    }

    /// Which body the trajectories describe.
    pub fn embodiment(&self) -> Embodiment {
        self.embodiment
    }

    /// Seconds between frames.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Frames per trajectory ([`STEPS`]).
    pub fn steps(&self) -> usize {
        STEPS
    }

    /// Number of trajectories.
    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    /// Whether there are no trajectories (never true for a constructed dataset).
    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    /// All trajectories, in item order.
    pub fn trajectories(&self) -> &[Trajectory] {
        &self.trajectories
    }

    /// Metadata of all items, parallel to [`trajectories`](Self::trajectories).
    pub fn info(&self) -> &[ItemInfo] {
        &self.info
    }

    /// Per-channel statistics over all frames of this dataset.
    pub fn stats(&self) -> &NormStats {
        &self.stats
    }

    /// A 64-bit fingerprint of the trajectories (embodiment, count, time step and every
    /// value's bits, in order): equal datasets give equal fingerprints, and a resume
    /// compares it to refuse training on other data. FNV-1a over 32-bit words; it
    /// detects changes, it is not a cryptographic hash.
    pub fn fingerprint(&self) -> u64 {
        const PRIME: u64 = 0x0000_0100_0000_01b3;
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut mix = |w: u64| h = (h ^ w).wrapping_mul(PRIME);
        mix(self.embodiment.dim() as u64);
        mix(self.trajectories.len() as u64);
        mix(self.dt.to_bits());
        for t in &self.trajectories {
            for v in &t.values {
                mix(u64::from(v.to_bits()));
            }
        }
        h
    }

    /// Values per item in a flat batch: `steps * channels`.
    pub fn item_width(&self) -> usize {
        STEPS * self.embodiment.dim()
    }

    /// The items at `indices`, as a new dataset (statistics recomputed over them).
    pub fn subset(&self, indices: &[usize]) -> Result<Dataset> {
        self.check_indices(indices, "Dataset::subset")?;
        Dataset::new(
            indices
                .iter()
                .map(|&i| self.trajectories[i].clone())
                .collect(),
            indices.iter().map(|&i| self.info[i].clone()).collect(),
        )
    }

    /// Deterministic train/validation split: item positions `(train, validation)`, each sorted.
    ///
    /// A seeded Fisher-Yates shuffle picks `round(n * validation_fraction)` validation
    /// items; the same seed and length always give the same split. With a fraction in
    /// (0, 1) and at least two items, both parts are non-empty.
    pub fn split_indices(
        &self,
        validation_fraction: f64,
        seed: u64,
    ) -> Result<(Vec<usize>, Vec<usize>)> {
        if !(0.0..1.0).contains(&validation_fraction) {
            return Err(Error::invalid(
                "Dataset::split",
                format!("validation fraction must be in [0, 1), got {validation_fraction}"),
            ));
        }
        let n = self.len();
        let mut n_val = (n as f64 * validation_fraction).round() as usize;
        if validation_fraction > 0.0 && n >= 2 {
            n_val = n_val.clamp(1, n - 1);
        }
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng = Rng::new(seed);
        for i in (1..n).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let mut val = order[..n_val].to_vec();
        let mut train = order[n_val..].to_vec();
        val.sort_unstable();
        train.sort_unstable();
        Ok((train, val))
    }

    /// The split of [`split_indices`](Self::split_indices) as two datasets `(train, validation)`.
    ///
    /// Each part carries its own statistics; normalise both with the training part's.
    /// Fails when the validation part would be empty (use `split_indices` for that case).
    pub fn split(&self, validation_fraction: f64, seed: u64) -> Result<(Dataset, Dataset)> {
        let (train, val) = self.split_indices(validation_fraction, seed)?;
        Ok((self.subset(&train)?, self.subset(&val)?))
    }

    /// The items at `indices` as one flat f32 buffer `[indices.len(), steps * channels]`,
    /// frame-major within each item, in channel units.
    pub fn batch(&self, indices: &[usize]) -> Result<Vec<f32>> {
        self.check_indices(indices, "Dataset::batch")?;
        let mut out = Vec::with_capacity(indices.len() * self.item_width());
        for &i in indices {
            out.extend_from_slice(&self.trajectories[i].values);
        }
        Ok(out)
    }

    /// Like [`batch`](Self::batch), z-scored with `stats` (usually the training set's).
    pub fn normalized_batch(&self, indices: &[usize], stats: &NormStats) -> Result<Vec<f32>> {
        if stats.embodiment != self.embodiment {
            return Err(Error::invalid(
                "Dataset::normalized_batch",
                format!(
                    "statistics are for {} data, dataset is {}",
                    stats.embodiment.name(),
                    self.embodiment.name()
                ),
            ));
        }
        let mut out = self.batch(indices)?;
        stats.normalize_in_place(&mut out)?;
        Ok(out)
    }

    /// Cuts a flat batch `[n, steps * channels]` (e.g. model output) into trajectories.
    pub fn trajectories_from_batch(
        embodiment: Embodiment,
        dt: f64,
        batch: &[f32],
    ) -> Result<Vec<Trajectory>> {
        let width = STEPS * embodiment.dim();
        if batch.is_empty() || !batch.len().is_multiple_of(width) {
            return Err(Error::shape(
                "Dataset::trajectories_from_batch",
                format!(
                    "{} values are not whole items of {STEPS} x {} {}",
                    batch.len(),
                    embodiment.dim(),
                    embodiment.name()
                ),
            ));
        }
        batch
            .chunks_exact(width)
            .map(|c| Trajectory::new(embodiment, dt, c.to_vec()))
            .collect()
    }

    fn check_indices(&self, indices: &[usize], op: &str) -> Result<()> {
        if let Some(&bad) = indices.iter().find(|&&i| i >= self.len()) {
            return Err(Error::invalid(
                op,
                format!("item {bad} out of range for {} items", self.len()),
            ));
        }
        Ok(())
    }
}
