//! JointState recordings written here the way rosbag2 writes them (hand-built CDR, lz4 and
//! zstd chunks, empty velocity/effort, trailing bytes, several JointState topics), read
//! back and mapped onto the robot channels.

use std::collections::BTreeMap;
use std::path::PathBuf;
use xembody::data::mcap::{
    read_joint_states, read_robot_joints, robot_joint_names, robot_joint_track, RosTime,
};

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!(
        "xembody-joint-states-{}-{name}",
        std::process::id()
    ))
}

/// Little-endian CDR built by hand: `pad` aligns the body (after the 4-byte header).
struct Bytes(Vec<u8>);

impl Bytes {
    fn new() -> Self {
        Bytes(vec![0x00, 0x01, 0x00, 0x00])
    }
    fn pad(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.pad(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for x in v {
            self.pad(8);
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
}

fn joint_state(
    sec: i32,
    nanosec: u32,
    frame: &str,
    names: &[&str],
    pos: &[f64],
    vel: &[f64],
    trailing: &[u8],
) -> Vec<u8> {
    let mut b = Bytes::new();
    b.u32(sec as u32);
    b.u32(nanosec);
    b.string(frame);
    b.u32(names.len() as u32);
    for n in names {
        b.string(n);
    }
    b.f64s(pos);
    b.f64s(vel);
    b.f64s(&[]);
    b.0.extend_from_slice(trailing);
    b.0
}

#[test]
fn hand_built_cdr_has_the_documented_layout() {
    // stamp 7 s 9 ns, frame_id "base", name ["a"], position [1.5], velocity [], effort []
    let bytes = joint_state(7, 9, "base", &["a"], &[1.5], &[], &[]);
    let want: Vec<u8> = [
        &[0x00, 0x01, 0x00, 0x00][..], // encapsulation: CDR little endian
        &[7, 0, 0, 0, 9, 0, 0, 0],     // body 0..8: sec, nanosec
        &[5, 0, 0, 0, b'b', b'a', b's', b'e', 0], // 8..17: frame_id, length with NUL
        &[0, 0, 0],                    // 17..20: pad to 4
        &[1, 0, 0, 0, 2, 0, 0, 0, b'a', 0, 0, 0], // 20..32: one name "a" + NUL, pad
        &[1, 0, 0, 0, 0, 0, 0, 0],     // 32..40: one position, pad to 8
        &1.5f64.to_le_bytes(),         // 40..48
        &[0, 0, 0, 0, 0, 0, 0, 0],     // velocity, effort: empty, no padding
    ]
    .concat();
    assert_eq!(bytes, want);
    let msg = xembody::data::mcap::JointStateMsg::decode(&want).unwrap();
    assert_eq!(
        (msg.stamp, msg.frame_id.as_str(), msg.position[0]),
        (RosTime { sec: 7, nanosec: 9 }, "base", 1.5)
    );
}

const SHUFFLED: [&str; 10] = [
    "synergy_2",
    "panda_joint3",
    "panda_finger_joint1",
    "panda_joint1",
    "panda_joint2",
    "panda_joint4",
    "panda_joint5",
    "panda_joint6",
    "panda_joint7",
    "synergy_1",
];

/// Position of joint `name` at sample `k`: a distinct, exactly representable value.
fn value(name: &str, k: usize) -> f64 {
    let j = SHUFFLED.iter().position(|n| *n == name).unwrap();
    j as f64 * 0.25 - 1.0 + k as f64 / 64.0
}

/// A bag with /joint_states (10 joints, names shuffled, trailing bytes on odd messages,
/// velocity on some), /left_arm/joint_states (no synergies), /chatter (std_msgs/String).
fn write_bag(path: &PathBuf, compression: mcap::Compression, nan_at: Option<usize>) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(compression))
        .chunk_size(Some(512))
        .create(file)
        .unwrap();
    let none = BTreeMap::new();
    let js = w.add_schema("sensor_msgs/msg/JointState", "ros2msg", b"std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n").unwrap();
    let st = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        .unwrap();
    let main = w.add_channel(js, "/joint_states", "cdr", &none).unwrap();
    let left = w
        .add_channel(js, "/left_arm/joint_states", "cdr", &none)
        .unwrap();
    let chat = w.add_channel(st, "/chatter", "cdr", &none).unwrap();
    for k in 0..40usize {
        let t = 1_700_000_000_000_000_000u64 + k as u64 * 10_000_000;
        let stamp = RosTime::from_nanos(t);
        let mut pos: Vec<f64> = SHUFFLED.iter().map(|n| value(n, k)).collect();
        if nan_at == Some(k) {
            pos[1] = f64::NAN; // panda_joint3
        }
        let vel: Vec<f64> = if k % 3 == 0 { vec![0.5; 10] } else { vec![] };
        let trailing: &[u8] = if k % 2 == 1 { &[0xAA, 0xBB, 0xCC] } else { &[] };
        let msgs = [
            (
                main,
                joint_state(
                    stamp.sec,
                    stamp.nanosec,
                    "",
                    &SHUFFLED,
                    &pos,
                    &vel,
                    trailing,
                ),
            ),
            (
                left,
                joint_state(
                    stamp.sec,
                    stamp.nanosec,
                    "x",
                    &SHUFFLED[..9],
                    &pos[..9],
                    &[],
                    &[],
                ),
            ),
            (chat, {
                let mut b = Bytes::new();
                b.string("hi");
                b.0
            }),
        ];
        for (channel_id, data) in msgs {
            let h = mcap::records::MessageHeader {
                channel_id,
                sequence: k as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&h, &data).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn joint_states_read_back_from_lz4_and_zstd_bags() {
    for (name, compression) in [
        ("lz4.mcap", mcap::Compression::Lz4),
        ("zstd.mcap", mcap::Compression::Zstd),
    ] {
        let path = temp(name);
        write_bag(&path, compression, None);
        let msgs = read_joint_states(&path, Some("/joint_states")).unwrap();
        assert_eq!(msgs.len(), 40);
        for (k, m) in msgs.iter().enumerate() {
            assert_eq!(m.name, SHUFFLED);
            assert_eq!(
                m.stamp.as_nanos(),
                1_700_000_000_000_000_000 + k as u64 * 10_000_000
            );
            assert_eq!(m.position[3], value("panda_joint1", k));
            assert_eq!(m.velocity.len(), if k % 3 == 0 { 10 } else { 0 });
            assert!(m.effort.is_empty());
        }
        // Two JointState topics: without a topic the error lists both.
        let err = read_joint_states(&path, None).unwrap_err().to_string();
        assert!(
            err.contains(name) && err.contains("2 sensor_msgs/msg/JointState topics"),
            "{err}"
        );
        assert!(
            err.contains("/joint_states, /left_arm/joint_states"),
            "{err}"
        );
        // Mapped onto the robot channels by name, whatever the order in the message.
        let track = read_robot_joints(&path, Some("/joint_states")).unwrap();
        assert_eq!(track.positions.len(), 40);
        for (k, row) in track.positions.iter().enumerate() {
            for (c, joint) in robot_joint_names().iter().enumerate() {
                assert_eq!(row[c], value(joint, k), "sample {k}, {joint}");
            }
        }
        let err = read_robot_joints(&path, Some("/left_arm/joint_states"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("topic /left_arm/joint_states")
                && err.contains("joints missing: synergy_1"),
            "{err}"
        );
        let err = read_joint_states(&path, Some("/chatter"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("topic /chatter: schema is std_msgs/msg/String"),
            "{err}"
        );
        std::fs::remove_file(&path).unwrap();
    }
}

#[test]
fn nan_positions_are_rejected_naming_topic_message_and_joint() {
    let path = temp("nan.mcap");
    write_bag(&path, mcap::Compression::Zstd, Some(17));
    // The raw reader returns what was recorded ...
    let msgs = read_joint_states(&path, Some("/joint_states")).unwrap();
    assert!(msgs[17].position[1].is_nan());
    // ... the robot loader refuses it.
    let err = read_robot_joints(&path, Some("/joint_states"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("nan.mcap")
            && err.contains("topic /joint_states")
            && err.contains("message 17"),
        "{err}"
    );
    assert!(err.contains("panda_joint3 position is NaN"), "{err}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn inconsistent_array_lengths_are_rejected() {
    let path = temp("lengths.mcap");
    let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(file)
        .unwrap();
    let js = w
        .add_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
        .unwrap();
    let ch = w
        .add_channel(js, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    let data = joint_state(0, 0, "", &["a", "b"], &[1.0, 2.0], &[1.0], &[]);
    let h = mcap::records::MessageHeader {
        channel_id: ch,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&h, &data).unwrap();
    w.finish().unwrap();
    drop(w);
    let err = read_joint_states(&path, None).unwrap_err().to_string();
    assert!(
        err.contains("topic /joint_states: message 0: 2 joint names but 1 velocity values"),
        "{err}"
    );
    // A message without any robot joint names every missing one.
    let one = xembody::data::mcap::JointStateMsg {
        name: vec!["a".into()],
        position: vec![0.0],
        ..Default::default()
    };
    let err = robot_joint_track(&[one], "bag.mcap", "/js")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with(
            "bag.mcap: topic /js: message 0: joints missing: panda_joint1, panda_joint2"
        ),
        "{err}"
    );
    assert!(err.contains("synergy_2 (message has: a)"), "{err}");
    std::fs::remove_file(&path).unwrap();
}
