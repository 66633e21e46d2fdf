//! The LeRobot v3.0 export (`data::lerobot`): the Parquet files read back with the parquet
//! crate to the exact f32 values, and the metadata (info.json totals, stats.json, the
//! episodes and tasks tables) matches the data, computed independently here.

use arrow_array::{Array, FixedSizeListArray, Float32Array, Int64Array, ListArray, StringArray};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::path::Path;
use xembody::data::channels::{Embodiment, DT, STEPS};
use xembody::data::dataset::{Dataset, ItemInfo};
use xembody::data::lerobot::export_lerobot;
use xembody::data::{TaskParams, Trajectory};
use xembody::rng::Rng;
use xembody::sim::{expert, Ball, Panda};

fn robot_dataset() -> Dataset {
    let panda = Panda::load().unwrap();
    let mut trajs = Vec::new();
    let mut infos = Vec::new();
    for (i, ball) in [Ball::Tennis, Ball::Light, Ball::Tennis]
        .into_iter()
        .enumerate()
    {
        let task = TaskParams::sample(&mut Rng::new(10 + i as u64), ball);
        trajs.push(expert::plan(&panda, &task).unwrap().trajectory);
        infos.push(ItemInfo::generated(i as u64, 7, task, true));
    }
    Dataset::new(trajs, infos).unwrap()
}

/// Every row of a Parquet file, as one record batch per row group.
fn read(
    path: &Path,
) -> (
    Vec<arrow_array::RecordBatch>,
    parquet::file::metadata::ParquetMetaData,
) {
    let file = std::fs::File::open(path).unwrap();
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let meta = builder.metadata().as_ref().clone();
    let batches = builder
        .with_batch_size(1 << 20)
        .build()
        .unwrap()
        .map(|b| b.unwrap())
        .collect();
    (batches, meta)
}

fn f32_rows(batch: &arrow_array::RecordBatch, name: &str, dim: i32) -> Vec<f32> {
    let col = batch.column_by_name(name).unwrap();
    assert_eq!(
        col.data_type(),
        &DataType::FixedSizeList(
            std::sync::Arc::new(arrow_schema::Field::new_list_field(DataType::Float32, true)),
            dim
        ),
        "{name}"
    );
    let list = col.as_any().downcast_ref::<FixedSizeListArray>().unwrap();
    let values = list
        .values()
        .as_any()
        .downcast_ref::<Float32Array>()
        .unwrap();
    values.values().to_vec()
}

fn i64s(batch: &arrow_array::RecordBatch, name: &str) -> Vec<i64> {
    let c = batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"));
    c.as_any()
        .downcast_ref::<Int64Array>()
        .unwrap()
        .values()
        .to_vec()
}

fn f64_list(batch: &arrow_array::RecordBatch, name: &str, row: usize) -> Vec<f64> {
    let c = batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"));
    let l = c.as_any().downcast_ref::<ListArray>().unwrap().value(row);
    l.as_any()
        .downcast_ref::<arrow_array::Float64Array>()
        .unwrap()
        .values()
        .to_vec()
}

/// min, max, mean, std (population) per dimension, computed here.
fn stats(values: &[f64], dim: usize) -> Vec<[f64; 4]> {
    let n = (values.len() / dim) as f64;
    (0..dim)
        .map(|d| {
            let col: Vec<f64> = values.iter().skip(d).step_by(dim).copied().collect();
            let mean = col.iter().sum::<f64>() / n;
            let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            let min = col.iter().copied().fold(f64::INFINITY, f64::min);
            let max = col.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            [min, max, mean, var.sqrt()]
        })
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn the_export_reads_back_exactly_and_its_metadata_matches_the_data() {
    let dataset = robot_dataset();
    let dir = std::env::temp_dir().join(format!("xembody-lerobot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.join("panda_toss");
    let summary = export_lerobot(&dataset, &out).unwrap();
    let n = 3 * STEPS;
    assert_eq!((summary.episodes, summary.frames, summary.fps), (3, n, 50));
    for f in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }

    // Data: one row group per episode, values bit-exact.
    let (batches, meta) = read(&out.join("data/chunk-000/file-000.parquet"));
    assert_eq!(meta.num_row_groups(), 3);
    assert_eq!(meta.file_metadata().num_rows(), n as i64);
    let (mut state, mut env, mut action, mut ts) = (vec![], vec![], vec![], vec![]);
    let (mut frame_index, mut episode_index, mut index, mut task_index) =
        (vec![], vec![], vec![], vec![]);
    for b in &batches {
        state.extend(f32_rows(b, "observation.state", 9));
        env.extend(f32_rows(b, "observation.environment_state", 3));
        action.extend(f32_rows(b, "action", 9));
        let t = b.column_by_name("timestamp").unwrap();
        ts.extend(
            t.as_any()
                .downcast_ref::<Float32Array>()
                .unwrap()
                .values()
                .iter()
                .copied(),
        );
        frame_index.extend(i64s(b, "frame_index"));
        episode_index.extend(i64s(b, "episode_index"));
        index.extend(i64s(b, "index"));
        task_index.extend(i64s(b, "task_index"));
    }
    assert_eq!(state.len(), n * 9);
    for (e, traj) in dataset.trajectories().iter().enumerate() {
        for k in 0..STEPS {
            let row = e * STEPS + k;
            let frame = traj.frame(k);
            let next = traj.frame((k + 1).min(STEPS - 1));
            for c in 0..9 {
                assert_eq!(
                    state[row * 9 + c].to_bits(),
                    frame[c].to_bits(),
                    "state e{e} k{k} c{c}"
                );
                assert_eq!(
                    action[row * 9 + c].to_bits(),
                    next[c].to_bits(),
                    "action e{e} k{k} c{c}"
                );
            }
            for c in 0..3 {
                assert_eq!(env[row * 3 + c].to_bits(), frame[9 + c].to_bits());
            }
            assert_eq!(ts[row], (k as f64 * 0.02) as f32);
            assert_eq!(
                (frame_index[row], episode_index[row], index[row]),
                (k as i64, e as i64, row as i64)
            );
        }
    }
    // Tasks: tennis, light, tennis -> 0, 1, 0.
    for (row, t) in task_index.iter().enumerate() {
        assert_eq!(*t, [0, 1, 0][row / STEPS]);
    }

    // info.json.
    let info: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_episodes"], 3);
    assert_eq!(info["total_frames"], n);
    assert_eq!(info["total_tasks"], 2);
    assert_eq!(info["fps"], 50);
    assert_eq!(info["chunks_size"], 1000);
    assert_eq!(info["splits"]["train"], "0:3");
    assert_eq!(
        info["data_path"],
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    );
    assert!(info["video_path"].is_null());
    assert_eq!(info["robot_type"], "franka_panda_softhand");
    let features = info["features"].as_object().unwrap();
    assert_eq!(features.len(), 8);
    assert_eq!(
        features["observation.state"]["shape"],
        serde_json::json!([9])
    );
    assert_eq!(features["observation.state"]["dtype"], "float32");
    assert_eq!(features["observation.state"]["names"][0], "panda_joint1");
    assert_eq!(features["observation.state"]["names"][8], "synergy_2");
    assert_eq!(features["action"]["shape"], serde_json::json!([9]));
    assert_eq!(features["index"]["dtype"], "int64");
    assert_eq!(features["timestamp"]["shape"], serde_json::json!([1]));
    // Every data column is a feature and every feature a column.
    let schema = batches[0].schema();
    let columns: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    let mut keys: Vec<&str> = features.keys().map(|k| k.as_str()).collect();
    let mut cols = columns.clone();
    keys.sort();
    cols.sort();
    assert_eq!(keys, cols);

    // stats.json, against statistics computed here from what was read back.
    let st: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/stats.json")).unwrap()).unwrap();
    let as_f64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let ints = |v: &[i64]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    for (name, values, dim) in [
        ("observation.state", as_f64(&state), 9),
        ("observation.environment_state", as_f64(&env), 3),
        ("action", as_f64(&action), 9),
        ("timestamp", as_f64(&ts), 1),
        ("frame_index", ints(&frame_index), 1),
        ("index", ints(&index), 1),
        ("task_index", ints(&task_index), 1),
    ] {
        let mine = stats(&values, dim);
        for (d, m) in mine.iter().enumerate() {
            for (k, key) in ["min", "max", "mean", "std"].iter().enumerate() {
                let theirs = st[name][key][d].as_f64().unwrap();
                assert!(
                    close(theirs, m[k]),
                    "{name} {key}[{d}]: {theirs} vs {}",
                    m[k]
                );
            }
        }
        assert_eq!(st[name]["count"], serde_json::json!([n]));
        assert_eq!(st[name]["q50"].as_array().unwrap().len(), dim);
    }
    assert_eq!(st["index"]["max"][0], (n - 1) as f64);

    // meta/episodes: ranges, lengths, tasks and each episode's own statistics.
    let (eps, _) = read(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    let e = &eps[0];
    assert_eq!(e.num_rows(), 3);
    assert_eq!(i64s(e, "episode_index"), [0, 1, 2]);
    assert_eq!(i64s(e, "length"), [STEPS as i64; 3]);
    let s = STEPS as i64;
    assert_eq!(i64s(e, "dataset_from_index"), [0, s, 2 * s]);
    assert_eq!(i64s(e, "dataset_to_index"), [s, 2 * s, 3 * s]);
    assert_eq!(i64s(e, "data/chunk_index"), [0; 3]);
    assert_eq!(i64s(e, "data/file_index"), [0; 3]);
    assert_eq!(i64s(e, "meta/episodes/chunk_index"), [0; 3]);
    let tasks = e
        .column_by_name("tasks")
        .unwrap()
        .as_any()
        .downcast_ref::<ListArray>()
        .unwrap();
    let t1 = tasks.value(1);
    let t1 = t1.as_any().downcast_ref::<StringArray>().unwrap();
    assert_eq!(
        t1.value(0),
        "Toss the light ball up and catch it with the same hand"
    );
    for ep in 0..3 {
        let rows = ep * STEPS..(ep + 1) * STEPS;
        let mine = stats(&as_f64(&state[rows.start * 9..rows.end * 9]), 9);
        let mean = f64_list(e, "stats/observation.state/mean", ep);
        let max = f64_list(e, "stats/observation.state/max", ep);
        for d in 0..9 {
            assert!(
                close(mean[d], mine[d][2]) && close(max[d], mine[d][1]),
                "episode {ep} dim {d}"
            );
        }
    }

    // meta/tasks.parquet, with `task` as the pandas index.
    let (tb, tmeta) = read(&out.join("meta/tasks.parquet"));
    let texts = tb[0]
        .column_by_name("task")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    assert_eq!(
        texts.value(0),
        "Toss the tennis ball up and catch it with the same hand"
    );
    assert_eq!(i64s(&tb[0], "task_index"), [0, 1]);
    let kv = tmeta.file_metadata().key_value_metadata().unwrap();
    let pandas = kv
        .iter()
        .find(|k| k.key == "pandas")
        .unwrap()
        .value
        .clone()
        .unwrap();
    let pandas: serde_json::Value = serde_json::from_str(&pandas).unwrap();
    assert_eq!(pandas["index_columns"], serde_json::json!(["task"]));

    // Refusals: an existing non-empty folder, a human dataset; nothing left behind.
    let err = export_lerobot(&dataset, &out).unwrap_err().to_string();
    assert!(
        err.contains("panda_toss") && err.contains("not an empty folder"),
        "{err}"
    );
    let human = Trajectory::new(
        Embodiment::Human,
        DT,
        vec![0.0; STEPS * Embodiment::Human.dim()],
    )
    .unwrap();
    let hd = Dataset::new(
        vec![human],
        vec![ItemInfo::generated(
            0,
            1,
            TaskParams::sample(&mut Rng::new(1), Ball::Light),
            true,
        )],
    )
    .unwrap();
    let err = export_lerobot(&hd, &dir.join("human"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("human dataset"), "{err}");
    assert!(!dir.join("human").exists());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}
