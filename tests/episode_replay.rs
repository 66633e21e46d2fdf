//! The episode replay MCAP (`sim::episode_replay`): schemas complete, payloads
//! decoded by the independent `cdr` crate, the TF tree complete and equal to the Panda's
//! forward kinematics, message counts and time stamps as documented.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use xembody::data::TaskParams;
use xembody::rng::Rng;
use xembody::sim::episode_replay::*;
use xembody::sim::write_episode_replay;
use xembody::sim::{expert, Ball, Episode, EpisodeOptions, EpisodeOutcome, Panda};

#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Time {
    sec: i32,
    nanosec: u32,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Header {
    stamp: Time,
    frame_id: String,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Transform {
    translation: Vector3,
    rotation: Quat,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct TransformStamped {
    header: Header,
    child_frame_id: String,
    transform: Transform,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct TfMessage {
    transforms: Vec<TransformStamped>,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct StringMsg {
    data: String,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct JointState {
    header: Header,
    name: Vec<String>,
    position: Vec<f64>,
    velocity: Vec<f64>,
    effort: Vec<f64>,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct PointStamped {
    header: Header,
    point: Vector3,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Pose {
    position: Vector3,
    orientation: Quat,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Color {
    r: f32,
    g: f32,
    b: f32,
    a: f32,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct CompressedImage {
    header: Header,
    format: String,
    data: Vec<u8>,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Uv {
    u: f32,
    v: f32,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct MeshFile {
    filename: String,
    data: Vec<u8>,
}
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Marker {
    header: Header,
    ns: String,
    id: i32,
    kind: i32,
    action: i32,
    pose: Pose,
    scale: Vector3,
    color: Color,
    lifetime: Time,
    frame_locked: bool,
    points: Vec<Vector3>,
    colors: Vec<Color>,
    texture_resource: String,
    texture: CompressedImage,
    uv_coordinates: Vec<Uv>,
    text: String,
    mesh_resource: String,
    mesh_file: MeshFile,
    mesh_use_embedded_materials: bool,
}

/// Decodes with the `cdr` crate and checks that re-encoding gives the payload back byte
/// for byte (so no field is missing, extra or misaligned).
fn decode<T: Serialize + for<'de> Deserialize<'de>>(data: &[u8], what: &str) -> T {
    let v: T = cdr::deserialize(data).unwrap_or_else(|e| panic!("{what}: {e}"));
    let again = cdr::serialize::<_, _, cdr::CdrLe>(&v, cdr::Infinite).unwrap();
    assert_eq!(again, data, "{what}: re-encoded payload differs");
    v
}

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "float32", "float64", "string", "wstring",
];

/// Every complex field type of a flattened ros2msg text is defined in it, once.
fn check_schema_complete(name: &str, text: &str) {
    let package = |full: &str| full.split('/').next().unwrap_or("").to_string();
    let sep = "=".repeat(80);
    let mut sections = vec![(name.replace("/msg/", "/"), String::new())];
    for line in text.lines() {
        if line == sep {
            continue;
        }
        if let Some(dep) = line.strip_prefix("MSG: ") {
            sections.push((dep.to_string(), String::new()));
            continue;
        }
        let last = sections.last_mut().unwrap();
        last.1.push_str(line);
        last.1.push('\n');
    }
    let defined: BTreeSet<String> = sections.iter().map(|s| s.0.clone()).collect();
    assert_eq!(
        defined.len(),
        sections.len(),
        "{name}: a type is defined twice"
    );
    let mut used = BTreeSet::new();
    for (section, body) in &sections {
        for line in body.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() || line.contains('=') {
                continue;
            }
            let ty = line.split_whitespace().next().unwrap();
            let base = ty.split('[').next().unwrap();
            if PRIMITIVES.contains(&base) {
                continue;
            }
            let full = if base.contains('/') {
                base.replace("/msg/", "/")
            } else {
                format!("{}/{}", package(section), base)
            };
            assert!(
                defined.contains(&full),
                "{name}: field type {base} ({full}) of {section} is not defined"
            );
            used.insert(full);
        }
    }
    for d in &defined {
        if *d != name.replace("/msg/", "/") {
            assert!(used.contains(d), "{name}: {d} is defined but never used");
        }
    }
}

fn iso(t: &Transform) -> Isometry3<f64> {
    let q = &t.rotation;
    Isometry3::from_parts(
        Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

fn episode() -> (Panda, EpisodeOutcome) {
    let panda = Panda::load().unwrap();
    let task = TaskParams::sample(&mut Rng::new(3), Ball::Tennis);
    let plan = expert::plan(&panda, &task).unwrap();
    let outcome = Episode::run_with(
        &panda,
        &plan.trajectory,
        Ball::Tennis,
        &EpisodeOptions::default(),
    )
    .unwrap();
    (panda, outcome)
}

#[test]
fn the_replay_decodes_and_its_tf_tree_is_the_forward_kinematics() {
    let (panda, outcome) = episode();
    let dir = std::env::temp_dir().join(format!("xembody-replay-{}", std::process::id()));
    let path = dir.join("episode.mcap");
    write_episode_replay(&path, &panda, &outcome).unwrap();
    let bytes = std::fs::read(&path).unwrap();

    match mcap::read::LinearReader::new(&bytes)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
    {
        mcap::records::Record::Header(h) => assert_eq!(h.profile, "ros2"),
        other => panic!("first record {other:?}"),
    }

    let frames = outcome.executed.steps();
    assert_eq!(frames, 128);
    let dt_ns = 20_000_000u64;
    let mut by_topic: BTreeMap<String, Vec<mcap::Message>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        by_topic.entry(m.channel.topic.clone()).or_default().push(m);
    }
    let counts: BTreeMap<&str, usize> = by_topic
        .iter()
        .map(|(t, v)| (t.as_str(), v.len()))
        .collect();
    let expected: BTreeMap<&str, usize> = [
        (ROBOT_DESCRIPTION_TOPIC, 1),
        (TF_STATIC_TOPIC, 1),
        (OUTCOME_TOPIC, 1),
        (TF_TOPIC, frames),
        (REPLAY_JOINT_TOPIC, frames),
        (COMMANDED_TOPIC, frames),
        (BALL_MARKER_TOPIC, frames),
        (REPLAY_BALL_TOPIC, frames),
    ]
    .into_iter()
    .collect();
    assert_eq!(counts, expected);

    // Schemas, encodings, QoS, times.
    let latched = [ROBOT_DESCRIPTION_TOPIC, TF_STATIC_TOPIC, OUTCOME_TOPIC];
    for (topic, msgs) in &by_topic {
        let ch = &msgs[0].channel;
        let schema = ch.schema.as_ref().unwrap();
        assert_eq!(
            (schema.encoding.as_str(), ch.message_encoding.as_str()),
            ("ros2msg", "cdr")
        );
        check_schema_complete(&schema.name, std::str::from_utf8(&schema.data).unwrap());
        let qos = &ch.metadata["offered_qos_profiles"];
        let durability = if latched.contains(&topic.as_str()) {
            1
        } else {
            2
        };
        assert!(
            qos.contains(&format!("\n  durability: {durability}\n")),
            "{topic}: {qos}"
        );
        assert!(
            qos.starts_with("- history: 3\n  depth: 0\n  reliability: 1\n"),
            "{qos}"
        );
        for (k, m) in msgs.iter().enumerate() {
            let t = REPLAY_START_NS + k as u64 * dt_ns;
            assert_eq!(
                (m.log_time, m.publish_time, m.sequence),
                (t, t, k as u32),
                "{topic} {k}"
            );
        }
    }
    let stamp_of = |k: usize| {
        let t = REPLAY_START_NS + k as u64 * dt_ns;
        Time {
            sec: (t / 1_000_000_000) as i32,
            nanosec: (t % 1_000_000_000) as u32,
        }
    };
    let schema_name = |t: &str| by_topic[t][0].channel.schema.as_ref().unwrap().name.clone();
    assert_eq!(schema_name(TF_TOPIC), "tf2_msgs/msg/TFMessage");
    assert_eq!(schema_name(ROBOT_DESCRIPTION_TOPIC), "std_msgs/msg/String");
    assert_eq!(
        schema_name(BALL_MARKER_TOPIC),
        "visualization_msgs/msg/Marker"
    );
    assert_eq!(schema_name(COMMANDED_TOPIC), "sensor_msgs/msg/JointState");

    // The description: a URDF of primitives whose links the TF tree must cover.
    let urdf: StringMsg = decode(&by_topic[ROBOT_DESCRIPTION_TOPIC][0].data, "description");
    let robot = rapier3d_urdf::urdf_rs::read_from_string(&urdf.data).unwrap();
    let links: BTreeSet<String> = robot.links.iter().map(|l| l.name.clone()).collect();
    assert_eq!(links.len(), 10);
    assert!(!urdf.data.contains("<capsule") && !urdf.data.contains("<mesh"));

    let statics: TfMessage = decode(&by_topic[TF_STATIC_TOPIC][0].data, "tf_static");
    assert_eq!(statics.transforms.len(), 2);
    for t in &statics.transforms {
        assert_eq!(t.header.stamp, stamp_of(0));
    }

    let outcome_msg: StringMsg = decode(&by_topic[OUTCOME_TOPIC][0].data, "outcome");
    let json: serde_json::Value = serde_json::from_str(&outcome_msg.data).unwrap();
    assert_eq!(json["success"], outcome.success);
    assert_eq!(json["ball"], "tennis");
    assert_eq!(json["catch_time_s"].as_f64(), outcome.catch_time);

    let mut worst = (0.0f64, 0.0f64);
    #[allow(clippy::needless_range_loop)] // k indexes several topics and the trajectories
    for k in 0..frames {
        let tf: TfMessage = decode(&by_topic[TF_TOPIC][k].data, "tf");
        assert_eq!(tf.transforms.len(), 7);
        let js: JointState = decode(&by_topic[REPLAY_JOINT_TOPIC][k].data, "joint_states");
        let cmd: JointState = decode(&by_topic[COMMANDED_TOPIC][k].data, "commanded");
        assert_eq!(js.header.stamp, stamp_of(k));
        assert_eq!(cmd.header.stamp, stamp_of(k));
        let exec_frame = outcome.executed.frame(k);
        let cmd_frame = outcome.commanded.frame(k);
        assert_eq!(js.name[0], "panda_joint1");
        assert_eq!(js.name[8], "synergy_2");
        for c in 0..9 {
            assert_eq!(js.position[c], exec_frame[c] as f64);
            assert_eq!(cmd.position[c], cmd_frame[c] as f64);
        }

        // Tree: one parent per link, all links reachable from the root panda_link0.
        let mut parent: HashMap<String, (String, Isometry3<f64>)> = HashMap::new();
        for t in &tf.transforms {
            assert_eq!(t.header.stamp, stamp_of(k));
        }
        for t in statics.transforms.iter().chain(&tf.transforms) {
            assert!(links.contains(&t.child_frame_id) && links.contains(&t.header.frame_id));
            let old = parent.insert(
                t.child_frame_id.clone(),
                (t.header.frame_id.clone(), iso(&t.transform)),
            );
            assert!(old.is_none(), "{} has two parents", t.child_frame_id);
        }
        assert_eq!(parent.len(), links.len() - 1);
        assert!(!parent.contains_key("panda_link0"));
        let pose_of = |link: &str| {
            let mut pose = Isometry3::identity();
            let mut at = link.to_string();
            let mut hops = 0;
            while let Some((p, t)) = parent.get(&at) {
                pose = t * pose;
                at = p.clone();
                hops += 1;
                assert!(hops <= links.len(), "cycle at {link}");
            }
            assert_eq!(at, "panda_link0", "{link} does not reach the root");
            pose
        };
        let q: [f64; 7] = std::array::from_fn(|i| js.position[i]);
        let fk = panda.frames(&q);
        let names: Vec<String> = (0..=8)
            .map(|i| format!("panda_link{i}"))
            .chain(["softhand_palm".to_string()])
            .collect();
        for (i, name) in names.iter().enumerate() {
            let d = pose_of(name).inverse() * fk[i];
            worst.0 = worst.0.max(d.translation.vector.norm());
            worst.1 = worst.1.max(d.rotation.angle());
        }
        assert_eq!(fk[8], panda.forward_kinematics(&q));

        let marker: Marker = decode(&by_topic[BALL_MARKER_TOPIC][k].data, "marker");
        assert_eq!(
            marker.header,
            Header {
                stamp: stamp_of(k),
                frame_id: "panda_link0".into()
            }
        );
        assert_eq!((marker.kind, marker.action, marker.id), (2, 0, 0));
        assert_eq!(marker.scale.x, 2.0 * Ball::Tennis.radius());
        let b = &exec_frame[9..12];
        assert_eq!(
            [
                marker.pose.position.x,
                marker.pose.position.y,
                marker.pose.position.z
            ],
            [b[0] as f64, b[1] as f64, b[2] as f64]
        );
        let point: PointStamped = decode(&by_topic[REPLAY_BALL_TOPIC][k].data, "ball");
        assert_eq!(point.point, marker.pose.position);
    }
    assert!(worst.0 < 1e-9 && worst.1 < 1e-9, "TF vs FK: {worst:?}");
    println!(
        "TF vs forward kinematics over {frames} frames: {:.1e} m, {:.1e} rad",
        worst.0, worst.1
    );

    // Bad input: frames that do not match the command are refused naming the file.
    let mut bad = outcome.clone();
    bad.commanded.dt = 0.01;
    let err = write_episode_replay(&dir.join("bad.mcap"), &panda, &bad)
        .unwrap_err()
        .to_string();
    assert!(err.contains("bad.mcap") && err.contains("differ"), "{err}");
    assert!(!dir.join("bad.mcap").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
