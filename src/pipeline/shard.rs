//! Runs split across processes or cluster nodes: shard `i` of `n` makes a contiguous part
//! of a stage's items in its own folder, `shard-i-of-n/`, with a manifest (`shard.json`)
//! saying which part of which run it is; a merge reads every manifest, checks that they
//! make one complete run, and combines the parts into exactly the bytes of the unsharded
//! stage (for the evaluation, of everything the unsharded run writes from it, wall-clock
//! figures aside). The data stage ([`super::data_shard`]), the evaluation stage
//! ([`super::evaluation_shard`]) and `expert-generate` ([`super::expert_shard`]) shard
//! this way.

use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use serde::de::DeserializeOwned;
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

/// A shard's manifest: which shard it is, and what makes two shards parts of one run.
pub trait ShardPart: Serialize + DeserializeOwned {
    /// Which shard.
    fn spec(&self) -> ShardSpec;
    /// Whether `other` is a part of the same run (the same shard count, seed and sizes).
    fn same_run(&self, other: &Self) -> bool;
    /// What makes this a part of another run than `other`, in words (None when it is not).
    fn difference(&self, other: &Self) -> Option<String> {
        (!self.same_run(other)).then(|| "shard count, seed, sizes or methods differ".to_string())
    }
}

/// File name of a shard's manifest inside its folder.
pub const MANIFEST: &str = "shard.json";

/// Writes `manifest` into its shard's folder of `dir` (last, so a folder with a manifest
/// is a finished shard).
pub fn write_manifest<M: ShardPart>(dir: &Path, manifest: &M) -> Result<()> {
    let path = manifest.spec().folder(dir).join(MANIFEST);
    let json = serde_json::to_string_pretty(manifest)
        .map_err(|e| Error::json(path.display().to_string(), e))?;
    write_atomic(&path, json.as_bytes())
}

/// The manifests of every shard folder (`shard-*`) in `dir`, in shard order, checked to be
/// one complete run: every shard present once, all of the same run. Errors name the file
/// or folder at fault.
pub fn read_manifests<M: ShardPart>(dir: &Path) -> Result<Vec<M>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut found: Vec<(PathBuf, M)> = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().to_string();
        if !(name.starts_with("shard-") && entry.path().is_dir()) {
            continue;
        }
        let path = entry.path().join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let m: M = serde_json::from_str(&text).map_err(|e| {
            Error::format(&path, format!("not a shard manifest of this stage: {e}"))
        })?;
        let spec = m.spec();
        if spec.folder(dir) != entry.path() {
            return Err(Error::format(
                &path,
                format!(
                    "describes shard {}/{}, not its folder {name}",
                    spec.index, spec.count
                ),
            ));
        }
        found.push((path, m));
    }
    found.sort_by_key(|(_, m)| (m.spec().count, m.spec().index));
    let Some((first_path, first)) = found.first() else {
        return Err(Error::invalid(
            dir.display().to_string(),
            "holds no shard folders (shard-I-of-N) to merge",
        ));
    };
    let count = first.spec().count;
    for (path, m) in &found[1..] {
        if let Some(why) = m.difference(first) {
            return Err(Error::format(
                path,
                format!(
                    "shard {}/{} belongs to another run than {} ({why})",
                    m.spec().index,
                    m.spec().count,
                    first_path.display()
                ),
            ));
        }
    }
    for pair in found.windows(2) {
        if pair[0].1.spec() == pair[1].1.spec() {
            return Err(Error::format(
                &pair[1].0,
                format!(
                    "duplicates shard {}/{count} of {}",
                    pair[1].1.spec().index,
                    pair[0].0.display()
                ),
            ));
        }
    }
    if found.len() != count {
        let missing: Vec<String> = (0..count)
            .filter(|&k| !found.iter().any(|(_, m)| m.spec().index == k))
            .map(|k| {
                ShardSpec { index: k, count }
                    .folder(dir)
                    .join(MANIFEST)
                    .display()
                    .to_string()
            })
            .collect();
        return Err(Error::invalid(
            dir.display().to_string(),
            format!(
                "{} of {count} shards present; missing {}",
                found.len(),
                missing.join(", ")
            ),
        ));
    }
    Ok(found.into_iter().map(|(_, m)| m).collect())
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
