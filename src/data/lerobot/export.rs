//! A robot dataset written as a LeRobot v3.0 dataset folder (no video).

use super::features::{features, FrameTable, ACTION, ENVIRONMENT_STATE, STATE, STATE_DIM};
use super::parquet_file::write_parquet;
use super::stats::FeatureStats;
use crate::data::Dataset;
use crate::error::{Error, Result};
use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
};
use arrow_schema::{DataType, Field, Schema};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The format version written to `info.json`.
pub const CODEBASE_VERSION: &str = "v3.0";
/// `robot_type` in `info.json`.
pub const ROBOT_TYPE: &str = "franka_panda_softhand";
/// Files per chunk folder (LeRobot's default).
pub const CHUNKS_SIZE: usize = 1000;
/// Largest data file, MB (LeRobot's default; an episode is never split across files).
pub const DATA_FILES_SIZE_IN_MB: usize = 100;
/// Largest video file, MB (LeRobot 0.4's default; no video is written).
pub const VIDEO_FILES_SIZE_IN_MB: usize = 500;
/// Template of the data files' paths.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// Uncompressed bytes of one frame's columns (4 x 22 float32 + 4 x int64), for the file size.
const FRAME_BYTES: usize = 4 * (2 * STATE_DIM + 3 + 1) + 8 * 4;

/// What an export wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct LeRobotExport {
    /// Episodes written.
    pub episodes: usize,
    /// Frames written.
    pub frames: usize,
    /// Frames per second.
    pub fps: u32,
    /// The tasks, by task index.
    pub tasks: Vec<String>,
    /// The files written, relative to the dataset folder.
    pub files: Vec<PathBuf>,
}

/// The natural-language task of an episode with `ball` (None: not recorded).
pub fn task_text(ball: Option<crate::task::Ball>) -> String {
    match ball {
        Some(b) => format!(
            "Toss the {} ball up and catch it with the same hand",
            b.name()
        ),
        None => "Toss the ball up and catch it with the same hand".to_string(),
    }
}

fn arrow_err(path: &Path) -> impl Fn(arrow_schema::ArrowError) -> Error + '_ {
    move |e| Error::format(path, format!("could not build the table: {e}"))
}

fn item_field(dt: DataType) -> Arc<Field> {
    Arc::new(Field::new_list_field(dt, true))
}

fn fixed_f32(
    values: &[f32],
    dim: usize,
) -> std::result::Result<ArrayRef, arrow_schema::ArrowError> {
    let a = FixedSizeListArray::try_new(
        item_field(DataType::Float32),
        dim as i32,
        Arc::new(Float32Array::from(values.to_vec())),
        None,
    )?;
    Ok(Arc::new(a))
}

/// `chunk-CCC/file-FFF` of the `n`-th file (0-based) with [`CHUNKS_SIZE`] files a chunk.
fn chunk_file(n: usize) -> (usize, usize) {
    (n / CHUNKS_SIZE, n % CHUNKS_SIZE)
}

fn chunk_path(prefix: &str, n: usize) -> PathBuf {
    let (c, f) = chunk_file(n);
    PathBuf::from(format!("{prefix}/chunk-{c:03}/file-{f:03}.parquet"))
}

/// The frames per second of a dataset with frame period `dt`, which must be 1 / an integer.
fn fps_of(dt: f64) -> Result<u32> {
    let fps = (1.0 / dt).round();
    if !((1.0..1e6).contains(&fps) && ((1.0 / dt) - fps).abs() < 1e-6) {
        return Err(Error::invalid(
            "LeRobot export",
            format!("dt = {dt} s is not 1 / a whole number of frames per second"),
        ));
    }
    Ok(fps as u32)
}

/// Writes `dataset` (robot trajectories) to the new folder `out` as a LeRobot v3.0 dataset
/// (layout in the module notes). The folder is built beside `out` and renamed into place
/// at the end, so `out` is either absent or complete; an existing non-empty `out` is
/// refused.
pub fn export_lerobot(dataset: &Dataset, out: &Path) -> Result<LeRobotExport> {
    if dataset.is_empty() {
        return Err(Error::invalid(
            "LeRobot export",
            "the dataset has no episodes",
        ));
    }
    let fps = fps_of(dataset.dt())?;
    if out.exists() {
        let empty_dir = out.is_dir()
            && std::fs::read_dir(out)
                .map_err(|e| Error::io(out, e))?
                .next()
                .is_none();
        if !empty_dir {
            return Err(Error::invalid(
                "LeRobot export",
                format!(
                    "{} exists and is not an empty folder; choose a new folder",
                    out.display()
                ),
            ));
        }
    }
    let name = out.file_name().ok_or_else(|| {
        Error::invalid(
            "LeRobot export",
            format!("{} has no folder name", out.display()),
        )
    })?;
    let staging = out.with_file_name(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
    }
    let result = write_folder(dataset, fps, &staging).and_then(|summary| {
        if out.exists() {
            std::fs::remove_dir(out).map_err(|e| Error::io(out, e))?;
        }
        std::fs::rename(&staging, out).map_err(|e| Error::io(out, e))?;
        Ok(summary)
    });
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    result
}

fn write_folder(dataset: &Dataset, fps: u32, root: &Path) -> Result<LeRobotExport> {
    let (tasks, task_of) = tasks_of(dataset);
    let table = FrameTable::from_dataset(dataset, fps, &task_of)?;
    let plan = FilePlan::new(dataset);
    let mut files = write_data_files(root, &table, &plan)?;
    files.push(write_episodes(root, &table, &plan, &tasks, &task_of)?);
    files.push(write_tasks(root, &tasks)?);
    files.push(write_stats(root, &table)?);
    files.push(write_info(root, dataset.len(), &table, tasks.len(), fps)?);
    Ok(LeRobotExport {
        episodes: dataset.len(),
        frames: table.len(),
        fps,
        tasks,
        files,
    })
}

/// The task texts in order of first appearance, and each episode's task index.
fn tasks_of(dataset: &Dataset) -> (Vec<String>, Vec<i64>) {
    let mut tasks: Vec<String> = Vec::new();
    let mut task_of = Vec::with_capacity(dataset.len());
    for info in dataset.info() {
        let text = task_text(info.task.as_ref().map(|t| t.ball).or(info.ball));
        let i = match tasks.iter().position(|t| *t == text) {
            Some(i) => i,
            None => {
                tasks.push(text);
                tasks.len() - 1
            }
        };
        task_of.push(i as i64);
    }
    (tasks, task_of)
}

/// Which data file each episode goes to (whole episodes, at most DATA_FILES_SIZE_IN_MB
/// per file) and its frames in the global frame index.
struct FilePlan {
    episode_file: Vec<usize>,
    ranges: Vec<std::ops::Range<usize>>,
    files: usize,
}

impl FilePlan {
    fn new(dataset: &Dataset) -> FilePlan {
        let cap_frames = (DATA_FILES_SIZE_IN_MB * 1024 * 1024 / FRAME_BYTES).max(1);
        let mut episode_file = Vec::with_capacity(dataset.len());
        let mut ranges = Vec::with_capacity(dataset.len());
        let (mut file, mut in_file, mut from) = (0usize, 0usize, 0usize);
        for traj in dataset.trajectories() {
            let n = traj.steps();
            if in_file > 0 && in_file + n > cap_frames {
                file += 1;
                in_file = 0;
            }
            episode_file.push(file);
            ranges.push(from..from + n);
            in_file += n;
            from += n;
        }
        FilePlan {
            episode_file,
            ranges,
            files: file + 1,
        }
    }
}

/// `data/chunk-*/file-*.parquet`: one row per frame, the episodes of each file in order.
fn write_data_files(root: &Path, table: &FrameTable, plan: &FilePlan) -> Result<Vec<PathBuf>> {
    let (ranges, episode_file) = (&plan.ranges, &plan.episode_file);
    let mut files = Vec::with_capacity(plan.files);
    let data_schema = Arc::new(Schema::new(vec![
        Field::new(
            STATE,
            DataType::FixedSizeList(item_field(DataType::Float32), STATE_DIM as i32),
            true,
        ),
        Field::new(
            ENVIRONMENT_STATE,
            DataType::FixedSizeList(item_field(DataType::Float32), 3),
            true,
        ),
        Field::new(
            ACTION,
            DataType::FixedSizeList(item_field(DataType::Float32), STATE_DIM as i32),
            true,
        ),
        Field::new("timestamp", DataType::Float32, true),
        Field::new("frame_index", DataType::Int64, true),
        Field::new("episode_index", DataType::Int64, true),
        Field::new("index", DataType::Int64, true),
        Field::new("task_index", DataType::Int64, true),
    ]));
    for f in 0..plan.files {
        let rel = chunk_path("data", f);
        let path = root.join(&rel);
        let err = arrow_err(&path);
        let mut batches = Vec::new();
        let in_this_file = ranges
            .iter()
            .enumerate()
            .filter(|(e, _)| episode_file[*e] == f)
            .map(|(_, r)| r);
        for r in in_this_file {
            let cols: Vec<ArrayRef> = vec![
                fixed_f32(
                    &table.state[r.start * STATE_DIM..r.end * STATE_DIM],
                    STATE_DIM,
                )
                .map_err(&err)?,
                fixed_f32(&table.environment_state[r.start * 3..r.end * 3], 3).map_err(&err)?,
                fixed_f32(
                    &table.action[r.start * STATE_DIM..r.end * STATE_DIM],
                    STATE_DIM,
                )
                .map_err(&err)?,
                Arc::new(Float32Array::from(table.timestamp[r.clone()].to_vec())),
                Arc::new(Int64Array::from(table.frame_index[r.clone()].to_vec())),
                Arc::new(Int64Array::from(table.episode_index[r.clone()].to_vec())),
                Arc::new(Int64Array::from(table.index[r.clone()].to_vec())),
                Arc::new(Int64Array::from(table.task_index[r.clone()].to_vec())),
            ];
            batches.push(RecordBatch::try_new(data_schema.clone(), cols).map_err(&err)?);
        }
        write_parquet(&path, data_schema.clone(), &batches, &[])?;
        files.push(rel);
    }

    Ok(files)
}

/// `meta/episodes/chunk-000/file-000.parquet`: one row per episode, with its own
/// statistics.
fn write_episodes(
    root: &Path,
    table: &FrameTable,
    plan: &FilePlan,
    tasks: &[String],
    task_of: &[i64],
) -> Result<PathBuf> {
    let (ranges, episode_file) = (&plan.ranges, &plan.episode_file);
    let mut episode_stats = Vec::with_capacity(ranges.len());
    for r in ranges {
        episode_stats.push(table.stats(r.clone())?);
    }
    let rel = chunk_path("meta/episodes", 0);
    let path = root.join(&rel);
    let err = arrow_err(&path);
    let mut fields = vec![
        Field::new("episode_index", DataType::Int64, true),
        Field::new("tasks", DataType::List(item_field(DataType::Utf8)), true),
        Field::new("length", DataType::Int64, true),
        Field::new("data/chunk_index", DataType::Int64, true),
        Field::new("data/file_index", DataType::Int64, true),
        Field::new("dataset_from_index", DataType::Int64, true),
        Field::new("dataset_to_index", DataType::Int64, true),
    ];
    let n = ranges.len();
    let ints = |f: &dyn Fn(usize) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from((0..n).map(f).collect::<Vec<_>>()))
    };
    let mut task_lists = ListBuilder::new(StringBuilder::new());
    for t in task_of {
        task_lists.values().append_value(&tasks[*t as usize]);
        task_lists.append(true);
    }
    let mut cols: Vec<ArrayRef> = vec![
        ints(&|e| e as i64),
        Arc::new(task_lists.finish()),
        ints(&|e| ranges[e].len() as i64),
        ints(&|e| chunk_file(episode_file[e]).0 as i64),
        ints(&|e| chunk_file(episode_file[e]).1 as i64),
        ints(&|e| ranges[e].start as i64),
        ints(&|e| ranges[e].end as i64),
    ];
    let stat_names: Vec<(&str, &str)> = episode_stats[0]
        .iter()
        .flat_map(|(feature, s)| {
            s.entries()
                .into_iter()
                .map(move |(stat, _)| (*feature, stat))
        })
        .collect();
    for (feature, stat) in &stat_names {
        let column = format!("stats/{feature}/{stat}");
        if *stat == "count" {
            fields.push(Field::new(
                &column,
                DataType::List(item_field(DataType::Int64)),
                true,
            ));
            let mut b = ListBuilder::new(Int64Builder::new());
            for s in &episode_stats {
                let st = find(s, feature);
                b.values().append_value(st.count as i64);
                b.append(true);
            }
            cols.push(Arc::new(b.finish()));
        } else {
            fields.push(Field::new(
                &column,
                DataType::List(item_field(DataType::Float64)),
                true,
            ));
            let mut b = ListBuilder::new(Float64Builder::new());
            for s in &episode_stats {
                let st = find(s, feature);
                let values = st
                    .entries()
                    .into_iter()
                    .find(|(name, _)| name == stat)
                    .map(|(_, v)| v)
                    .unwrap_or_default();
                b.values().append_slice(&values);
                b.append(true);
            }
            cols.push(Arc::new(b.finish()));
        }
    }
    fields.push(Field::new(
        "meta/episodes/chunk_index",
        DataType::Int64,
        true,
    ));
    fields.push(Field::new(
        "meta/episodes/file_index",
        DataType::Int64,
        true,
    ));
    cols.push(ints(&|_| 0));
    cols.push(ints(&|_| 0));
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), cols).map_err(&err)?;
    write_parquet(&path, schema, &[batch], &[])?;

    Ok(rel)
}

/// `meta/tasks.parquet`: task_index with the task text as the pandas index, as
/// LeRobot's `pandas.DataFrame.to_parquet` writes it.
fn write_tasks(root: &Path, tasks: &[String]) -> Result<PathBuf> {
    let rel = PathBuf::from("meta/tasks.parquet");
    let path = root.join(&rel);
    let schema = Arc::new(Schema::new(vec![
        Field::new("task_index", DataType::Int64, true),
        Field::new("task", DataType::Utf8, true),
    ]));
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![
            Arc::new(Int64Array::from(
                (0..tasks.len() as i64).collect::<Vec<_>>(),
            )),
            Arc::new(StringArray::from(tasks.to_vec())),
        ],
    )
    .map_err(arrow_err(&path))?;
    write_parquet(&path, schema, &[batch], &[("pandas", pandas_metadata())])?;

    Ok(rel)
}

/// `meta/stats.json`: the statistics of every feature over every frame.
fn write_stats(root: &Path, table: &FrameTable) -> Result<PathBuf> {
    let rel = PathBuf::from("meta/stats.json");
    let mut stats = serde_json::Map::new();
    for (feature, s) in table.stats(0..table.len())? {
        stats.insert(feature.to_string(), s.to_json());
    }
    write_json(&root.join(&rel), &serde_json::Value::Object(stats))?;

    Ok(rel)
}

/// `meta/info.json`: the format version, sizes, paths and feature descriptions.
fn write_info(
    root: &Path,
    n: usize,
    table: &FrameTable,
    total_tasks: usize,
    fps: u32,
) -> Result<PathBuf> {
    let rel = PathBuf::from("meta/info.json");
    let mut feature_map = serde_json::Map::new();
    for f in features() {
        feature_map.insert(f.key.to_string(), f.to_json());
    }
    let info = serde_json::json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": n,
        "total_frames": table.len(),
        "total_tasks": total_tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": format!("0:{n}")},
        "data_path": DATA_PATH,
        "video_path": null,
        "features": feature_map,
    });
    write_json(&root.join(&rel), &info)?;

    Ok(rel)
}

fn find<'a>(stats: &'a [(&'static str, FeatureStats)], feature: &str) -> &'a FeatureStats {
    // Every episode's list has the same features in the same order (FrameTable::stats).
    &stats
        .iter()
        .find(|(f, _)| *f == feature)
        .unwrap_or(&stats[0])
        .1
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::format(path, format!("could not encode JSON: {e}")))?;
    text.push('\n');
    crate::fsutil::write_atomic(path, text.as_bytes())
}

/// The `pandas` key-value metadata that makes `task` the index of the tasks table when
/// pandas reads it (pandas' documented Parquet metadata layout).
fn pandas_metadata() -> String {
    serde_json::json!({
        "index_columns": ["task"],
        "column_indexes": [{
            "name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}
        }],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "xembody", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    })
    .to_string()
}
