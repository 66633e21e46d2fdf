//! What a frame of the LeRobot export holds: the features, their dtypes, shapes and names,
//! and the frame table built from a robot dataset.
//!
//! For frame `t` of an episode (the datasets' 50 Hz frames):
//! - `observation.state` (float32, 9): the arm's 7 joint angles `panda_joint1..7` (rad)
//!   and the hand's synergies `synergy_1` (closure, 0-1) and `synergy_2` (-1-1) at `t`;
//! - `observation.environment_state` (float32, 3): the ball's centre `ball_x`, `ball_y`,
//!   `ball_z` in `panda_link0` (m) at `t`;
//! - `action` (float32, 9): the position command, i.e. the 7 joints and 2 synergies of
//!   frame `t + 1` (the target the controller tracks over the next 20 ms). The last frame's
//!   action is its own state: the arm holds it, as the simulator does after the trajectory;
//! - `timestamp` (float32, s): `frame_index / fps`; `frame_index`, `episode_index`, `index`
//!   (the frame's position in the whole dataset), `task_index` (int64).

use super::stats::FeatureStats;
use crate::data::channels::{Embodiment, ROBOT_BALL, ROBOT_DIM};
use crate::data::mcap::robot_joint_names;
use crate::data::Dataset;
use crate::error::{Error, Result};

/// Key of the robot state feature.
pub const STATE: &str = "observation.state";
/// Key of the ball feature.
pub const ENVIRONMENT_STATE: &str = "observation.environment_state";
/// Key of the action feature.
pub const ACTION: &str = "action";
/// Width of the state and of the action: 7 joints and 2 synergies.
pub const STATE_DIM: usize = 9;

/// One entry of `info.json`'s `features`.
#[derive(Clone, Debug, PartialEq)]
pub struct Feature {
    /// The column's name.
    pub key: &'static str,
    /// `float32` or `int64`.
    pub dtype: &'static str,
    /// Shape of one frame's value.
    pub shape: Vec<usize>,
    /// Names of the dimensions (None for the scalar bookkeeping columns).
    pub names: Option<Vec<String>>,
}

/// The features of the export, in column order.
pub fn features() -> Vec<Feature> {
    let joints: Vec<String> = robot_joint_names().iter().map(|s| s.to_string()).collect();
    let scalar = |key, dtype| Feature {
        key,
        dtype,
        shape: vec![1],
        names: None,
    };
    vec![
        Feature {
            key: STATE,
            dtype: "float32",
            shape: vec![STATE_DIM],
            names: Some(joints.clone()),
        },
        Feature {
            key: ENVIRONMENT_STATE,
            dtype: "float32",
            shape: vec![3],
            names: Some(vec!["ball_x".into(), "ball_y".into(), "ball_z".into()]),
        },
        Feature {
            key: ACTION,
            dtype: "float32",
            shape: vec![STATE_DIM],
            names: Some(joints),
        },
        scalar("timestamp", "float32"),
        scalar("frame_index", "int64"),
        scalar("episode_index", "int64"),
        scalar("index", "int64"),
        scalar("task_index", "int64"),
    ]
}

impl Feature {
    /// The `info.json` entry: dtype, shape, names.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "dtype": self.dtype,
            "shape": self.shape,
            "names": self.names,
        })
    }
}

/// Every frame of a dataset as the export's columns (frame after frame, episode after
/// episode).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameTable {
    /// `observation.state`, 9 per frame.
    pub state: Vec<f32>,
    /// `observation.environment_state`, 3 per frame.
    pub environment_state: Vec<f32>,
    /// `action`, 9 per frame.
    pub action: Vec<f32>,
    /// `timestamp`, s.
    pub timestamp: Vec<f32>,
    /// `frame_index`.
    pub frame_index: Vec<i64>,
    /// `episode_index`.
    pub episode_index: Vec<i64>,
    /// `index`.
    pub index: Vec<i64>,
    /// `task_index`.
    pub task_index: Vec<i64>,
}

impl FrameTable {
    /// The frames of `dataset` (a robot dataset at `fps` frames per second), episode `e`
    /// with task `task_of[e]`.
    pub fn from_dataset(dataset: &Dataset, fps: u32, task_of: &[i64]) -> Result<Self> {
        if dataset.embodiment() != Embodiment::Robot {
            return Err(Error::invalid(
                "LeRobot export",
                "the dataset is a human dataset; the export takes robot trajectories",
            ));
        }
        let mut t = FrameTable::default();
        let mut index = 0i64;
        for (e, traj) in dataset.trajectories().iter().enumerate() {
            let steps = traj.steps();
            for k in 0..steps {
                let frame = traj.frame(k);
                let next = traj.frame((k + 1).min(steps - 1));
                debug_assert_eq!(frame.len(), ROBOT_DIM);
                t.state.extend_from_slice(&frame[..STATE_DIM]);
                t.environment_state.extend_from_slice(&frame[ROBOT_BALL]);
                t.action.extend_from_slice(&next[..STATE_DIM]);
                t.timestamp.push((k as f64 / fps as f64) as f32);
                t.frame_index.push(k as i64);
                t.episode_index.push(e as i64);
                t.index.push(index);
                t.task_index.push(task_of.get(e).copied().unwrap_or(0));
                index += 1;
            }
        }
        Ok(t)
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.timestamp.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.timestamp.is_empty()
    }

    /// The statistics of every feature over frames `range`, in [`features`] order.
    pub fn stats(
        &self,
        range: std::ops::Range<usize>,
    ) -> Result<Vec<(&'static str, FeatureStats)>> {
        let f32s = |v: &[f32], dim: usize| -> Vec<f64> {
            v[range.start * dim..range.end * dim]
                .iter()
                .map(|&x| x as f64)
                .collect()
        };
        let i64s = |v: &[i64]| -> Vec<f64> { v[range.clone()].iter().map(|&x| x as f64).collect() };
        Ok(vec![
            (
                STATE,
                FeatureStats::of(&f32s(&self.state, STATE_DIM), STATE_DIM, STATE)?,
            ),
            (
                ENVIRONMENT_STATE,
                FeatureStats::of(&f32s(&self.environment_state, 3), 3, ENVIRONMENT_STATE)?,
            ),
            (
                ACTION,
                FeatureStats::of(&f32s(&self.action, STATE_DIM), STATE_DIM, ACTION)?,
            ),
            (
                "timestamp",
                FeatureStats::of(&f32s(&self.timestamp, 1), 1, "timestamp")?,
            ),
            (
                "frame_index",
                FeatureStats::of(&i64s(&self.frame_index), 1, "frame_index")?,
            ),
            (
                "episode_index",
                FeatureStats::of(&i64s(&self.episode_index), 1, "episode_index")?,
            ),
            ("index", FeatureStats::of(&i64s(&self.index), 1, "index")?),
            (
                "task_index",
                FeatureStats::of(&i64s(&self.task_index), 1, "task_index")?,
            ),
        ])
    }
}
