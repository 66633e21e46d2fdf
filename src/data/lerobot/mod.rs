//! Robot trajectories as a LeRobot dataset, format v3.0 (LeRobot 0.4 and later), without
//! video.
//!
//! Layout of the folder ([`export_lerobot`]):
//! - `meta/info.json`: `codebase_version` "v3.0", `robot_type`, `total_episodes`,
//!   `total_frames`, `total_tasks`, `chunks_size` (1000), `data_files_size_in_mb` (100),
//!   `video_files_size_in_mb`, `fps` (50 for this crate's datasets), `splits`
//!   (`{"train": "0:N"}`), `data_path`
//!   (`data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet`), `video_path` (null:
//!   no video), and `features` (dtype, shape, names; see [`features`]);
//! - `meta/stats.json`: per feature `min`, `max`, `mean`, `std`, `count`, `q01`, `q10`,
//!   `q50`, `q90`, `q99` over every frame ([`stats`]);
//! - `meta/tasks.parquet`: `task_index` (int64) and `task` (string, the pandas index);
//! - `meta/episodes/chunk-000/file-000.parquet`: per episode `episode_index`, `tasks`
//!   (list of strings), `length`, `data/chunk_index`, `data/file_index`,
//!   `dataset_from_index`, `dataset_to_index` (the episode's rows, end exclusive), its own
//!   statistics as `stats/<feature>/<stat>` (lists of float64, `count` int64), and
//!   `meta/episodes/chunk_index`, `meta/episodes/file_index`;
//! - `data/chunk-000/file-000.parquet` (more files when one would pass 100 MB; an episode
//!   is never split): one row per frame, one row group per episode, columns as in
//!   [`features::features`]; vectors are Arrow fixed-size lists of float32.
//!
//! Parquet is written uncompressed by arrow-rs with the Arrow schema embedded.

pub mod export;
pub mod features;
pub mod parquet_file;
pub mod stats;

pub use export::{export_lerobot, task_text, LeRobotExport, CODEBASE_VERSION, ROBOT_TYPE};
pub use features::{FrameTable, ACTION, ENVIRONMENT_STATE, STATE};
pub use stats::FeatureStats;
