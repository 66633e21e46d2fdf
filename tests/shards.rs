//! Stages sharded across processes: three `--shard i/3` processes and a `--merge` write
//! the same bytes as one unsharded run, for the data stage (`generate-data`), the
//! evaluation stage (`pipeline`: trials.csv, results.csv, report.md and the pictures,
//! wall-clock figures masked) and `expert-generate`.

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

/// Splits one CSV line into its fields (RFC 4180 quotes kept as written).
fn csv_fields(line: &str) -> Vec<String> {
    let mut fields = vec![String::new()];
    let mut quoted = false;
    for c in line.chars() {
        match c {
            '"' => {
                quoted = !quoted;
                fields.last_mut().unwrap().push(c);
            }
            ',' if !quoted => fields.push(String::new()),
            _ => fields.last_mut().unwrap().push(c),
        }
    }
    fields
}

/// `results.csv` with its one wall-clock column, `t_gen_s` (the mean generation time per
/// trajectory), masked in every row.
fn mask_results(text: &str) -> String {
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let column = csv_fields(header)
        .iter()
        .position(|f| f == "t_gen_s")
        .expect("results.csv has a t_gen_s column");
    let mut out = format!("{header}\n");
    for line in lines {
        let mut fields = csv_fields(line);
        fields[column] = "<t_gen_s>".into();
        out += &fields.join(",");
        out.push('\n');
    }
    out
}

/// `report.md` with its wall-clock figures masked: the date line; in every table, the
/// columns whose header names T_gen or seconds ("(s)": the stage times and the paper-scale
/// estimate); and the catch planner's milliseconds per update on the "Planner:" line.
fn mask_report(text: &str) -> String {
    let mut out = String::new();
    let mut columns: Option<Vec<usize>> = None;
    for line in text.lines() {
        let masked = if line.starts_with("- date: ") {
            "- date: <date>".to_string()
        } else if line.starts_with('|') {
            let cells: Vec<&str> = line.split('|').collect();
            match &columns {
                None => {
                    let timing = cells
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| c.contains("T_gen") || c.trim().ends_with("(s)"))
                        .map(|(i, _)| i)
                        .collect();
                    columns = Some(timing);
                    line.to_string()
                }
                Some(timing) => cells
                    .iter()
                    .enumerate()
                    .map(|(i, c)| {
                        if timing.contains(&i) && !c.starts_with("---") {
                            " <time> "
                        } else {
                            c
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("|"),
            }
        } else if let (true, Some((head, rest))) =
            (line.starts_with("Planner: "), line.split_once("; "))
        {
            let tail = rest.split_once(" ms at most").map_or(rest, |(_, t)| t);
            format!("{head}; <time per update>{tail}")
        } else {
            columns = None;
            line.to_string()
        };
        out += &masked;
        out.push('\n');
    }
    out
}

/// Names of the pictures (`*.png`) in `dir`, sorted.
fn pictures(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".png"))
        .collect();
    names.sort();
    names
}

/// Replaces `path`'s bytes with `f(bytes)`, runs `check`, and puts the original back.
fn with_changed(path: &Path, f: impl FnOnce(&[u8]) -> Vec<u8>, check: impl FnOnce()) {
    let original = std::fs::read(path).unwrap();
    std::fs::write(path, f(&original)).unwrap();
    check();
    std::fs::write(path, original).unwrap();
}

#[test]
fn evaluation_three_shards_and_a_merge_write_the_unsharded_run() {
    let run = dir("evaluation");
    let whole = dir("evaluation-whole");
    let r = run.to_str().unwrap();
    let flags = ["pipeline", "--tiny", "--trials", "2", "--out", r];
    run_ok(&flags);
    // Everything the unsharded run wrote from its evaluation moves aside, so that the
    // merge must write each file again.
    std::fs::create_dir_all(&whole).unwrap();
    let trials = run.join("evaluation").join("trials.csv");
    std::fs::rename(&trials, whole.join("trials.csv")).unwrap();
    let written = pictures(&run);
    for name in written
        .iter()
        .map(String::as_str)
        .chain(["results.csv", "report.md"])
    {
        std::fs::rename(run.join(name), whole.join(name)).unwrap();
    }

    three_shards(&flags);
    let mut merge = flags.to_vec();
    merge.push("--merge");
    let shard = |i: usize| run.join("evaluation").join(format!("shard-{i}-of-3"));
    // A missing shard, other flags, a shard of another prepare, damaged records and rows
    // that are not the records' are refused, naming the file.
    let parked = run.join("evaluation").join("parked");
    std::fs::rename(shard(2), &parked).unwrap();
    fails_with(
        &merge,
        &["2 of 3 shards present", "shard-2-of-3/shard.json"],
    );
    std::fs::rename(&parked, shard(2)).unwrap();
    let mut other = merge.clone();
    other[3] = "3";
    fails_with(
        &other,
        &[
            "shard-0-of-3/shard.json",
            "--trials 2",
            "--trials 3",
            "the shards' flags",
        ],
    );
    let foreign = |json: &[u8]| {
        let mut m: serde_json::Value = serde_json::from_slice(json).unwrap();
        let crc = &mut m["units"][0]["inputs_crc32"];
        *crc = (crc.as_u64().unwrap() ^ 1).into();
        serde_json::to_vec_pretty(&m).unwrap()
    };
    with_changed(&shard(1).join("shard.json"), foreign, || {
        fails_with(
            &merge,
            &[
                "shard-1-of-3/shard.json",
                "belongs to another run",
                "generated trajectories",
            ],
        )
    });
    with_changed(
        &shard(1).join("records.bin"),
        |b| b[..b.len() / 2].to_vec(),
        || fails_with(&merge, &["shard-1-of-3/records.bin", "truncated"]),
    );
    // One row twice.
    let edit_row = |b: &[u8]| {
        let text = String::from_utf8_lossy(b);
        let first = text.lines().next().unwrap();
        format!("{first}\n{text}").into_bytes()
    };
    // (Shard 0 of 3 holds no trials of 2; shards 1 and 2 one each.)
    with_changed(&shard(2).join("trials.csv"), edit_row, || {
        fails_with(
            &merge,
            &["shard-2-of-3/trials.csv", "does not match records.bin"],
        )
    });

    run_ok(&merge);
    let unsharded = std::fs::read(whole.join("trials.csv")).unwrap();
    let merged = std::fs::read(&trials).unwrap();
    let text = String::from_utf8_lossy(&unsharded);
    // Every method of the tiny run on both balls, 2 trials, 3 executions.
    assert!(text.lines().count() > 1 + 2 * 2 * 3, "{text}");
    assert!(
        unsharded == merged,
        "trials.csv: {} vs {} bytes, contents differ",
        unsharded.len(),
        merged.len()
    );
    println!(
        "evaluation/trials.csv: {} rows, identical",
        text.lines().count() - 1
    );

    let read = |dir: &Path, name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    let (a, b) = (read(&whole, "results.csv"), read(&run, "results.csv"));
    assert_eq!(a.lines().count(), b.lines().count());
    assert_eq!(mask_results(&a), mask_results(&b), "results.csv differs");
    println!(
        "results.csv: {} rows, identical but for t_gen_s ({})",
        a.lines().count() - 1,
        if a == b { "equal too" } else { "differs" }
    );

    let (a, b) = (read(&whole, "report.md"), read(&run, "report.md"));
    assert!(
        a.contains("## Table I") && a.contains("## Failure reasons"),
        "{a}"
    );
    assert!(b.contains("sum of 3 shards' wall times"), "{b}");
    let (ma, mb) = (mask_report(&a), mask_report(&b));
    for (k, (x, y)) in ma.lines().zip(mb.lines()).enumerate() {
        assert_eq!(x, y, "report.md line {} differs", k + 1);
    }
    assert_eq!(
        ma.lines().count(),
        mb.lines().count(),
        "report.md lengths differ"
    );
    let timing = ma.lines().zip(a.lines()).filter(|(m, l)| m != l).count();
    println!(
        "report.md: {} lines, identical with the date and wall-clock figures of {timing} lines masked",
        a.lines().count()
    );

    assert_eq!(pictures(&run), written, "the merge wrote other pictures");
    for name in &written {
        let (x, y) = (
            std::fs::read(whole.join(name)).unwrap(),
            std::fs::read(run.join(name)).unwrap(),
        );
        assert!(
            x == y,
            "{name}: {} vs {} bytes, contents differ",
            x.len(),
            y.len()
        );
    }
    println!(
        "{} pictures identical: {}",
        written.len(),
        written.join(", ")
    );
    std::fs::remove_dir_all(&run).unwrap();
    std::fs::remove_dir_all(&whole).unwrap();
}
