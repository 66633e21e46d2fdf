//! The two ROS 2 message types xembody writes and reads: `sensor_msgs/msg/JointState` and
//! `geometry_msgs/msg/PointStamped`, with their `ros2msg` schema texts and CDR codecs.
//!
//! Schema texts follow rosbag2: the message definition, then each dependency after a line
//! of 80 `=` and a line `MSG: pkg/Name`. Field lists are those of the ROS 2 interfaces;
//! the comment lines are ours.

use super::cdr::{CdrReader, CdrResult, CdrWriter};

/// Schema name of a joint state message.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
/// Schema name of a stamped point.
pub const POINT_STAMPED: &str = "geometry_msgs/msg/PointStamped";
/// Schema encoding of ROS 2 message definitions.
pub const ROS2MSG: &str = "ros2msg";
/// Message encoding of ROS 2 messages.
pub const CDR: &str = "cdr";

pub(super) const SEPARATOR: &str =
    "================================================================================";

pub(super) const HEADER_MSG: &str =
    "# Time of the data and the coordinate frame it is expressed in.
builtin_interfaces/Time stamp
string frame_id
";

pub(super) const TIME_MSG: &str = "# Seconds and nanoseconds since the epoch.
int32 sec
uint32 nanosec
";

const JOINT_STATE_MSG: &str =
    "# State of a set of named joints: position (rad or m), velocity, effort.
# Arrays are empty for quantities that are not reported.
std_msgs/Header header

string[] name
float64[] position
float64[] velocity
float64[] effort
";

const POINT_STAMPED_MSG: &str = "# A point with a time stamp and a coordinate frame.
std_msgs/Header header
geometry_msgs/Point point
";

pub(super) const POINT_MSG: &str = "# Position in free space, m.
float64 x
float64 y
float64 z
";

/// `main` followed by each dependency after a separator line and `MSG: name`.
pub(super) fn with_dependencies(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, text) in deps {
        s.push_str(SEPARATOR);
        s.push_str("\nMSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(text);
    }
    s
}

/// The `ros2msg` schema text of `sensor_msgs/msg/JointState`, dependencies included.
pub fn joint_state_schema() -> String {
    with_dependencies(
        JOINT_STATE_MSG,
        &[
            ("std_msgs/Header", HEADER_MSG),
            ("builtin_interfaces/Time", TIME_MSG),
        ],
    )
}

/// The `ros2msg` schema text of `geometry_msgs/msg/PointStamped`, dependencies included.
pub fn point_stamped_schema() -> String {
    with_dependencies(
        POINT_STAMPED_MSG,
        &[
            ("std_msgs/Header", HEADER_MSG),
            ("builtin_interfaces/Time", TIME_MSG),
            ("geometry_msgs/Point", POINT_MSG),
        ],
    )
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct RosTime {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, in [0, 1e9).
    pub nanosec: u32,
}

impl RosTime {
    /// The time `ns` nanoseconds after the epoch (seconds saturate at i32::MAX).
    pub fn from_nanos(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch (negative seconds clamp to 0).
    pub fn as_nanos(&self) -> u64 {
        self.sec.max(0) as u64 * 1_000_000_000 + self.nanosec as u64
    }
}

/// A `sensor_msgs/msg/JointState` message.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointStateMsg {
    /// `header.stamp`.
    pub stamp: RosTime,
    /// `header.frame_id` (usually empty for joint states).
    pub frame_id: String,
    /// Joint names.
    pub name: Vec<String>,
    /// Joint positions (rad for revolute joints), parallel to `name` or empty.
    pub position: Vec<f64>,
    /// Joint velocities, parallel to `name` or empty.
    pub velocity: Vec<f64>,
    /// Joint efforts, parallel to `name` or empty.
    pub effort: Vec<f64>,
}

impl JointStateMsg {
    /// Decodes a CDR payload (bytes after the last field are ignored).
    pub fn decode(payload: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            stamp: RosTime {
                sec: r.i32("header.stamp.sec")?,
                nanosec: r.u32("header.stamp.nanosec")?,
            },
            frame_id: r.string("header.frame_id")?,
            name: r.string_sequence("name")?,
            position: r.f64_sequence("position")?,
            velocity: r.f64_sequence("velocity")?,
            effort: r.f64_sequence("effort")?,
        })
    }

    /// Encodes as a little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
        w.string_sequence(&self.name);
        w.f64_sequence(self.position.iter().copied());
        w.f64_sequence(self.velocity.iter().copied());
        w.f64_sequence(self.effort.iter().copied());
        w.finish()
    }
}

/// A `geometry_msgs/msg/PointStamped` message.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointStampedMsg {
    /// `header.stamp`.
    pub stamp: RosTime,
    /// `header.frame_id`: the frame the point is expressed in.
    pub frame_id: String,
    /// x, y, z in m.
    pub point: [f64; 3],
}

impl PointStampedMsg {
    /// Decodes a CDR payload (bytes after the last field are ignored).
    pub fn decode(payload: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            stamp: RosTime {
                sec: r.i32("header.stamp.sec")?,
                nanosec: r.u32("header.stamp.nanosec")?,
            },
            frame_id: r.string("header.frame_id")?,
            point: [r.f64("point.x")?, r.f64("point.y")?, r.f64("point.z")?],
        })
    }

    /// Encodes as a little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
        for c in self.point {
            w.f64(c);
        }
        w.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::mcap::cdr::CdrError;

    /// The same message as serde structs, encoded by the independent `cdr` crate.
    #[derive(serde::Serialize)]
    struct Time {
        sec: i32,
        nanosec: u32,
    }
    #[derive(serde::Serialize)]
    struct JointState {
        stamp: Time,
        frame_id: String,
        name: Vec<String>,
        position: Vec<f64>,
        velocity: Vec<f64>,
        effort: Vec<f64>,
    }
    #[derive(serde::Serialize)]
    struct PointStamped {
        stamp: Time,
        frame_id: String,
        point: [f64; 3],
    }

    #[test]
    fn encoding_matches_the_cdr_crate_byte_for_byte() {
        for (velocity, effort) in [
            (vec![], vec![]),
            (vec![0.5, -0.25, 2.0], vec![]),
            (vec![], vec![1.0, 2.0, 3.0]),
        ] {
            let msg = JointStateMsg {
                stamp: RosTime {
                    sec: 12,
                    nanosec: 345,
                },
                frame_id: "base".into(),
                name: vec!["j1".into(), "joint_two".into(), "x".into()],
                position: vec![0.1, -1.5, 3.25],
                velocity: velocity.clone(),
                effort: effort.clone(),
            };
            let theirs = cdr::serialize::<_, _, cdr::CdrLe>(
                &JointState {
                    stamp: Time {
                        sec: 12,
                        nanosec: 345,
                    },
                    frame_id: "base".into(),
                    name: msg.name.clone(),
                    position: msg.position.clone(),
                    velocity,
                    effort,
                },
                cdr::Infinite,
            )
            .unwrap();
            assert_eq!(msg.encode(), theirs);
            assert_eq!(JointStateMsg::decode(&theirs).unwrap(), msg);
        }
        let p = PointStampedMsg {
            stamp: RosTime { sec: 1, nanosec: 2 },
            frame_id: "panda_link0".into(),
            point: [0.5, -0.1, 1.25],
        };
        let theirs = cdr::serialize::<_, _, cdr::CdrLe>(
            &PointStamped {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "panda_link0".into(),
                point: p.point,
            },
            cdr::Infinite,
        )
        .unwrap();
        assert_eq!(p.encode(), theirs);
        assert_eq!(PointStampedMsg::decode(&theirs).unwrap(), p);
    }

    #[test]
    fn truncated_and_foreign_payloads_are_errors() {
        let msg = JointStateMsg {
            name: vec!["a".into()],
            position: vec![1.0],
            ..Default::default()
        };
        let bytes = msg.encode();
        let err = JointStateMsg::decode(&bytes[..bytes.len() - 10]).unwrap_err();
        assert!(
            matches!(&err, CdrError::Oversized { what, .. } if what.contains("position")),
            "{err}"
        );
        let mut xcdr2 = bytes.clone();
        xcdr2[1] = 0x07;
        assert_eq!(
            JointStateMsg::decode(&xcdr2).unwrap_err(),
            CdrError::Encapsulation(0x00, 0x07)
        );
        // A huge bogus count is refused before allocating.
        let mut w = CdrWriter::new();
        w.i32(0);
        w.u32(0);
        w.string("");
        w.u32(u32::MAX);
        let err = JointStateMsg::decode(&w.finish()).unwrap_err();
        assert!(
            matches!(err, CdrError::Oversized { count, .. } if count == u32::MAX as usize),
            "{err}"
        );
        assert!(err.to_string().contains("does not fit"), "{err}");
    }

    #[test]
    fn schema_text_lists_dependencies_as_rosbag2_does() {
        let s = joint_state_schema();
        assert!(s.starts_with("# State of a set"));
        assert!(s.contains(&format!("\n{SEPARATOR}\nMSG: std_msgs/Header\n")));
        assert!(s.contains(&format!("\n{SEPARATOR}\nMSG: builtin_interfaces/Time\n")));
        assert!(point_stamped_schema().contains("MSG: geometry_msgs/Point\n"));
        assert_eq!(RosTime::from_nanos(3_000_000_020).as_nanos(), 3_000_000_020);
    }
}
