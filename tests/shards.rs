//! The data stage sharded across processes: three `xembody generate-data --shard i/3`
//! processes and a `--merge` write the same bytes as one unsharded run.

use std::path::{Path, PathBuf};
use std::process::Command;

fn xembody(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_xembody"))
        .args(args)
        .output()
        .expect("xembody runs");
    out
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("xembody-shards-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SIZES: [&str; 6] = ["--human", "11", "--robot", "7", "--paired", "2"];

fn run_ok(args: &[&str]) {
    let out = xembody(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn three_shard_processes_and_a_merge_write_the_unsharded_bytes() {
    let whole = dir("whole");
    let sharded = dir("sharded");
    let mut args = vec!["generate-data", "--out", whole.to_str().unwrap()];
    args.extend(SIZES);
    run_ok(&args);
    let shards: Vec<String> = (0..3).map(|i| format!("{i}/3")).collect();
    // Three processes at once, as a job array would run them.
    let children: Vec<_> = shards
        .iter()
        .map(|s| {
            let mut args = vec![
                "generate-data",
                "--out",
                sharded.to_str().unwrap(),
                "--shard",
                s,
            ];
            args.extend(SIZES);
            Command::new(env!("CARGO_BIN_EXE_xembody"))
                .args(&args)
                .output()
        })
        .collect();
    for c in children {
        let c = c.unwrap();
        assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
    }
    // A merge before the last shard is there is refused.
    let last = sharded.join("shard-2-of-3");
    let parked = sharded.join("parked");
    std::fs::rename(&last, &parked).unwrap();
    let out = xembody(&[
        "generate-data",
        "--out",
        sharded.to_str().unwrap(),
        "--merge",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("2 of 3 shards"),
        "{err}"
    );
    std::fs::rename(&parked, &last).unwrap();

    run_ok(&[
        "generate-data",
        "--out",
        sharded.to_str().unwrap(),
        "--merge",
    ]);
    for file in [
        "human.mcap",
        "robot.mcap",
        "paired_human.mcap",
        "paired_robot.mcap",
    ] {
        let a = std::fs::read(whole.join(file)).unwrap();
        let b = std::fs::read(Path::new(&sharded).join(file)).unwrap();
        assert!(
            a == b,
            "{file}: {} vs {} bytes, contents differ",
            a.len(),
            b.len()
        );
        println!("{file}: {} bytes, identical", a.len());
    }
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&sharded).unwrap();
}
