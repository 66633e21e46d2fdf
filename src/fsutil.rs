//! Atomic file writes: write to a temporary file beside the target, then rename.
//!
//! A crash or interrupt leaves either the old file or the new one, never half of one.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically (temp file in the same directory + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |file| file.write_all(bytes))
}

/// Creates `path` atomically, letting `fill` stream into the temporary file.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::invalid("path", format!("{} has no file name", path.display())))?;
    let tmp = dir.join(format!("{}{}", temp_prefix(file_name), std::process::id()));
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut writer = std::io::BufWriter::new(file);
        fill(&mut writer)?;
        let file = writer.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// The name of a temporary file for `file_name` up to the writer's process id.
fn temp_prefix(file_name: &std::ffi::OsStr) -> String {
    format!(".{}.tmp-", file_name.to_string_lossy())
}

/// Removes the temporary files [`write_atomic_with`] left beside `path` when a process
/// writing it was killed before the rename (their writer is no longer running; on systems
/// without `/proc`, any writer other than this process counts as gone).
pub fn remove_stale_temps(path: &Path) -> Result<()> {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return Ok(());
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    let prefix = temp_prefix(name);
    for entry in entries.flatten() {
        let entry_name = entry.file_name();
        let Some(pid) = entry_name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        let alive = pid == std::process::id()
            || (Path::new("/proc/self").exists()
                && Path::new("/proc").join(pid.to_string()).exists());
        if !alive {
            std::fs::remove_file(entry.path()).map_err(|e| Error::io(entry.path(), e))?;
        }
    }
    Ok(())
}

/// `path` made absolute with symlinks resolved; a file that does not exist yet is its
/// resolved parent folder joined with its name.
fn resolved(path: &Path) -> std::path::PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    match (parent.canonicalize(), path.file_name()) {
        (Ok(dir), Some(name)) => dir.join(name),
        _ => path.to_path_buf(),
    }
}

/// Refuses to write `output` when it is one of `inputs` (however the paths are spelled:
/// relative, absolute, through a symlink), so a run never overwrites what it reads.
pub fn refuse_overwrite(output: &Path, inputs: &[&Path]) -> Result<()> {
    let out = resolved(output);
    match inputs.iter().find(|i| resolved(i) == out) {
        Some(input) => Err(Error::invalid(
            "output",
            format!(
                "{} is also an input ({}); writing it would destroy that input: choose another output",
                output.display(),
                input.display()
            ),
        )),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_that_is_an_input_is_refused_however_it_is_spelled() {
        let dir = std::env::temp_dir().join(format!("xembody-overwrite-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let input = dir.join("data.mcap");
        std::fs::write(&input, b"x").unwrap();
        let other_spelling = dir.join("sub").join("..").join("data.mcap");
        let err = refuse_overwrite(&other_spelling, &[Path::new("/nonexistent"), &input])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("data.mcap") && err.contains("also an input"),
            "{err}"
        );
        #[cfg(unix)]
        {
            let link = dir.join("link.mcap");
            let _ = std::fs::remove_file(&link);
            std::os::unix::fs::symlink(&input, &link).unwrap();
            assert!(refuse_overwrite(&link, &[&input]).is_err());
        }
        // A new file beside the input is fine.
        assert!(refuse_overwrite(&dir.join("out.mcap"), &[&input]).is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temp_files_of_dead_writers_are_removed_and_live_ones_kept() {
        let dir = std::env::temp_dir().join(format!("xembody-stale-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("checkpoint.safetensors");
        // PIDs above the kernel's maximum (2^22) never run.
        let dead = dir.join(".checkpoint.safetensors.tmp-4294967295");
        let live = dir.join(format!(
            ".checkpoint.safetensors.tmp-{}",
            std::process::id()
        ));
        let other = dir.join(".train.csv.tmp-4294967295");
        for f in [&dead, &live, &other] {
            std::fs::write(f, b"half").unwrap();
        }
        remove_stale_temps(&path).unwrap();
        assert!(!dead.exists());
        assert!(live.exists() && other.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn atomic_write_replaces_contents_and_leaves_no_temp_file() {
        let dir = std::env::temp_dir().join(format!("xembody-fsutil-{}", std::process::id()));
        let path = dir.join("a.txt");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
