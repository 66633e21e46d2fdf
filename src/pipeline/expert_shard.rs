//! The scripted expert split across processes: shard `i` of `n` makes a contiguous part of
//! the expert's first [`expert::first_batch`] attempts, and the merge keeps the first `count`
//! accepted, in attempt order: exactly the trajectories (and MCAP bytes) of the unsharded
//! `expert::generate`.
//!
//! Exactness rests on attempt `j` drawing only from `Rng::for_item(seed, j)`. The
//! unsharded expert keeps the first `count` accepted attempts in attempt order, however it
//! batches them; the shards split the attempts of [`expert::first_batch`], and when fewer
//! than `count` of those were accepted (an acceptance below 80 %) the unsharded run would
//! have gone on attempting, so the merge refuses that case instead of writing something
//! else.
//! Used by `expert-generate --shard` and by the data stage's robot part.

use super::datasets::robot_dataset;
use super::shard::{read_manifests, write_manifest, ShardPart, ShardSpec};
use crate::data::dataset::{Dataset, ItemInfo};
use crate::data::mcap::{read_dataset_of, write_dataset};
use crate::data::{Embodiment, Trajectory};
use crate::error::{Error, Result};
use crate::sim::expert::{self, ExpertItem};
use crate::sim::{Ball, EpisodeOptions, Panda};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::Path;

/// File of the expert's trajectories, in a shard folder and in the merged output.
pub const EXPERT_FILE: &str = "expert.mcap";

/// The accepted attempts of `shard`'s part of the expert's first batch for `count`
/// trajectories on `balls`, in attempt order, and the part's attempt range.
pub fn accepted_part(
    count: usize,
    balls: &[Ball],
    seed: u64,
    shard: ShardSpec,
) -> Result<(Range<u64>, Vec<ExpertItem>)> {
    let attempts = shard.part(expert::first_batch(count));
    let panda = Panda::shipped()?;
    let bar = indicatif::ProgressBar::hidden();
    let results = expert::attempt_range(
        panda,
        attempts.clone(),
        balls,
        seed,
        &EpisodeOptions::default(),
        &bar,
    )?;
    let accepted = results
        .into_iter()
        .filter_map(|(index, task, result)| {
            result.ok().map(|trajectory| ExpertItem {
                index,
                task,
                trajectory,
            })
        })
        .collect();
    Ok((attempts, accepted))
}

/// The first `count` of the shards' accepted trajectories (given in shard order), or an
/// error when the shards accepted fewer (an unsharded run would have attempted more).
pub fn first_accepted(
    dir: &Path,
    mut trajectories: Vec<Trajectory>,
    mut info: Vec<ItemInfo>,
    count: usize,
) -> Result<Dataset> {
    if trajectories.len() < count {
        return Err(Error::invalid(
            dir.display().to_string(),
            format!(
                "the shards' expert accepted {} of the {count} robot trajectories asked for in the first {} attempts; an unsharded run would go on attempting, so run it unsharded",
                trajectories.len(),
                expert::first_batch(count)
            ),
        ));
    }
    trajectories.truncate(count);
    info.truncate(count);
    Dataset::new(trajectories, info)
}

/// Reads a shard's robot trajectories from `path`, checked to be `expected` many.
pub fn read_part(path: &Path, expected: usize) -> Result<Dataset> {
    let set = read_dataset_of(path, Embodiment::Robot, "a shard")?;
    if set.len() != expected {
        return Err(Error::format(
            path,
            format!("{} trajectories, its manifest says {expected}", set.len()),
        ));
    }
    Ok(set)
}

/// What an `expert-generate` shard made, written beside its file as `shard.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertManifest {
    /// Which shard.
    pub shard: ShardSpec,
    /// The run's seed.
    pub seed: u64,
    /// The whole run's trajectories.
    pub count: usize,
    /// The attempt indices this shard made.
    pub attempts: Range<u64>,
    /// How many of them the expert's episode accepted.
    pub accepted: usize,
}

impl ShardPart for ExpertManifest {
    fn spec(&self) -> ShardSpec {
        self.shard
    }

    fn same_run(&self, other: &Self) -> bool {
        (self.shard.count, self.seed, self.count) == (other.shard.count, other.seed, other.count)
    }
}

/// The expert's trajectories as the dataset `expert-generate --out` writes.
pub fn expert_dataset(items: &[ExpertItem], seed: u64) -> Result<Dataset> {
    robot_dataset(items, seed)
}

/// Makes shard `shard` of `expert-generate`'s `count` trajectories (every ball) and writes
/// it into its folder of `dir`; returns the manifest.
pub fn generate_expert_shard(
    count: usize,
    seed: u64,
    shard: ShardSpec,
    dir: &Path,
) -> Result<ExpertManifest> {
    let (attempts, accepted) = accepted_part(count, &Ball::ALL, seed, shard)?;
    if !accepted.is_empty() {
        write_dataset(
            &shard.folder(dir).join(EXPERT_FILE),
            &expert_dataset(&accepted, seed)?,
        )?;
    }
    let manifest = ExpertManifest {
        shard,
        seed,
        count,
        attempts,
        accepted: accepted.len(),
    };
    write_manifest(dir, &manifest)?;
    Ok(manifest)
}

/// Combines the `expert-generate` shards in `dir` into `dir/expert.mcap` (the bytes of the
/// unsharded run) and returns the trajectories.
pub fn merge_expert_shards(dir: &Path) -> Result<Dataset> {
    let manifests: Vec<ExpertManifest> = read_manifests(dir)?;
    let (mut trajectories, mut info) = (Vec::new(), Vec::new());
    for m in &manifests {
        if m.accepted == 0 {
            continue;
        }
        let set = read_part(&m.shard.folder(dir).join(EXPERT_FILE), m.accepted)?;
        trajectories.extend_from_slice(set.trajectories());
        info.extend_from_slice(set.info());
    }
    let set = first_accepted(dir, trajectories, info, manifests[0].count)?;
    write_dataset(&dir.join(EXPERT_FILE), &set)?;
    Ok(set)
}
