//! The cost of verifying MCAP files: for each file, the median time of reading its bytes,
//! of `McapSource::open` (the bytes plus the CRC and record-length verification pass),
//! and of the whole `read_dataset`. Verification costs `open - read`.
//!
//! cargo bench --bench mcap_read [-- FILE.mcap ...]   (default: a generated 2,000 human /
//! 200 robot pair of datasets)

use std::path::PathBuf;
use std::time::Instant;
use xembody::data::human::{self, HumanOptions};
use xembody::data::mcap::source::McapSource;
use xembody::data::mcap::{read_dataset, write_dataset};
use xembody::Result;

fn median_s(runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        let start = Instant::now();
        f()?;
        t.push(start.elapsed().as_secs_f64());
    }
    t.sort_by(f64::total_cmp);
    Ok(t[runs / 2])
}

fn main() -> Result<()> {
    let mut files: Vec<PathBuf> = std::env::args()
        .skip(1)
        .filter(|a| a.ends_with(".mcap"))
        .map(PathBuf::from)
        .collect();
    if files.is_empty() {
        let dir = std::env::temp_dir().join(format!("xembody-mcap-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| xembody::Error::io(&dir, e))?;
        let options = HumanOptions {
            progress: false,
            ..HumanOptions::default()
        };
        let path = dir.join("human.mcap");
        write_dataset(&path, &human::generate(2000, 0, &options)?)?;
        files.push(path);
    }
    println!(
        "| file | MiB | read bytes, ms | open (bytes + verify), ms | verify, ms | read_dataset, ms | verify share of read_dataset |"
    );
    println!("|---|---|---|---|---|---|---|");
    for path in &files {
        let size = std::fs::metadata(path)
            .map_err(|e| xembody::Error::io(path, e))?
            .len() as f64
            / (1 << 20) as f64;
        let read = median_s(5, || {
            std::fs::read(path).map_err(|e| xembody::Error::io(path, e))?;
            Ok(())
        })?;
        let open = median_s(5, || McapSource::open(path).map(|_| ()))?;
        let full = median_s(3, || read_dataset(path).map(|_| ()))?;
        println!(
            "| {} | {size:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} % |",
            path.display(),
            read * 1e3,
            open * 1e3,
            (open - read) * 1e3,
            full * 1e3,
            100.0 * (open - read) / full
        );
    }
    Ok(())
}
