//! Reading `sensor_msgs/msg/JointState` from rosbag2 recordings and mapping the joints
//! onto the robot channels.

use std::path::Path;

use super::ros_msgs::{JointStateMsg, CDR, JOINT_STATE};
use super::source::{ChannelInfo, McapSource};
use crate::data::channels::{ROBOT_CHANNELS, ROBOT_JOINTS, ROBOT_SYNERGIES};
use crate::error::Result;

/// Number of joint-like robot channels carried by a JointState: 7 arm joints, 2 synergies.
pub const ROBOT_JOINT_COUNT: usize = ROBOT_SYNERGIES.end;

/// Joint names a JointState must carry for the robot channels, in channel order:
/// `panda_joint1..7`, then the hand's synergies `synergy_1`, `synergy_2` published as two
/// extra joints (position = synergy value: closure in [0, 1], manipulation in [-1, 1]),
/// the way ROS drivers of synergy-driven hands report the synergy as a joint.
pub fn robot_joint_names() -> [&'static str; ROBOT_JOINT_COUNT] {
    let mut names = [""; ROBOT_JOINT_COUNT];
    names.copy_from_slice(&ROBOT_CHANNELS[ROBOT_JOINTS.start..ROBOT_SYNERGIES.end]);
    names
}

/// Picks the JointState channel to read: the one named `topic`, or the only one.
fn select_channel<'a>(
    source: &McapSource,
    channels: impl Iterator<Item = &'a ChannelInfo>,
    topic: Option<&str>,
) -> Result<ChannelInfo> {
    let all: Vec<&ChannelInfo> = channels.collect();
    let listing = || {
        all.iter()
            .map(|c| c.describe())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let chosen = match topic {
        Some(t) => {
            let c = all.iter().find(|c| c.topic == t).ok_or_else(|| {
                source.error(format!(
                    "topic {t} is not in the file; topics: {}",
                    listing()
                ))
            })?;
            if c.message_encoding != CDR {
                return Err(source.error(format!(
                    "topic {t}: unsupported message encoding `{}` (JointState is read from `cdr`)",
                    c.message_encoding
                )));
            }
            if c.schema_name != JOINT_STATE {
                let schema = if c.schema_name.is_empty() {
                    "no schema"
                } else {
                    &c.schema_name
                };
                return Err(
                    source.error(format!("topic {t}: schema is {schema}, not {JOINT_STATE}"))
                );
            }
            *c
        }
        None => {
            let js: Vec<&&ChannelInfo> = all
                .iter()
                .filter(|c| c.schema_name == JOINT_STATE)
                .collect();
            match js.as_slice() {
                [] => {
                    return Err(source.error(format!(
                        "no {JOINT_STATE} topic in the file; topics: {}",
                        listing()
                    )))
                }
                [one] => {
                    if one.message_encoding != CDR {
                        return Err(source.error(format!(
                            "topic {}: unsupported message encoding `{}` (JointState is read from `cdr`)",
                            one.topic, one.message_encoding
                        )));
                    }
                    **one
                }
                several => {
                    let names: Vec<&str> = several.iter().map(|c| c.topic.as_str()).collect();
                    return Err(source.error(format!(
                        "{} {JOINT_STATE} topics ({}); name the one to read",
                        several.len(),
                        names.join(", ")
                    )));
                }
            }
        }
    };
    Ok(chosen.clone())
}

/// All JointState messages of one topic of an MCAP recording (rosbag2), in file order.
///
/// With `topic` `None` the file must hold exactly one JointState topic; with several the
/// error lists them. Chunks may be zstd- or lz4-compressed; empty `velocity` / `effort`
/// arrays and bytes after the CDR payload are accepted. Values are returned as recorded
/// (NaN included: some drivers publish NaN for unmeasured efforts); the robot loader
/// checks the positions it uses.
pub fn read_joint_states(path: &Path, topic: Option<&str>) -> Result<Vec<JointStateMsg>> {
    Ok(read_selected(path, topic)?.1)
}

/// The chosen JointState topic's name and its messages.
fn read_selected(path: &Path, topic: Option<&str>) -> Result<(String, Vec<JointStateMsg>)> {
    let source = McapSource::open(path)?;
    let channels = source.channels()?;
    let channel = select_channel(&source, channels.values(), topic)?;
    let mut out = Vec::new();
    source.for_each_message(|c, _, data| {
        if c.id != channel.id {
            return Ok(());
        }
        let msg = JointStateMsg::decode(data)
            .map_err(|e| source.error(format!("topic {}: message {}: {e}", c.topic, out.len())))?;
        check_lengths(&msg)
            .map_err(|r| source.error(format!("topic {}: message {}: {r}", c.topic, out.len())))?;
        out.push(msg);
        Ok(())
    })?;
    Ok((channel.topic, out))
}

fn check_lengths(msg: &JointStateMsg) -> std::result::Result<(), String> {
    let n = msg.name.len();
    for (what, len) in [
        ("position", msg.position.len()),
        ("velocity", msg.velocity.len()),
        ("effort", msg.effort.len()),
    ] {
        if len != 0 && len != n {
            return Err(format!("{n} joint names but {len} {what} values"));
        }
    }
    Ok(())
}

/// Joint positions of a recording mapped onto the robot's joint channels.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotJointTrack {
    /// `header.stamp` of each sample, ns since the epoch.
    pub stamps_ns: Vec<u64>,
    /// Positions in channel order (`panda_joint1..7`, `synergy_1`, `synergy_2`).
    pub positions: Vec<[f64; ROBOT_JOINT_COUNT]>,
}

/// Maps JointState messages onto the robot's joint channels by joint name (any order,
/// extra joints ignored). `source` and `topic` name the origin in errors: a missing joint,
/// a message without positions, or a non-finite position.
pub fn robot_joint_track(
    messages: &[JointStateMsg],
    source: &str,
    topic: &str,
) -> Result<RobotJointTrack> {
    let want = robot_joint_names();
    let mut track = RobotJointTrack {
        stamps_ns: Vec::new(),
        positions: Vec::new(),
    };
    let fail =
        |reason: String| crate::error::Error::format(source, format!("topic {topic}: {reason}"));
    for (i, msg) in messages.iter().enumerate() {
        let mut row = [0.0; ROBOT_JOINT_COUNT];
        let mut missing = Vec::new();
        for (slot, name) in row.iter_mut().zip(want) {
            match msg.name.iter().position(|n| n == name) {
                Some(k) => {
                    let v = *msg.position.get(k).ok_or_else(|| {
                        fail(format!(
                            "message {i}: joint {name} has no position ({} positions)",
                            msg.position.len()
                        ))
                    })?;
                    if !v.is_finite() {
                        return Err(fail(format!("message {i}: joint {name} position is {v}")));
                    }
                    *slot = v;
                }
                None => missing.push(name),
            }
        }
        if !missing.is_empty() {
            return Err(fail(format!(
                "message {i}: joints missing: {} (message has: {})",
                missing.join(", "),
                msg.name.join(", ")
            )));
        }
        track.stamps_ns.push(msg.stamp.as_nanos());
        track.positions.push(row);
    }
    Ok(track)
}

/// [`read_joint_states`] then [`robot_joint_track`]: a recording's robot joint positions.
pub fn read_robot_joints(path: &Path, topic: Option<&str>) -> Result<RobotJointTrack> {
    let (topic, messages) = read_selected(path, topic)?;
    robot_joint_track(&messages, &path.display().to_string(), &topic)
}
