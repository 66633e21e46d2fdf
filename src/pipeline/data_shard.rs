//! The data stage split across processes or cluster nodes: shard `i` of `n` makes a
//! contiguous part of the unpaired human demonstrations and of the robot expert's
//! attempts, and [`merge_shards`] combines the parts into exactly the datasets an
//! unsharded run writes (the same bytes).
//!
//! Exactness rests on every item depending only on `(seed, index)`: human demo `i` draws
//! from `Rng::for_item(seed + 1, i)`, expert attempt `j` from `Rng::for_item(seed, j)`.
//! The unsharded expert keeps the first `robot` accepted attempts in attempt order; the
//! shards split the attempts of [`crate::sim::expert::first_batch`], and the merge keeps
//! the first `robot` accepted of them in attempt order. Were fewer accepted (an
//! acceptance below 80 %), the unsharded run would have gone on attempting, so the merge
//! refuses instead of writing something else. The paired evaluation set is small and is made by the merge.

use super::datasets::{robot_dataset, DatasetSizes, Datasets, PairedSet};
use super::expert_shard::{accepted_part, first_accepted, read_part};
use super::shard::{read_manifests, write_manifest, ShardPart, ShardSpec};
use crate::data::dataset::Dataset;
use crate::data::human::{self, HumanOptions};
use crate::data::mcap::{read_dataset_of, write_dataset};
use crate::data::Embodiment;
use crate::error::{Error, Result};
use crate::sim::Ball;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::Path;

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

const HUMAN: &str = "human.mcap";
const ROBOT: &str = "robot.mcap";

impl ShardPart for ShardManifest {
    fn spec(&self) -> ShardSpec {
        self.shard
    }

    fn same_run(&self, other: &Self) -> bool {
        (
            self.shard.count,
            self.seed,
            self.human,
            self.robot,
            self.paired_per_ball,
        ) == (
            other.shard.count,
            other.seed,
            other.human,
            other.robot,
            other.paired_per_ball,
        )
    }
}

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
    if !human_items.is_empty() {
        let range = human_items.start as usize..human_items.end as usize;
        let demos = human::generate_range(range, seed.wrapping_add(1), &HumanOptions::default())?;
        write_dataset(&dir.join(HUMAN), &demos)?;
    }
    let (robot_attempts, accepted) =
        accepted_part(sizes.robot, &[Ball::Light, Ball::Tennis], seed, shard)?;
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
    write_manifest(data_dir, &manifest)?;
    Ok(manifest)
}

/// Combines the shards in `data_dir` into the run's datasets (the paired set made here),
/// writes the four files there and returns them.
pub fn merge_shards(data_dir: &Path) -> Result<Datasets> {
    let manifests: Vec<ShardManifest> = read_manifests(data_dir)?;
    let first = &manifests[0];
    let (mut human_t, mut human_i, mut robot_t, mut robot_i) = (vec![], vec![], vec![], vec![]);
    for m in &manifests {
        let dir = m.shard.folder(data_dir);
        if !m.human_items.is_empty() {
            let path = dir.join(HUMAN);
            let set = read_dataset_of(&path, Embodiment::Human, "a shard")?;
            let expected = m.human_items.clone().count();
            if set.len() != expected {
                return Err(Error::format(
                    &path,
                    format!("{} trajectories, its manifest says {expected}", set.len()),
                ));
            }
            human_t.extend_from_slice(set.trajectories());
            human_i.extend_from_slice(set.info());
        }
        if m.robot_accepted > 0 {
            let set = read_part(&dir.join(ROBOT), m.robot_accepted)?;
            robot_t.extend_from_slice(set.trajectories());
            robot_i.extend_from_slice(set.info());
        }
    }
    let robot = first_accepted(data_dir, robot_t, robot_i, first.robot)?;
    let paired = PairedSet::generate(
        first.paired_per_ball,
        first.seed.wrapping_add(2),
        first.seed.wrapping_add(3),
    )?;
    let data = Datasets {
        human: Dataset::new(human_t, human_i)?,
        robot,
        paired_human: paired.human,
        paired_robot: paired.robot,
    };
    data.write(data_dir)?;
    Ok(data)
}
