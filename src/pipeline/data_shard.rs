//! The data stage split across processes or cluster nodes: shard `i` of `n` makes a
//! contiguous part of the unpaired human demonstrations and of the robot expert's
//! attempts, and [`merge_shards`] combines the parts into exactly the datasets an
//! unsharded run writes (the same bytes).
//!
//! Exactness rests on every item depending only on `(seed, index)`: human demo `i` draws
//! from `Rng::for_item(seed + 1, i)`, expert attempt `j` from `Rng::for_item(seed, j)`.
//! The unsharded expert keeps the first `robot` accepted attempts of its first batch
//! ([`expert::first_batch`]); the shards split that batch, and the merge keeps the first
//! `robot` accepted in attempt order. Were fewer accepted (an acceptance below 80 %), the
//! unsharded run would continue with more attempts, so the merge refuses instead of
//! writing something else. The paired evaluation set is small and is made by the merge.

use super::datasets::{robot_dataset, DatasetSizes, Datasets, PairedSet};
use crate::data::dataset::Dataset;
use crate::data::human::{self, HumanOptions};
use crate::data::mcap::{read_dataset_of, write_dataset};
use crate::data::Embodiment;
use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use crate::sim::expert::{self, ExpertItem};
use crate::sim::{Ball, EpisodeOptions, Panda};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Most shards of one run.
pub const MAX_SHARDS: usize = 10_000;

/// Which part of a run a process makes: shard `index` of `count` (written `index/count`,
/// 0-based, as Slurm's `SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardSpec {
    /// This shard, `0..count`.
    pub index: usize,
    /// Shards in the run.
    pub count: usize,
}

impl std::str::FromStr for ShardSpec {
    type Err = String;

    fn from_str(text: &str) -> std::result::Result<Self, String> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| format!("`{text}` is not INDEX/COUNT (e.g. 0/4)"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("shard index `{i}` is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("shard count `{n}` is not a number"))?;
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(format!(
                "shard {index}/{count}: need 0 <= index < count <= {MAX_SHARDS}"
            ));
        }
        Ok(ShardSpec { index, count })
    }
}

impl ShardSpec {
    /// This shard's contiguous part of `0..total` (parts differ in length by at most one).
    pub fn part(self, total: u64) -> Range<u64> {
        let cut = |k: usize| (total as u128 * k as u128 / self.count as u128) as u64;
        cut(self.index)..cut(self.index + 1)
    }

    /// The shard's folder inside a data folder.
    pub fn folder(self, data_dir: &Path) -> PathBuf {
        data_dir.join(format!("shard-{}-of-{}", self.index, self.count))
    }
}

/// What a shard made, written beside its files as `shard.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    /// Which shard.
    pub shard: ShardSpec,
    /// The run's seed.
    pub seed: u64,
    /// The whole run's sizes.
    pub human: usize,
    /// The whole run's robot trajectories.
    pub robot: usize,
    /// The whole run's paired tasks per ball.
    pub paired_per_ball: usize,
    /// The human demo indices this shard made.
    pub human_items: Range<u64>,
    /// The expert attempt indices this shard made.
    pub robot_attempts: Range<u64>,
    /// How many of them the expert's episode accepted.
    pub robot_accepted: usize,
}

const MANIFEST: &str = "shard.json";
const HUMAN: &str = "human.mcap";
const ROBOT: &str = "robot.mcap";

/// Makes shard `shard` of the data stage of a run with `sizes` and `seed` and writes it
/// into its folder of `data_dir` (see [`ShardSpec::folder`]); returns the manifest.
pub fn generate_shard(
    sizes: DatasetSizes,
    seed: u64,
    shard: ShardSpec,
    data_dir: &Path,
) -> Result<ShardManifest> {
    let dir = shard.folder(data_dir);
    let human_items = shard.part(sizes.human as u64);
    let robot_attempts = shard.part(expert::first_batch(sizes.robot));
    if !human_items.is_empty() {
        let range = human_items.start as usize..human_items.end as usize;
        let demos = human::generate_range(range, seed.wrapping_add(1), &HumanOptions::default())?;
        write_dataset(&dir.join(HUMAN), &demos)?;
    }
    let panda = Panda::shipped()?;
    let bar = indicatif::ProgressBar::hidden();
    let attempts = expert::attempt_range(
        panda,
        robot_attempts.clone(),
        &[Ball::Light, Ball::Tennis],
        seed,
        &EpisodeOptions::default(),
        &bar,
    )?;
    let accepted: Vec<ExpertItem> = attempts
        .into_iter()
        .filter_map(|(index, task, result)| {
            result.ok().map(|trajectory| ExpertItem {
                index,
                task,
                trajectory,
            })
        })
        .collect();
    if !accepted.is_empty() {
        write_dataset(&dir.join(ROBOT), &robot_dataset(&accepted, seed)?)?;
    }
    let manifest = ShardManifest {
        shard,
        seed,
        human: sizes.human,
        robot: sizes.robot,
        paired_per_ball: sizes.paired_per_ball,
        human_items,
        robot_attempts,
        robot_accepted: accepted.len(),
    };
    let json = serde_json::to_string_pretty(&manifest).map_err(|e| Error::json(MANIFEST, e))?;
    write_atomic(&dir.join(MANIFEST), json.as_bytes())?;
    Ok(manifest)
}

/// The manifests of every shard folder in `data_dir`, in shard order, checked to be one
/// complete run (same count, seed and sizes; every shard present once).
pub fn read_manifests(data_dir: &Path) -> Result<Vec<ShardManifest>> {
    let entries = std::fs::read_dir(data_dir).map_err(|e| Error::io(data_dir, e))?;
    let mut manifests = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().to_string();
        if !(name.starts_with("shard-") && entry.path().is_dir()) {
            continue;
        }
        let path = entry.path().join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let m: ShardManifest = serde_json::from_str(&text)
            .map_err(|e| Error::format(&path, format!("not a shard manifest: {e}")))?;
        if m.shard.folder(data_dir) != entry.path() {
            return Err(Error::format(
                &path,
                format!(
                    "describes shard {}/{}, not its folder {name}",
                    m.shard.index, m.shard.count
                ),
            ));
        }
        manifests.push(m);
    }
    let first = manifests.first().cloned().ok_or_else(|| {
        Error::invalid(
            data_dir.display().to_string(),
            "holds no shard folders (shard-I-of-N) to merge",
        )
    })?;
    manifests.sort_by_key(|m| m.shard.index);
    let count = first.shard.count;
    for (k, m) in manifests.iter().enumerate() {
        let same_run = (m.shard.count, m.seed, m.human, m.robot, m.paired_per_ball)
            == (
                count,
                first.seed,
                first.human,
                first.robot,
                first.paired_per_ball,
            );
        if !same_run {
            return Err(Error::invalid(
                data_dir.display().to_string(),
                format!(
                    "shard {}/{} belongs to another run (count, seed or sizes differ from shard {}/{count}'s)",
                    m.shard.index, m.shard.count, first.shard.index
                ),
            ));
        }
        if m.shard.index != k {
            return Err(Error::invalid(
                data_dir.display().to_string(),
                format!("shard {k}/{count} is missing"),
            ));
        }
    }
    if manifests.len() != count {
        return Err(Error::invalid(
            data_dir.display().to_string(),
            format!("{} of {count} shards present", manifests.len()),
        ));
    }
    Ok(manifests)
}

/// Combines the shards in `data_dir` into the run's datasets (the paired set made here),
/// writes the four files there and returns them.
pub fn merge_shards(data_dir: &Path) -> Result<Datasets> {
    let manifests = read_manifests(data_dir)?;
    let first = &manifests[0];
    let (mut human_t, mut human_i, mut robot_t, mut robot_i) = (vec![], vec![], vec![], vec![]);
    for m in &manifests {
        let dir = m.shard.folder(data_dir);
        let take = |file: &str, embodiment, expected: usize| -> Result<Option<Dataset>> {
            if expected == 0 {
                return Ok(None);
            }
            let path = dir.join(file);
            let set = read_dataset_of(&path, embodiment, "a shard")?;
            if set.len() != expected {
                return Err(Error::format(
                    &path,
                    format!("{} trajectories, its manifest says {expected}", set.len()),
                ));
            }
            Ok(Some(set))
        };
        if let Some(set) = take(HUMAN, Embodiment::Human, m.human_items.clone().count())? {
            human_t.extend_from_slice(set.trajectories());
            human_i.extend_from_slice(set.info());
        }
        if let Some(set) = take(ROBOT, Embodiment::Robot, m.robot_accepted)? {
            robot_t.extend_from_slice(set.trajectories());
            robot_i.extend_from_slice(set.info());
        }
    }
    if robot_t.len() < first.robot {
        return Err(Error::invalid(
            data_dir.display().to_string(),
            format!(
                "the shards' expert accepted {} of the {} robot trajectories asked for in the first {} attempts; an unsharded run would go on attempting, so run the robot set unsharded",
                robot_t.len(),
                first.robot,
                expert::first_batch(first.robot)
            ),
        ));
    }
    robot_t.truncate(first.robot);
    robot_i.truncate(first.robot);
    let paired = PairedSet::generate(
        first.paired_per_ball,
        first.seed.wrapping_add(2),
        first.seed.wrapping_add(3),
    )?;
    let data = Datasets {
        human: Dataset::new(human_t, human_i)?,
        robot: Dataset::new(robot_t, robot_i)?,
        paired_human: paired.human,
        paired_robot: paired.robot,
    };
    data.write(data_dir)?;
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_parts_tile_the_range_and_bad_specs_are_refused() {
        for (total, n) in [(0u64, 3usize), (7, 3), (2000, 7), (5, 8)] {
            let mut next = 0;
            for i in 0..n {
                let part = ShardSpec { index: i, count: n }.part(total);
                assert_eq!(part.start, next);
                assert!(part.end - part.start <= total / n as u64 + 1);
                next = part.end;
            }
            assert_eq!(next, total);
        }
        assert_eq!(
            "2/5".parse::<ShardSpec>(),
            Ok(ShardSpec { index: 2, count: 5 })
        );
        for bad in ["5/5", "1/0", "x/3", "3", "-1/2"] {
            assert!(bad.parse::<ShardSpec>().is_err(), "{bad}");
        }
    }
}
