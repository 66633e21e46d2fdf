//! Datasets as MCAP: bit-exact round trips of both embodiments, the ROS 2 / JSON layout
//! as other readers see it, and errors on damaged files.

use std::path::PathBuf;
use xembody::data::channels::{DT, ROBOT_DIM, STEPS};
use xembody::data::human::{self, HumanOptions};
use xembody::data::mcap::{
    read_dataset, read_joint_states, write_dataset, BALL_TOPIC, HUMAN_TOPIC, JOINT_TOPIC,
};
use xembody::data::{Dataset, Embodiment, ItemInfo, TaskParams, Trajectory};
use xembody::rng::Rng;
use xembody::sim::limits::{Q_MAX, Q_MIN};
use xembody::sim::Ball;

fn temp(name: &str) -> PathBuf {
    // One directory per file, so the leftover-temp-file check sees only its own writes.
    let dir = std::env::temp_dir().join(format!(
        "xembody-mcap-dataset-{}-{name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Robot trajectories with values that stress exactness (random f32 bit patterns next to
/// ordinary angles), and metadata with and without task, seed and ball.
fn robot_dataset(n: usize) -> Dataset {
    let mut rng = Rng::new(17);
    let mut trajectories = Vec::new();
    let mut info = Vec::new();
    for i in 0..n {
        // Joints inside their limits with random low mantissa bits; the other channels
        // any finite bit pattern now and then.
        let values: Vec<f32> = (0..STEPS * ROBOT_DIM)
            .map(|k| {
                let c = k % ROBOT_DIM;
                if c < 7 {
                    let v = rng.range(Q_MIN[c], Q_MAX[c]) as f32;
                    f32::from_bits(v.to_bits() ^ (rng.next_u64() as u32 & 0xFFFF))
                } else if k % 4 == 0 {
                    f32::from_bits(rng.next_u64() as u32 & 0xBF7F_FFFF) // finite, any mantissa
                } else {
                    rng.range(-2.9, 2.9) as f32
                }
            })
            .collect();
        trajectories.push(Trajectory::new(Embodiment::Robot, DT, values).unwrap());
        let task = TaskParams::sample(&mut rng, Ball::ALL[i % 2]);
        info.push(match i % 3 {
            0 => ItemInfo::generated(1000 + i as u64, 42, task, i % 2 == 0),
            1 => ItemInfo {
                index: i as u64,
                seed: None,
                task: None,
                success: false,
                ball: Some(Ball::Tennis),
            },
            _ => ItemInfo {
                index: u64::MAX - i as u64,
                seed: Some(u64::MAX),
                task: None,
                success: true,
                ball: None,
            },
        });
    }
    Dataset::new(trajectories, info).unwrap()
}

fn assert_bit_exact(a: &Dataset, b: &Dataset) {
    assert_eq!(a.len(), b.len());
    assert_eq!(
        (a.embodiment(), a.dt().to_bits()),
        (b.embodiment(), b.dt().to_bits())
    );
    for (x, y) in a.trajectories().iter().zip(b.trajectories()) {
        let xb: Vec<u32> = x.values.iter().map(|v| v.to_bits()).collect();
        let yb: Vec<u32> = y.values.iter().map(|v| v.to_bits()).collect();
        assert_eq!(xb, yb);
    }
    assert_eq!(a.info(), b.info());
    assert_eq!(a, b);
}

#[test]
fn robot_dataset_round_trips_bit_exactly() {
    let set = robot_dataset(7);
    let path = temp("robot.mcap");
    write_dataset(&path, &set).unwrap();
    let back = read_dataset(&path).unwrap();
    assert_bit_exact(&set, &back);
    // No temporary file is left beside the target.
    let dir = path.parent().unwrap();
    assert!(std::fs::read_dir(dir).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains(".tmp-")));
}

#[test]
fn human_dataset_round_trips_bit_exactly() {
    let set = human::generate(
        12,
        5,
        &HumanOptions {
            progress: false,
            ..HumanOptions::default()
        },
    )
    .unwrap();
    let path = temp("human.mcap");
    write_dataset(&path, &set).unwrap();
    assert_bit_exact(&set, &read_dataset(&path).unwrap());
}

#[test]
fn robot_file_is_a_ros2_bag_that_other_readers_understand() {
    let set = robot_dataset(3);
    let path = temp("robot-layout.mcap");
    write_dataset(&path, &set).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // Read with the mcap crate alone, as Foxglove or rosbag2 would.
    let mut joint_msgs = 0;
    let mut ball_msgs = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(
            (
                schema.encoding.as_str(),
                m.channel.message_encoding.as_str()
            ),
            ("ros2msg", "cdr")
        );
        let text = String::from_utf8(schema.data.to_vec()).unwrap();
        assert!(
            text.contains("MSG: std_msgs/Header\n")
                && text.contains("MSG: builtin_interfaces/Time\n")
        );
        match m.channel.topic.as_str() {
            t if t == JOINT_TOPIC => {
                assert_eq!(schema.name, "sensor_msgs/msg/JointState");
                joint_msgs += 1;
            }
            t if t == BALL_TOPIC => {
                assert_eq!(schema.name, "geometry_msgs/msg/PointStamped");
                assert!(text.contains("MSG: geometry_msgs/Point\n"));
                ball_msgs += 1;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!((joint_msgs, ball_msgs), (3 * STEPS, 3 * STEPS));
    let header = mcap::read::LinearReader::new(&bytes)
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    match header {
        mcap::records::Record::Header(h) => assert_eq!(h.profile, "ros2"),
        other => panic!("first record {other:?}"),
    }
    // The joint states read back through the rosbag2 reader too: frame k of episode 1 at
    // 4 s + k * 20 ms, positions equal to the trajectory's joint channels.
    let js = read_joint_states(&path, None).unwrap();
    assert_eq!(js.len(), 3 * STEPS);
    let m = &js[STEPS + 5];
    assert_eq!((m.stamp.sec, m.stamp.nanosec), (4, 100_000_000));
    assert_eq!(m.name[0], "panda_joint1");
    assert_eq!(m.name[8], "synergy_2");
    assert!(m.velocity.is_empty() && m.effort.is_empty());
    let frame = set.trajectories()[1].frame(5);
    assert!(m.position.iter().zip(frame).all(|(p, &v)| *p == v as f64));
}

#[test]
fn human_file_holds_json_frames_with_a_json_schema() {
    let set = human::generate(
        2,
        9,
        &HumanOptions {
            progress: false,
            ..HumanOptions::default()
        },
    )
    .unwrap();
    let path = temp("human-layout.mcap");
    write_dataset(&path, &set).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.topic, HUMAN_TOPIC);
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let frame: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if n == 0 {
            let first = set.trajectories()[0].frame(0);
            assert_eq!(frame["shoulder_x"].as_f64().unwrap() as f32, first[0]);
            assert_eq!(frame["ball_z"].as_f64().unwrap() as f32, first[30]);
        }
        n += 1;
    }
    assert_eq!(n, 2 * STEPS);
}

#[test]
fn damaged_dataset_files_are_errors_naming_the_file() {
    let set = robot_dataset(2);
    let path = temp("damaged.mcap");
    write_dataset(&path, &set).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let err = read_dataset(&path).unwrap_err().to_string();
    assert!(
        err.contains("damaged.mcap") && err.contains("truncated or damaged"),
        "{err}"
    );
    std::fs::write(&path, b"{\"not\": \"mcap\"}").unwrap();
    let err = read_dataset(&path).unwrap_err().to_string();
    assert!(err.contains("not an MCAP file"), "{err}");
}

#[test]
fn single_bit_flips_are_refused_or_change_nothing() {
    // Every CRC the file carries is verified, so a flipped bit anywhere is an error naming
    // the file, or (in padding or an unchecked field the reader ignores) gives the same data.
    let set = robot_dataset(2);
    let path = temp("flips.mcap");
    write_dataset(&path, &set).unwrap();
    let clean = std::fs::read(&path).unwrap();
    let (mut refused, mut same) = (0, 0);
    for (case, at) in (8..clean.len() - 8).step_by(7).enumerate() {
        let mut bytes = clean.clone();
        bytes[at] ^= 1 << (case % 8);
        let flipped = temp("flipped.mcap");
        std::fs::write(&flipped, &bytes).unwrap();
        match read_dataset(&flipped) {
            Err(e) => {
                assert!(e.to_string().contains("flipped.mcap"), "{e}");
                refused += 1;
            }
            Ok(read) => {
                assert_bit_exact(&read, &set);
                same += 1;
            }
        }
    }
    println!(
        "{refused} flips refused, {same} read back unchanged, of {} bytes",
        clean.len()
    );
    assert!(refused > 10 * same, "{refused} refused, {same} unchanged");
}

#[test]
fn a_header_declaring_more_episodes_than_the_file_holds_is_refused_before_allocating() {
    use std::collections::BTreeMap;
    use xembody::data::mcap::{DATASET_RECORD, FORMAT_VERSION};
    let path = temp("huge-count.mcap");
    let mut file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut w = mcap::WriteOptions::new().create(&mut file).unwrap();
    let header: BTreeMap<String, String> = [
        ("format", "xembody-dataset".to_string()),
        ("version", FORMAT_VERSION.to_string()),
        ("embodiment", "robot".to_string()),
        ("dt_s", DT.to_string()),
        ("steps", STEPS.to_string()),
        ("episodes", u64::MAX.to_string()),
        ("channels", Embodiment::Robot.channels().join(",")),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    w.write_metadata(&mcap::records::Metadata {
        name: DATASET_RECORD.to_string(),
        metadata: header,
    })
    .unwrap();
    w.finish().unwrap();
    drop(w);
    drop(file);
    let err = read_dataset(&path).unwrap_err().to_string();
    assert!(
        err.contains("huge-count.mcap") && err.contains("declares 18446744073709551615 episodes"),
        "{err}"
    );
}

#[test]
fn implausible_values_are_refused_naming_episode_frame_and_field() {
    // A joint far outside the Panda's limits (a flipped exponent bit, another robot's file).
    let mut set = robot_dataset(1);
    let mut t = set.trajectories()[0].clone();
    t.values[3 * ROBOT_DIM + 1] = 1e30;
    set = Dataset::new(vec![t], set.info().to_vec()).unwrap();
    let path = temp("far-joint.mcap");
    write_dataset(&path, &set).unwrap();
    let err = read_dataset(&path).unwrap_err().to_string();
    assert!(
        err.contains("episode 0, frame 3")
            && err.contains("panda_joint2")
            && err.contains("outside its limits"),
        "{err}"
    );
    // A task with a NaN release speed.
    let good = robot_dataset(1);
    let mut info = good.info()[0].clone();
    info.task = Some(TaskParams {
        release_speed: f64::NAN,
        ..TaskParams::sample(&mut Rng::new(1), Ball::Tennis)
    });
    let set = Dataset::new(good.trajectories().to_vec(), vec![info]).unwrap();
    let path = temp("nan-task.mcap");
    write_dataset(&path, &set).unwrap();
    let err = read_dataset(&path).unwrap_err().to_string();
    assert!(
        err.contains("episode 0") && err.contains("plausible"),
        "{err}"
    );
}

/// `clean` rewritten message by message through `edit` (topic, CDR payload), with the
/// same metadata records, schemas and channels: a file another writer could have made.
fn rewritten(clean: &std::path::Path, out: &str, edit: impl Fn(&str, &[u8]) -> Vec<u8>) -> PathBuf {
    let bytes = std::fs::read(clean).unwrap();
    let path = temp(out);
    let mut file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut w = mcap::WriteOptions::new().create(&mut file).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    for index in &summary.metadata_indexes {
        let record = mcap::read::metadata(&bytes, index).unwrap();
        w.write_metadata(&record).unwrap();
    }
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let data = edit(&message.channel.topic, &message.data);
        w.write(&mcap::Message {
            data: std::borrow::Cow::Owned(data),
            ..message
        })
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    drop(file);
    path
}

#[test]
fn a_ball_in_another_frame_and_a_joint_listed_twice_are_refused() {
    use xembody::data::mcap::{JointStateMsg, PointStampedMsg};
    let set = robot_dataset(1);
    let clean = temp("frames-clean.mcap");
    write_dataset(&clean, &set).unwrap();
    // The unedited rewrite reads back: the edits below are what is refused.
    let same = rewritten(&clean, "frames-same.mcap", |_, d| d.to_vec());
    assert_bit_exact(&read_dataset(&same).unwrap(), &set);

    let world = rewritten(&clean, "frames-world.mcap", |topic, data| {
        if topic != BALL_TOPIC {
            return data.to_vec();
        }
        let mut msg = PointStampedMsg::decode(data).unwrap();
        msg.frame_id = "world".into();
        msg.encode()
    });
    let err = read_dataset(&world).unwrap_err().to_string();
    assert!(
        err.contains("frames-world.mcap") && err.contains("world") && err.contains("panda_link0"),
        "{err}"
    );

    let twice = rewritten(&clean, "frames-twice.mcap", |topic, data| {
        if topic != JOINT_TOPIC {
            return data.to_vec();
        }
        let mut msg = JointStateMsg::decode(data).unwrap();
        // panda_joint3's slot now names panda_joint2 again.
        msg.name[2] = msg.name[1].clone();
        msg.encode()
    });
    let err = read_dataset(&twice).unwrap_err().to_string();
    assert!(
        err.contains("frames-twice.mcap")
            && err.contains("episode 0, frame 0")
            && err.contains("panda_joint2")
            && err.contains("listed twice"),
        "{err}"
    );
}
