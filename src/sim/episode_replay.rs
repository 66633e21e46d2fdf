//! An episode as an MCAP that Foxglove's 3D panel and `ros2 bag play` + rviz2 show as the
//! robot moving: the robot description, TF for every link, joint states, the ball, the
//! commanded trajectory and the outcome.
//!
//! Layout (profile `ros2`, schema encoding `ros2msg`, message encoding `cdr`, zstd chunks,
//! written atomically). Frame `k` of the episode (`k` in `0..frames`, one per frame of the
//! executed trajectory, 50 Hz for the datasets' trajectories) is at log time
//! `REPLAY_START_NS + k * dt`; header stamps and publish times equal log times. Time
//! starts at 1 s, not 0, because ROS reads a zero stamp as "unset / latest".
//!
//! | topic | type | messages |
//! |---|---|---|
//! | `/robot_description` | `std_msgs/msg/String` | 1, at the start: the viewer URDF ([`crate::sim::display_urdf`]) |
//! | `/tf_static` | `tf2_msgs/msg/TFMessage` | 1, at the start: every fixed joint, parent link -> child link |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | one per frame: every moving joint at the executed (measured) angles |
//! | `/joint_states` | `sensor_msgs/msg/JointState` | one per frame: executed `panda_joint1..7`, commanded `synergy_1`, `synergy_2` |
//! | `/joint_states/commanded` | `sensor_msgs/msg/JointState` | one per frame: the command as executed (after the rate limiter or the catch planner) |
//! | `/ball/marker` | `visualization_msgs/msg/Marker` | one per frame: a SPHERE of the ball's diameter in `panda_link0`, ns `ball`, id 0 |
//! | `/ball/position` | `geometry_msgs/msg/PointStamped` | one per frame: the ball's centre in `panda_link0` |
//! | `/episode/outcome` | `std_msgs/msg/String` | 1, at the start: the outcome as JSON ([`outcome_json`]) |
//!
//! The three one-message topics carry rosbag2's `offered_qos_profiles` channel metadata
//! with durability transient-local (latched), so `ros2 bag play` republishes them to late
//! subscribers such as rviz2's RobotModel; the others are reliable and volatile.
//! After an abort the frames repeat the state at the abort, as in
//! [`EpisodeOutcome::executed`]. A metadata record `xembody.replay` gives `dt_s`,
//! `frames`, `start_ns`, `ball` and `success`.

use mcap::records::{MessageHeader, Metadata};
use std::collections::BTreeMap;
use std::path::Path;

use super::display_urdf::display_urdf;
use super::kinematic_tree::KinematicTree;
use super::{EpisodeOutcome, Panda};
use crate::data::channels::{ROBOT_BALL, ROBOT_DIM};
use crate::data::mcap::joint_states::robot_joint_names;
use crate::data::mcap::ros_msgs::{
    self, JointStateMsg, PointStampedMsg, RosTime, CDR, JOINT_STATE, POINT_STAMPED, ROS2MSG,
};
use crate::data::mcap::viz_msgs::{
    self, encode_string, encode_tf_message, MarkerMsg, TransformStampedMsg, MARKER, MARKER_ADD,
    MARKER_SPHERE, STRING, TF_MESSAGE,
};
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::task::Ball;

/// Log time of the first frame, ns (1 s: a zero stamp means "unset" to ROS).
pub const REPLAY_START_NS: u64 = 1_000_000_000;
/// Topic of the robot description.
pub const ROBOT_DESCRIPTION_TOPIC: &str = "/robot_description";
/// Topic of the moving joints' transforms.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the fixed joints' transforms.
pub const TF_STATIC_TOPIC: &str = "/tf_static";
/// Topic of the executed joint states.
pub const REPLAY_JOINT_TOPIC: &str = "/joint_states";
/// Topic of the commanded joint states.
pub const COMMANDED_TOPIC: &str = "/joint_states/commanded";
/// Topic of the ball's marker.
pub const BALL_MARKER_TOPIC: &str = "/ball/marker";
/// Topic of the ball's centre.
pub const REPLAY_BALL_TOPIC: &str = "/ball/position";
/// Topic of the outcome (JSON).
pub const OUTCOME_TOPIC: &str = "/episode/outcome";
/// The frame the ball and the robot's root are in.
pub const ROOT_FRAME: &str = "panda_link0";
/// Name of the replay's metadata record.
pub const REPLAY_RECORD: &str = "xembody.replay";

/// rosbag2's `offered_qos_profiles` for a publisher: reliable, transient-local (latched)
/// or volatile, infinite deadline and lease, liveliness automatic. History and depth are
/// written as rosbag2 records them (unknown, 0): the player chooses its own.
fn offered_qos(latched: bool) -> String {
    let durability = if latched { 1 } else { 2 };
    let inf = "    sec: 2147483647\n    nsec: 4294967295\n";
    format!(
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n  deadline:\n{inf}  lifespan:\n{inf}  liveliness: 1\n  liveliness_lease_duration:\n{inf}  avoid_ros_namespace_conventions: false"
    )
}

fn mcap_err(e: mcap::McapError) -> std::io::Error {
    std::io::Error::other(e)
}

/// The outcome as the JSON object of `/episode/outcome`: `success`, `failure` (null or
/// the reason's name), `aborted` (null or joint, limit, time_s, value, limit_value),
/// `ball`, `release_time_s`, `release_height_m`, `apex_above_release_m`, `catch_time_s`,
/// `catch_position_error_m`, `held_at_end`, `touched_table_or_floor`, `touched_arm`,
/// `peak_tracking_error_rad` (7), `peak_torque_fraction` (7), `sim_time_s`.
pub fn outcome_json(outcome: &EpisodeOutcome) -> serde_json::Value {
    let aborted = outcome.aborted.as_ref().map(|v| {
        serde_json::json!({
            "joint": format!("panda_joint{}", v.joint + 1),
            "limit": v.kind.name(),
            "time_s": v.start,
            "value": v.value,
            "limit_value": v.limit,
        })
    });
    serde_json::json!({
        "success": outcome.success,
        "failure": outcome.failure.map(|f| f.name()),
        "aborted": aborted,
        "ball": outcome.ball.name(),
        "release_time_s": outcome.release_time,
        "release_height_m": outcome.release_height,
        "apex_above_release_m": outcome.apex_above_release,
        "catch_time_s": outcome.catch_time,
        "catch_position_error_m": outcome.catch_position_error,
        "held_at_end": outcome.held_at_end,
        "touched_table_or_floor": outcome.touched_table_or_floor,
        "touched_arm": outcome.touched_arm,
        "peak_tracking_error_rad": outcome.peak_tracking_error,
        "peak_torque_fraction": outcome.peak_torque_fraction,
        "sim_time_s": outcome.sim_time,
    })
}

/// Colour of the ball's marker (r, g, b, a).
fn ball_color(ball: Ball) -> [f32; 4] {
    match ball {
        Ball::Light => [1.0, 0.45, 0.1, 1.0],
        Ball::Tennis => [0.8, 0.95, 0.2, 1.0],
    }
}

/// Checks that `executed` and `commanded` are robot trajectories of the same length and
/// frame period, and returns the period in whole nanoseconds.
fn frame_period_ns(executed: &Trajectory, commanded: &Trajectory, path: &Path) -> Result<u64> {
    let what = format!("episode replay {}", path.display());
    for (name, t) in [("executed", executed), ("commanded", commanded)] {
        if t.dim() != ROBOT_DIM || t.steps() == 0 {
            return Err(Error::invalid(
                &what,
                format!(
                    "the {name} trajectory has {} channels and {} frames; a robot trajectory has {ROBOT_DIM} channels",
                    t.dim(),
                    t.steps()
                ),
            ));
        }
    }
    if executed.steps() != commanded.steps() || executed.dt != commanded.dt {
        return Err(Error::invalid(
            &what,
            format!(
                "executed ({} frames, dt {} s) and commanded ({} frames, dt {} s) differ",
                executed.steps(),
                executed.dt,
                commanded.steps(),
                commanded.dt
            ),
        ));
    }
    let ns = (executed.dt * 1e9).round();
    if !(ns >= 1.0 && ns.is_finite() && (executed.dt * 1e9 - ns).abs() < 1e-3) {
        return Err(Error::invalid(
            &what,
            format!(
                "dt = {} s is not a whole number of nanoseconds",
                executed.dt
            ),
        ));
    }
    Ok(ns as u64)
}

/// Writes `outcome` (an episode of `panda`) to `path` as a replay MCAP (layout in the
/// module notes), atomically.
pub fn write_episode_replay(path: &Path, panda: &Panda, outcome: &EpisodeOutcome) -> Result<()> {
    let executed = &outcome.executed;
    let commanded = &outcome.commanded;
    let dt_ns = frame_period_ns(executed, commanded, path)?;
    let source = "the episode's URDF";
    let tree = KinematicTree::from_urdf_str(panda.urdf_text(), source)?;
    let description = display_urdf(panda.urdf_text(), source)?;
    let names: Vec<String> = robot_joint_names().iter().map(|s| s.to_string()).collect();
    let moving = moving_joints(&tree, &names, source)?;
    let start = RosTime::from_nanos(REPLAY_START_NS);
    let statics: Vec<TransformStampedMsg> = tree
        .joints()
        .iter()
        .enumerate()
        .filter(|(_, j)| !j.is_moving())
        .map(|(ji, _)| joint_transform(&tree, start, ji, 0.0))
        .collect();
    let outcome_text = outcome_json(outcome).to_string();
    let ball = outcome.ball;

    crate::fsutil::write_atomic_with(path, |file| {
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("xembody ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(&mut *file)
            .map_err(mcap_err)?;
        w.write_metadata(&Metadata {
            name: REPLAY_RECORD.to_string(),
            metadata: record_metadata(outcome),
        })
        .map_err(mcap_err)?;
        let ch = Channels::add(&mut w)?;
        let mut write = |channel_id: u16, sequence: u32, time: u64, data: &[u8]| {
            let h = MessageHeader {
                channel_id,
                sequence,
                log_time: time,
                publish_time: time,
            };
            w.write_to_known_channel(&h, data).map_err(mcap_err)
        };
        let t0 = REPLAY_START_NS;
        write(ch.description, 0, t0, &encode_string(&description))?;
        write(ch.tf_static, 0, t0, &encode_tf_message(&statics))?;
        write(ch.outcome, 0, t0, &encode_string(&outcome_text))?;
        let joint_state = |stamp: RosTime, frame: &[f32]| JointStateMsg {
            stamp,
            frame_id: String::new(),
            name: names.clone(),
            position: frame[..names.len()].iter().map(|&v| v as f64).collect(),
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        for k in 0..executed.steps() {
            let time = t0 + k as u64 * dt_ns;
            let stamp = RosTime::from_nanos(time);
            let seq = k as u32;
            let frame = executed.frame(k);
            let tf: Vec<TransformStampedMsg> = moving
                .iter()
                .map(|&(ji, c)| joint_transform(&tree, stamp, ji, frame[c] as f64))
                .collect();
            write(ch.tf, seq, time, &encode_tf_message(&tf))?;
            write(ch.joints, seq, time, &joint_state(stamp, frame).encode())?;
            let command = joint_state(stamp, commanded.frame(k));
            write(ch.commanded, seq, time, &command.encode())?;
            let b = &frame[ROBOT_BALL];
            let centre = [b[0] as f64, b[1] as f64, b[2] as f64];
            write(
                ch.marker,
                seq,
                time,
                &ball_marker(stamp, centre, ball).encode(),
            )?;
            let point = PointStampedMsg {
                stamp,
                frame_id: ROOT_FRAME.to_string(),
                point: centre,
            };
            write(ch.ball, seq, time, &point.encode())?;
        }
        w.finish().map_err(mcap_err)?;
        Ok(())
    })
}

/// (joint index in `tree`, column in the trajectory) of every moving joint, each of
/// which must be one of the trajectory's named joints.
fn moving_joints(
    tree: &KinematicTree,
    names: &[String],
    source: &str,
) -> Result<Vec<(usize, usize)>> {
    tree.joints()
        .iter()
        .enumerate()
        .filter(|(_, j)| j.is_moving())
        .map(|(ji, j)| {
            names
                .iter()
                .position(|n| *n == j.name)
                .map(|c| (ji, c))
                .ok_or_else(|| {
                    Error::Robot(format!(
                        "{source}: moving joint {} is not one of the trajectory's joints ({})",
                        j.name,
                        names.join(", ")
                    ))
                })
        })
        .collect()
}

/// The transform of joint `ji` of `tree` at angle (or offset) `q`, stamped.
fn joint_transform(tree: &KinematicTree, stamp: RosTime, ji: usize, q: f64) -> TransformStampedMsg {
    let j = &tree.joints()[ji];
    let p = j.transform(q);
    let t = p.translation.vector;
    let r = p.rotation.into_inner().coords; // (i, j, k, w)
    TransformStampedMsg {
        stamp,
        parent: j.parent.clone(),
        child: j.child.clone(),
        translation: [t.x, t.y, t.z],
        rotation: [r.x, r.y, r.z, r.w],
    }
}

/// The file's metadata record: frame period and count, start time, ball and success.
fn record_metadata(outcome: &EpisodeOutcome) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("dt_s".to_string(), outcome.executed.dt.to_string()),
        ("frames".to_string(), outcome.executed.steps().to_string()),
        ("start_ns".to_string(), REPLAY_START_NS.to_string()),
        ("ball".to_string(), outcome.ball.name().to_string()),
        ("success".to_string(), outcome.success.to_string()),
    ])
}

/// The ball as a sphere marker at `centre` in the root frame.
fn ball_marker(stamp: RosTime, centre: [f64; 3], ball: Ball) -> MarkerMsg {
    MarkerMsg {
        stamp,
        frame_id: ROOT_FRAME.to_string(),
        ns: "ball".to_string(),
        id: 0,
        kind: MARKER_SPHERE,
        action: MARKER_ADD,
        position: centre,
        orientation: [0.0, 0.0, 0.0, 1.0],
        scale: [2.0 * ball.radius(); 3],
        color: ball_color(ball),
        lifetime: RosTime::default(),
        frame_locked: false,
        text: String::new(),
    }
}

/// The replay's channel ids, each with its schema registered.
struct Channels {
    description: u16,
    tf_static: u16,
    outcome: u16,
    tf: u16,
    joints: u16,
    commanded: u16,
    marker: u16,
    ball: u16,
}

impl Channels {
    /// Registers the schemas and channels: the description, static transforms and
    /// outcome latched (Transient Local), the per-frame topics volatile.
    fn add<W: std::io::Write + std::io::Seek>(
        w: &mut mcap::Writer<W>,
    ) -> std::io::Result<Channels> {
        let latched = BTreeMap::from([("offered_qos_profiles".to_string(), offered_qos(true))]);
        let volatile = BTreeMap::from([("offered_qos_profiles".to_string(), offered_qos(false))]);
        let mut schema = |name: &str, text: String| {
            w.add_schema(name, ROS2MSG, text.as_bytes())
                .map_err(mcap_err)
        };
        let string = schema(STRING, viz_msgs::string_schema())?;
        let tf = schema(TF_MESSAGE, viz_msgs::tf_message_schema())?;
        let js = schema(JOINT_STATE, ros_msgs::joint_state_schema())?;
        let marker = schema(MARKER, viz_msgs::marker_schema())?;
        let point = schema(POINT_STAMPED, ros_msgs::point_stamped_schema())?;
        let mut channel = |schema: u16, topic: &str, qos: &BTreeMap<String, String>| {
            w.add_channel(schema, topic, CDR, qos).map_err(mcap_err)
        };
        Ok(Channels {
            description: channel(string, ROBOT_DESCRIPTION_TOPIC, &latched)?,
            tf_static: channel(tf, TF_STATIC_TOPIC, &latched)?,
            outcome: channel(string, OUTCOME_TOPIC, &latched)?,
            tf: channel(tf, TF_TOPIC, &volatile)?,
            joints: channel(js, REPLAY_JOINT_TOPIC, &volatile)?,
            commanded: channel(js, COMMANDED_TOPIC, &volatile)?,
            marker: channel(marker, BALL_MARKER_TOPIC, &volatile)?,
            ball: channel(point, REPLAY_BALL_TOPIC, &volatile)?,
        })
    }
}
