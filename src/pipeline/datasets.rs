//! The datasets of an experiment: unpaired human and robot sets for training, a paired
//! set (the same tasks performed by both bodies) for scoring only, and a separate paired
//! training set for the supervised upper bound (other seeds, so it shares no task with
//! the evaluation set).

use crate::data::dataset::{Dataset, ItemInfo};
use crate::data::human::{self, HumanOptions};
use crate::data::mcap::{read_dataset, write_dataset};
use crate::error::Result;
use crate::sim::{expert, Ball};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How many trajectories of each kind to make.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DatasetSizes {
    /// Unpaired human demonstrations (paper: 10,000).
    pub human: usize,
    /// Unpaired robot trajectories from the scripted expert (paper: 1,000).
    pub robot: usize,
    /// Tasks of the paired evaluation set (per ball).
    pub paired_per_ball: usize,
}

impl DatasetSizes {
    /// The paper's scale: 10,000 human and 1,000 robot trajectories.
    pub const PAPER: DatasetSizes = DatasetSizes {
        human: 10_000,
        robot: 1_000,
        paired_per_ball: 50,
    };
    /// The default scale, sized for a run of at most 20 minutes on 2 cores, with 50
    /// paired tasks per ball (issue 13) so that a success ratio's 95 % interval is about
    /// +-10 points rather than +-20.
    pub const DEFAULT: DatasetSizes = DatasetSizes {
        human: 2_000,
        robot: 200,
        paired_per_ball: 50,
    };
}

/// The four datasets of an experiment.
pub struct Datasets {
    /// Unpaired human demonstrations.
    pub human: Dataset,
    /// Unpaired robot trajectories.
    pub robot: Dataset,
    /// Human side of the paired evaluation tasks.
    pub paired_human: Dataset,
    /// Robot (expert) side of the same tasks, in the same order.
    pub paired_robot: Dataset,
}

/// File names of the datasets inside a data folder.
pub fn dataset_paths(dir: &Path) -> [PathBuf; 4] {
    [
        "human.mcap",
        "robot.mcap",
        "paired_human.mcap",
        "paired_robot.mcap",
    ]
    .map(|f| dir.join(f))
}

pub(crate) fn robot_dataset(items: &[expert::ExpertItem], seed: u64) -> Result<Dataset> {
    let trajs = items.iter().map(|i| i.trajectory.clone()).collect();
    let info = items
        .iter()
        .map(|i| ItemInfo::generated(i.index, seed, i.task, true))
        .collect();
    Dataset::new(trajs, info)
}

/// Makes the datasets with a seed, printing rates; `log` receives progress lines.
pub fn generate(sizes: DatasetSizes, seed: u64, log: &mut dyn FnMut(String)) -> Result<Datasets> {
    let balls = [Ball::Light, Ball::Tennis];
    let t = Instant::now();
    let (robot_items, stats) = expert::generate(sizes.robot, &balls, seed)?;
    log(format!(
        "robot expert: {} in {:.1} s; {}",
        robot_items.len(),
        t.elapsed().as_secs_f64(),
        stats.summary()
    ));
    let robot = robot_dataset(&robot_items, seed)?;

    let t = Instant::now();
    let opts = HumanOptions::default();
    let human = human::generate(sizes.human, seed.wrapping_add(1), &opts)?;
    let secs = t.elapsed().as_secs_f64();
    log(format!(
        "human demos: {} in {secs:.1} s ({:.0} trajectories/s)",
        human.len(),
        human.len() as f64 / secs.max(1e-9)
    ));

    let t = Instant::now();
    let paired = PairedSet::generate(
        sizes.paired_per_ball,
        seed.wrapping_add(2),
        seed.wrapping_add(3),
    )?;
    log(format!(
        "paired evaluation set: {} tasks in {:.1} s",
        paired.robot.len(),
        t.elapsed().as_secs_f64()
    ));
    Ok(Datasets {
        human,
        robot,
        paired_human: paired.human,
        paired_robot: paired.robot,
    })
}

/// The same tasks performed by both bodies, in the same order.
pub struct PairedSet {
    /// Human demonstrations of the tasks.
    pub human: Dataset,
    /// Expert robot trajectories of the same tasks.
    pub robot: Dataset,
}

impl PairedSet {
    /// `per_ball` tasks of each ball: the expert performs each task first (tasks drawn from
    /// `expert_seed`; only its successes are kept), then the human model performs exactly
    /// those tasks (its own variation drawn from `human_seed`).
    pub fn generate(per_ball: usize, expert_seed: u64, human_seed: u64) -> Result<PairedSet> {
        let balls = [Ball::Light, Ball::Tennis];
        let (items, _) = expert::generate(per_ball * balls.len(), &balls, expert_seed)?;
        let tasks: Vec<_> = items.iter().map(|i| i.task).collect();
        Ok(PairedSet {
            human: human::generate_paired(&tasks, human_seed, &HumanOptions::default())?,
            robot: robot_dataset(&items, expert_seed)?,
        })
    }

    /// The paired TRAINING set of a run seeded with `seed` (the supervised upper bound's
    /// data): seeds `seed + 4` and `seed + 5`, which no other dataset of the run uses, so
    /// none of its tasks is an evaluation task.
    pub fn training(per_ball: usize, seed: u64) -> Result<PairedSet> {
        Self::generate(per_ball, seed.wrapping_add(4), seed.wrapping_add(5))
    }

    /// The two files of the paired training set inside a data folder.
    pub fn training_paths(dir: &Path) -> [PathBuf; 2] {
        ["paired_train_human.mcap", "paired_train_robot.mcap"].map(|f| dir.join(f))
    }

    /// Writes the set as the paired training set of `dir` (each file atomically).
    pub fn write_training(&self, dir: &Path) -> Result<()> {
        let [h, r] = Self::training_paths(dir);
        write_dataset(&h, &self.human)?;
        write_dataset(&r, &self.robot)
    }

    /// Reads the paired training set of `dir`.
    pub fn read_training(dir: &Path) -> Result<PairedSet> {
        let [h, r] = Self::training_paths(dir);
        Ok(PairedSet {
            human: read_dataset(&h)?,
            robot: read_dataset(&r)?,
        })
    }

    /// Whether both files of the paired training set exist in `dir`.
    pub fn training_exists(dir: &Path) -> bool {
        Self::training_paths(dir).iter().all(|p| p.exists())
    }
}

impl Datasets {
    /// [`generate`] printing its progress lines to stdout.
    pub fn generate_logged(sizes: DatasetSizes, seed: u64) -> Result<Datasets> {
        generate(sizes, seed, &mut |line| println!("{line}"))
    }

    /// Writes the four MCAP files into `dir` (each atomically).
    pub fn write(&self, dir: &Path) -> Result<()> {
        let [h, r, ph, pr] = dataset_paths(dir);
        write_dataset(&h, &self.human)?;
        write_dataset(&r, &self.robot)?;
        write_dataset(&ph, &self.paired_human)?;
        write_dataset(&pr, &self.paired_robot)
    }

    /// Reads the four MCAP files from `dir`.
    pub fn read(dir: &Path) -> Result<Datasets> {
        let [h, r, ph, pr] = dataset_paths(dir);
        Ok(Datasets {
            human: read_dataset(&h)?,
            robot: read_dataset(&r)?,
            paired_human: read_dataset(&ph)?,
            paired_robot: read_dataset(&pr)?,
        })
    }

    /// Whether all four files exist in `dir`.
    pub fn exist(dir: &Path) -> bool {
        dataset_paths(dir).iter().all(|p| p.exists())
    }

    /// Reads the datasets from `dir` when all four files exist (and `fresh` is not set),
    /// else generates them with `sizes` and `seed` and writes them there; returns them and
    /// whether they were read.
    pub fn read_or_generate(
        dir: &Path,
        sizes: DatasetSizes,
        seed: u64,
        fresh: bool,
    ) -> Result<(Datasets, bool)> {
        if !fresh && Datasets::exist(dir) {
            return Ok((Datasets::read(dir)?, true));
        }
        let d = Datasets::generate_logged(sizes, seed)?;
        d.write(dir)?;
        Ok((d, false))
    }
}
