//! Datasets as MCAP files: one episode per trajectory, metadata records for the dataset
//! and for each episode.
//!
//! Layout:
//! - Robot datasets (profile `ros2`): `/joint_states` as `sensor_msgs/msg/JointState`
//!   (names `panda_joint1..7`, `synergy_1`, `synergy_2`; velocity and effort empty) and
//!   `/ball/position` as `geometry_msgs/msg/PointStamped` in frame `panda_link0`, schema
//!   encoding `ros2msg`, message encoding `cdr`: what rosbag2 and Foxglove read.
//! - Human datasets (no profile: the ROS profile requires CDR): `/human/frame` JSON
//!   messages with a JSON Schema ([`super::human_json`]).
//! - Episode `p` (position in the dataset) starts at log time `p * stride` with frame `k`
//!   at `start + k * dt`; the stride leaves at least a second between episodes, so each
//!   is a separate stretch on a timeline. Header stamps equal log times.
//! - Metadata record `xembody.dataset`: format version, embodiment, `dt` (s), steps,
//!   episode count, stride (ns), channel names. One `xembody.episode` record per episode:
//!   position, start (ns), item index, seed, success, ball, task parameters (SI units).
//!   Floats are written as their shortest round-trip decimal, so they read back exactly.
//! - zstd chunks; the file is written atomically.

use mcap::records::{MessageHeader, Metadata};
use std::collections::BTreeMap;
use std::path::Path;

use super::human_json::{self, HUMAN_FRAME, JSON, JSONSCHEMA};
use super::joint_states::{robot_joint_names, ROBOT_JOINT_COUNT};
use super::ros_msgs::{
    self, JointStateMsg, PointStampedMsg, RosTime, CDR, JOINT_STATE, POINT_STAMPED, ROS2MSG,
};
use super::source::{ChannelInfo, McapSource};
use crate::data::channels::{Embodiment, ROBOT_BALL, ROBOT_DIM, STEPS};
use crate::data::dataset::{Dataset, ItemInfo};
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};
use crate::task::panda_limits::{Q_MAX, Q_MIN};
use crate::task::Ball;
use crate::task::TaskParams;
use crate::task::DOF;

/// Topic of the robot joint states.
pub const JOINT_TOPIC: &str = "/joint_states";
/// Topic of the ball position in robot datasets.
pub const BALL_TOPIC: &str = "/ball/position";
/// Topic of the human frames.
pub const HUMAN_TOPIC: &str = "/human/frame";
/// Frame the robot dataset's ball position is expressed in (the Panda's base).
pub const BALL_FRAME: &str = "panda_link0";
/// Name of the dataset-level metadata record.
pub const DATASET_RECORD: &str = "xembody.dataset";
/// Name of the per-episode metadata records.
pub const EPISODE_RECORD: &str = "xembody.episode";
/// Version of this layout, written to and checked in `xembody.dataset`.
pub const FORMAT_VERSION: &str = "1";

const NS_PER_S: f64 = 1e9;

/// Frame period in whole nanoseconds; the layout needs `dt` to be one.
fn dt_nanos(dt: f64) -> Result<u64> {
    let ns = (dt * NS_PER_S).round();
    if !(ns >= 1.0 && (dt * NS_PER_S - ns).abs() < 1e-3) {
        return Err(Error::invalid(
            "write_dataset",
            format!("dt = {dt} s is not a whole number of nanoseconds"),
        ));
    }
    Ok(ns as u64)
}

/// Time between episode starts: the episode length rounded up to whole seconds, plus one.
fn stride_nanos(dt_ns: u64) -> u64 {
    let len = dt_ns * STEPS as u64;
    (len.div_ceil(1_000_000_000) + 1) * 1_000_000_000
}

fn mcap_err(e: mcap::McapError) -> std::io::Error {
    std::io::Error::other(e)
}

fn episode_metadata(position: usize, start_ns: u64, info: &ItemInfo) -> Metadata {
    let mut m = BTreeMap::new();
    m.insert("position".to_string(), position.to_string());
    m.insert("start_ns".to_string(), start_ns.to_string());
    m.insert("index".to_string(), info.index.to_string());
    m.insert("success".to_string(), info.success.to_string());
    if let Some(seed) = info.seed {
        m.insert("seed".to_string(), seed.to_string());
    }
    if let Some(ball) = info.ball {
        m.insert("ball".to_string(), ball.name().to_string());
    }
    if let Some(t) = &info.task {
        m.insert("task_ball".to_string(), t.ball.name().to_string());
        m.insert(
            "release_speed_m_per_s".to_string(),
            t.release_speed.to_string(),
        );
        m.insert("release_lift_m".to_string(), t.release_lift.to_string());
        m.insert("lateral_offset_m".to_string(), t.lateral_offset.to_string());
        m.insert("release_phase".to_string(), t.release_phase.to_string());
    }
    Metadata {
        name: EPISODE_RECORD.to_string(),
        metadata: m,
    }
}

/// Writes `dataset` to `path` as MCAP (layout in the module doc), atomically.
pub fn write_dataset(path: &Path, dataset: &Dataset) -> Result<()> {
    let dt_ns = dt_nanos(dataset.dt())?;
    let stride = stride_nanos(dt_ns);
    let embodiment = dataset.embodiment();
    crate::fsutil::write_atomic_with(path, |file| {
        let profile = match embodiment {
            Embodiment::Robot => "ros2",
            Embodiment::Human => "",
        };
        let mut w = mcap::WriteOptions::new()
            .profile(profile)
            .library(concat!("xembody ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(&mut *file)
            .map_err(mcap_err)?;
        let mut header = BTreeMap::new();
        header.insert("format".to_string(), "xembody-dataset".to_string());
        header.insert("version".to_string(), FORMAT_VERSION.to_string());
        header.insert("embodiment".to_string(), embodiment.name().to_string());
        header.insert("dt_s".to_string(), dataset.dt().to_string());
        header.insert("steps".to_string(), STEPS.to_string());
        header.insert("episodes".to_string(), dataset.len().to_string());
        header.insert("episode_stride_ns".to_string(), stride.to_string());
        header.insert("channels".to_string(), embodiment.channels().join(","));
        w.write_metadata(&Metadata {
            name: DATASET_RECORD.to_string(),
            metadata: header,
        })
        .map_err(mcap_err)?;
        for (p, info) in dataset.info().iter().enumerate() {
            w.write_metadata(&episode_metadata(p, p as u64 * stride, info))
                .map_err(mcap_err)?;
        }
        let none = BTreeMap::new();
        match embodiment {
            Embodiment::Robot => {
                let js = w
                    .add_schema(
                        JOINT_STATE,
                        ROS2MSG,
                        ros_msgs::joint_state_schema().as_bytes(),
                    )
                    .map_err(mcap_err)?;
                let ps = w
                    .add_schema(
                        POINT_STAMPED,
                        ROS2MSG,
                        ros_msgs::point_stamped_schema().as_bytes(),
                    )
                    .map_err(mcap_err)?;
                let joints = w
                    .add_channel(js, JOINT_TOPIC, CDR, &none)
                    .map_err(mcap_err)?;
                let ball = w
                    .add_channel(ps, BALL_TOPIC, CDR, &none)
                    .map_err(mcap_err)?;
                let names: Vec<String> =
                    robot_joint_names().iter().map(|s| s.to_string()).collect();
                let mut seq = 0u32;
                for (p, t) in dataset.trajectories().iter().enumerate() {
                    for k in 0..STEPS {
                        let time = p as u64 * stride + k as u64 * dt_ns;
                        let frame = t.frame(k);
                        let js = JointStateMsg {
                            stamp: RosTime::from_nanos(time),
                            frame_id: String::new(),
                            name: names.clone(),
                            position: frame[..ROBOT_JOINT_COUNT]
                                .iter()
                                .map(|&v| v as f64)
                                .collect(),
                            velocity: Vec::new(),
                            effort: Vec::new(),
                        };
                        let b = &frame[ROBOT_BALL];
                        let ps = PointStampedMsg {
                            stamp: js.stamp,
                            frame_id: BALL_FRAME.to_string(),
                            point: [b[0] as f64, b[1] as f64, b[2] as f64],
                        };
                        for (channel_id, data) in [(joints, js.encode()), (ball, ps.encode())] {
                            let h = MessageHeader {
                                channel_id,
                                sequence: seq,
                                log_time: time,
                                publish_time: time,
                            };
                            w.write_to_known_channel(&h, &data).map_err(mcap_err)?;
                        }
                        seq = seq.wrapping_add(1);
                    }
                }
            }
            Embodiment::Human => {
                let schema = w
                    .add_schema(
                        HUMAN_FRAME,
                        JSONSCHEMA,
                        human_json::human_frame_schema().as_bytes(),
                    )
                    .map_err(mcap_err)?;
                let channel = w
                    .add_channel(schema, HUMAN_TOPIC, JSON, &none)
                    .map_err(mcap_err)?;
                let mut buf = Vec::with_capacity(1024);
                let mut seq = 0u32;
                for (p, t) in dataset.trajectories().iter().enumerate() {
                    for k in 0..STEPS {
                        let time = p as u64 * stride + k as u64 * dt_ns;
                        buf.clear();
                        human_json::encode_frame(t.frame(k), &mut buf)?;
                        let h = MessageHeader {
                            channel_id: channel,
                            sequence: seq,
                            log_time: time,
                            publish_time: time,
                        };
                        w.write_to_known_channel(&h, &buf).map_err(mcap_err)?;
                        seq = seq.wrapping_add(1);
                    }
                }
            }
        }
        w.finish().map_err(mcap_err)?;
        Ok(())
    })
}

/// Looks up a metadata value, with an error naming the record and key.
fn field<'a>(source: &McapSource, m: &'a Metadata, key: &str) -> Result<&'a str> {
    m.metadata
        .get(key)
        .map(String::as_str)
        .ok_or_else(|| source.error(format!("metadata record {} has no `{key}`", m.name)))
}

fn parse<T: std::str::FromStr>(source: &McapSource, m: &Metadata, key: &str) -> Result<T> {
    let text = field(source, m, key)?;
    text.parse().map_err(|_| {
        source.error(format!(
            "metadata record {}: `{key}` = `{text}` is not valid",
            m.name
        ))
    })
}

fn parse_ball(source: &McapSource, name: &str) -> Result<Ball> {
    Ball::ALL
        .into_iter()
        .find(|b| b.name() == name)
        .ok_or_else(|| source.error(format!("unknown ball `{name}` in episode metadata")))
}

/// How far outside the Panda's joint limits (`sim::limits::Q_MIN`/`Q_MAX`) a stored joint
/// angle may lie, rad. A decoder's output may overshoot a limit (and abort there when
/// executed); half a radian beyond is no Panda posture, but damage or another robot's file.
pub const JOINT_LIMIT_MARGIN: f64 = 0.5;

/// Checks that a task read from a file is finite and physically meaningful: release speed
/// in (0, 10] m/s, lift and sideways offset within 1 m, release phase in (0, 1).
fn check_task(source: &McapSource, position: usize, t: &TaskParams) -> Result<()> {
    let ok = t.release_speed > 0.0
        && t.release_speed <= 10.0
        && t.release_lift.abs() <= 1.0
        && t.lateral_offset.abs() <= 1.0
        && t.release_phase > 0.0
        && t.release_phase < 1.0;
    if !ok {
        return Err(source.error(format!(
            "episode {position}: task {t:?} is outside the plausible ranges (release speed in (0, 10] m/s, lift and lateral offset within 1 m, release phase in (0, 1))"
        )));
    }
    Ok(())
}

/// One episode's metadata and the buffer its frames are read into.
struct Episode {
    start_ns: u64,
    info: ItemInfo,
    values: Vec<f32>,
    /// Which (frame, topic) pairs have arrived: topic 0 = joints / human frame, 1 = ball.
    filled: Vec<[bool; 2]>,
}

fn read_episode(source: &McapSource, m: &Metadata, dim: usize) -> Result<(usize, Episode)> {
    let position: usize = parse(source, m, "position")?;
    let seed = match m.metadata.get("seed") {
        Some(_) => Some(parse(source, m, "seed")?),
        None => None,
    };
    let ball = match m.metadata.get("ball") {
        Some(b) => Some(parse_ball(source, b)?),
        None => None,
    };
    let task = match m.metadata.get("task_ball") {
        Some(b) => Some(TaskParams {
            ball: parse_ball(source, b)?,
            release_speed: parse(source, m, "release_speed_m_per_s")?,
            release_lift: parse(source, m, "release_lift_m")?,
            lateral_offset: parse(source, m, "lateral_offset_m")?,
            release_phase: parse(source, m, "release_phase")?,
        }),
        None => None,
    };
    if let Some(t) = &task {
        check_task(source, position, t)?;
    }
    let info = ItemInfo {
        index: parse(source, m, "index")?,
        seed,
        task,
        success: parse(source, m, "success")?,
        ball,
    };
    let episode = Episode {
        start_ns: parse(source, m, "start_ns")?,
        info,
        values: vec![0.0; STEPS * dim],
        filled: vec![[false; 2]; STEPS],
    };
    Ok((position, episode))
}

/// Reads a dataset written by [`write_dataset`], bit-exactly.
///
/// Every episode must have every frame on every topic of its embodiment; a missing,
/// duplicated or misplaced message, a wrong schema or a non-finite value is an error
/// naming the file, the topic and the episode.
pub fn read_dataset(path: &Path) -> Result<Dataset> {
    read_dataset_from(McapSource::open(path)?)
}

/// [`read_dataset`] of a file that must hold `embodiment`'s trajectories: the other
/// embodiment's file (a robot dataset given where human demonstrations are expected) is
/// an error naming the file and `role` (the flag or input it was given as).
pub fn read_dataset_of(path: &Path, embodiment: Embodiment, role: &str) -> Result<Dataset> {
    let set = read_dataset(path)?;
    if set.embodiment() != embodiment {
        return Err(Error::format(
            path,
            format!(
                "holds {} trajectories; {role} needs a {} dataset",
                set.embodiment().name(),
                embodiment.name()
            ),
        ));
    }
    Ok(set)
}

/// [`read_dataset`] of a file's bytes already in memory; `path` names them in errors.
pub fn read_dataset_bytes(path: &Path, bytes: Vec<u8>) -> Result<Dataset> {
    read_dataset_from(McapSource::from_bytes(path, bytes)?)
}

fn read_dataset_from(source: McapSource) -> Result<Dataset> {
    let metadata = source.metadata()?;
    let header = metadata.iter().find(|m| m.name == DATASET_RECORD).ok_or_else(|| {
        source.error(format!(
            "not an xembody dataset (no {DATASET_RECORD} metadata record); for rosbag2 recordings use read_joint_states"
        ))
    })?;
    let version = field(&source, header, "version")?;
    if version != FORMAT_VERSION {
        return Err(source.error(format!(
            "dataset format version {version}, this build reads {FORMAT_VERSION}"
        )));
    }
    let embodiment = match field(&source, header, "embodiment")? {
        "robot" => Embodiment::Robot,
        "human" => Embodiment::Human,
        other => return Err(source.error(format!("unknown embodiment `{other}`"))),
    };
    let channels = field(&source, header, "channels")?;
    if channels != embodiment.channels().join(",") {
        return Err(source.error(format!(
            "channel layout `{channels}` differs from this build's {} channels",
            embodiment.name()
        )));
    }
    let dim = embodiment.dim();
    let dt: f64 = parse(&source, header, "dt_s")?;
    let dt_ns = dt_nanos(dt)
        .map_err(|_| source.error(format!("dt_s = {dt} is not a whole number of nanoseconds")))?;
    let steps: usize = parse(&source, header, "steps")?;
    if steps != STEPS {
        return Err(source.error(format!(
            "episodes have {steps} steps, datasets hold {STEPS}"
        )));
    }
    let count: usize = parse(&source, header, "episodes")?;
    // The count is checked against the records the file holds before anything of that
    // size is allocated.
    let described = metadata.iter().filter(|m| m.name == EPISODE_RECORD).count();
    if count != described {
        return Err(source.error(format!(
            "the header declares {count} episodes but the file describes {described}"
        )));
    }
    let mut slots: Vec<Option<Episode>> = (0..count).map(|_| None).collect();
    for m in metadata.iter().filter(|m| m.name == EPISODE_RECORD) {
        let (p, e) = read_episode(&source, m, dim)?;
        match slots.get_mut(p) {
            Some(slot @ None) => *slot = Some(e),
            Some(Some(_)) => return Err(source.error(format!("episode {p} is described twice"))),
            None => {
                return Err(source.error(format!(
                    "episode position {p} is beyond the {count} episodes declared"
                )))
            }
        }
    }
    let mut episodes: Vec<Episode> = Vec::with_capacity(count);
    for (p, slot) in slots.into_iter().enumerate() {
        episodes.push(slot.ok_or_else(|| {
            source.error(format!(
                "episode {p} has no {EPISODE_RECORD} metadata record"
            ))
        })?);
    }
    if episodes.windows(2).any(|w| w[1].start_ns <= w[0].start_ns) {
        return Err(source.error("episode start times are not increasing"));
    }
    let topics: &[&str] = match embodiment {
        Embodiment::Robot => &[JOINT_TOPIC, BALL_TOPIC],
        Embodiment::Human => &[HUMAN_TOPIC],
    };
    let joint_names = robot_joint_names();
    source.for_each_message(|channel, log_time, data| {
        let Some(slot) = topics.iter().position(|t| *t == channel.topic) else {
            return Ok(());
        };
        check_channel(&source, channel, embodiment)?;
        let fail = |reason: String| source.error(format!("topic {}: {reason}", channel.topic));
        let e = episodes.partition_point(|e| e.start_ns <= log_time);
        let offset = e.checked_sub(1).map(|e| log_time - episodes[e].start_ns);
        let frame = match offset {
            Some(o) if o % dt_ns == 0 && ((o / dt_ns) as usize) < STEPS => (o / dt_ns) as usize,
            _ => {
                return Err(fail(format!(
                    "message at {log_time} ns lies in no episode's frame times"
                )))
            }
        };
        let ep = &mut episodes[e - 1];
        if ep.filled[frame][slot] {
            return Err(fail(format!(
                "episode {}: frame {frame} appears twice",
                e - 1
            )));
        }
        ep.filled[frame][slot] = true;
        let row = &mut ep.values[frame * dim..(frame + 1) * dim];
        match (embodiment, slot) {
            (Embodiment::Robot, 0) => {
                let msg = JointStateMsg::decode(data)
                    .map_err(|r| fail(format!("episode {}, frame {frame}: {r}", e - 1)))?;
                if let Some(d) = msg
                    .name
                    .iter()
                    .enumerate()
                    .find(|(i, n)| msg.name[..*i].contains(n))
                {
                    return Err(fail(format!(
                        "episode {}, frame {frame}: joint {} is listed twice",
                        e - 1,
                        d.1
                    )));
                }
                for (c, name) in joint_names.iter().enumerate() {
                    let k = msg.name.iter().position(|n| n == name).ok_or_else(|| {
                        fail(format!(
                            "episode {}, frame {frame}: joint {name} missing",
                            e - 1
                        ))
                    })?;
                    let v = *msg.position.get(k).ok_or_else(|| {
                        fail(format!(
                            "episode {}, frame {frame}: joint {name} has no position",
                            e - 1
                        ))
                    })?;
                    if c < DOF {
                        let (lo, hi) = (Q_MIN[c], Q_MAX[c]);
                        let m = JOINT_LIMIT_MARGIN;
                        if !(lo - m..=hi + m).contains(&v) {
                            return Err(fail(format!(
                                "episode {}, frame {frame}: joint {name} = {v} rad is more than {m} rad outside its limits [{lo}, {hi}]",
                                e - 1
                            )));
                        }
                    }
                    row[c] = v as f32;
                }
            }
            (Embodiment::Robot, _) => {
                let msg = PointStampedMsg::decode(data)
                    .map_err(|r| fail(format!("episode {}, frame {frame}: {r}", e - 1)))?;
                if msg.frame_id != BALL_FRAME {
                    return Err(fail(format!(
                        "episode {}, frame {frame}: the ball is in frame `{}`, expected `{BALL_FRAME}`",
                        e - 1,
                        msg.frame_id
                    )));
                }
                for (c, v) in ROBOT_BALL.zip(msg.point) {
                    row[c] = v as f32;
                }
            }
            (Embodiment::Human, _) => {
                let values = human_json::decode_frame(data)
                    .map_err(|r| fail(format!("episode {}, frame {frame}: {r}", e - 1)))?;
                row.copy_from_slice(&values);
            }
        }
        Ok(())
    })?;
    let mut trajectories = Vec::with_capacity(count);
    let mut info = Vec::with_capacity(count);
    for (p, ep) in episodes.into_iter().enumerate() {
        for (slot, topic) in topics.iter().enumerate() {
            if let Some(k) = ep.filled.iter().position(|f| !f[slot]) {
                return Err(source.error(format!(
                    "topic {topic}: episode {p} has no message for frame {k}"
                )));
            }
        }
        let t = Trajectory::new(embodiment, dt, ep.values)
            .map_err(|e| source.error(format!("episode {p}: {e}")))?;
        trajectories.push(t);
        info.push(ep.info);
    }
    Dataset::new(trajectories, info).map_err(|e| source.error(e.to_string()))
}

/// Checks that a dataset topic carries the schema and encoding the layout says.
fn check_channel(source: &McapSource, c: &ChannelInfo, embodiment: Embodiment) -> Result<()> {
    let (schema, encoding) = match (embodiment, c.topic.as_str()) {
        (Embodiment::Robot, JOINT_TOPIC) => (JOINT_STATE, CDR),
        (Embodiment::Robot, _) => (POINT_STAMPED, CDR),
        (Embodiment::Human, _) => (HUMAN_FRAME, JSON),
    };
    if c.message_encoding != encoding {
        return Err(source.error(format!(
            "topic {}: unsupported message encoding `{}` (expected `{encoding}`)",
            c.topic, c.message_encoding
        )));
    }
    if c.schema_name != schema {
        return Err(source.error(format!(
            "topic {}: schema is `{}`, expected {schema}",
            c.topic, c.schema_name
        )));
    }
    Ok(())
}

// A robot frame is the JointState's joints followed by the ball's xyz.
const _: () = assert!(ROBOT_DIM == ROBOT_JOINT_COUNT + 3 && ROBOT_BALL.start == ROBOT_JOINT_COUNT);
