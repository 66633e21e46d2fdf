//! Stages sharded across processes: three `--shard i/3` processes and a `--merge` write
//! the same bytes as one unsharded run, for the data stage (`generate-data`), the
//! evaluation stage (`pipeline`) and `expert-generate`.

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

/// Runs `args` with `--shard i/3` appended as three processes at once, as a job array
/// would, and asserts that all succeeded.
fn three_shards(args: &[&str]) {
    let children: Vec<_> = (0..3)
        .map(|i| {
            let shard = format!("{i}/3");
            Command::new(env!("CARGO_BIN_EXE_xembody"))
                .args(args)
                .args(["--shard", &shard])
                .output()
        })
        .collect();
    for c in children {
        let c = c.unwrap();
        assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
    }
}

fn fails_with(args: &[&str], needles: &[&str]) {
    let out = xembody(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} succeeded");
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in: {err}");
    }
}

#[test]
fn expert_generate_three_shards_and_a_merge_write_the_unsharded_bytes() {
    let whole = dir("expert-whole");
    let sharded = dir("expert-sharded");
    let foreign = dir("expert-foreign");
    let (w, s, f) = (
        whole.to_str().unwrap(),
        sharded.to_str().unwrap(),
        foreign.to_str().unwrap(),
    );
    run_ok(&["expert-generate", "9", "5", "--out", w]);
    three_shards(&["expert-generate", "9", "5", "--out", s]);

    // A missing shard is named.
    let last = sharded.join("shard-2-of-3");
    let parked = sharded.join("parked");
    std::fs::rename(&last, &parked).unwrap();
    fails_with(
        &["expert-generate", "--out", s, "--merge"],
        &["2 of 3 shards present", "shard-2-of-3/shard.json"],
    );
    // A shard of another seed is refused, naming its manifest.
    run_ok(&["expert-generate", "9", "6", "--out", f, "--shard", "2/3"]);
    std::fs::rename(foreign.join("shard-2-of-3"), &last).unwrap();
    fails_with(
        &["expert-generate", "--out", s, "--merge"],
        &["shard-2-of-3/shard.json", "belongs to another run"],
    );
    std::fs::remove_dir_all(&last).unwrap();
    // A manifest in the wrong folder is refused.
    std::fs::rename(&parked, &last).unwrap();
    let wrong = sharded.join("shard-1-of-4");
    std::fs::create_dir_all(&wrong).unwrap();
    std::fs::copy(last.join("shard.json"), wrong.join("shard.json")).unwrap();
    fails_with(
        &["expert-generate", "--out", s, "--merge"],
        &["shard-1-of-4/shard.json", "not its folder"],
    );
    std::fs::remove_dir_all(&wrong).unwrap();

    run_ok(&["expert-generate", "--out", s, "--merge"]);
    let a = std::fs::read(whole.join("expert.mcap")).unwrap();
    let b = std::fs::read(sharded.join("expert.mcap")).unwrap();
    assert!(
        a == b,
        "expert.mcap: {} vs {} bytes, contents differ",
        a.len(),
        b.len()
    );
    println!("expert.mcap: {} bytes, identical", a.len());
    for d in [whole, sharded, foreign] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn evaluation_three_shards_and_a_merge_write_the_unsharded_trials() {
    let run = dir("evaluation");
    let r = run.to_str().unwrap();
    let flags = ["pipeline", "--tiny", "--trials", "2", "--out", r];
    run_ok(&flags);
    let trials = run.join("evaluation").join("trials.csv");
    let whole = std::fs::read(&trials).unwrap();
    std::fs::remove_file(&trials).unwrap();

    three_shards(&flags);
    let mut merge = flags.to_vec();
    merge.push("--merge");
    run_ok(&merge);
    let merged = std::fs::read(&trials).unwrap();
    let text = String::from_utf8_lossy(&whole);
    // Every method of the tiny run on both balls, 2 trials, 3 executions.
    assert!(text.lines().count() > 1 + 2 * 2 * 3, "{text}");
    assert!(
        whole == merged,
        "trials.csv: {} vs {} bytes, contents differ",
        whole.len(),
        merged.len()
    );
    println!(
        "evaluation/trials.csv: {} rows, identical",
        text.lines().count() - 1
    );
    std::fs::remove_dir_all(&run).unwrap();
}
