//! Real rosbag2 recordings (../shared/testdata/rosbag2): read what is there, reject what
//! is not JointState with the right error.

use std::path::PathBuf;
use xembody::data::mcap::cdr::CdrReader;
use xembody::data::mcap::source::McapSource;
use xembody::data::mcap::{read_dataset, read_joint_states};

/// The folder of real rosbag2 files, or None (after one line saying so) when it is absent,
/// as in a user's clone; `.ci/run` sets XEMBODY_REQUIRE_TESTDATA so that CI fails instead.
fn bags(test: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/testdata/rosbag2");
    if dir.is_dir() {
        return Some(dir);
    }
    assert!(
        std::env::var_os("XEMBODY_REQUIRE_TESTDATA").is_none(),
        "{test}: {} is missing and XEMBODY_REQUIRE_TESTDATA is set",
        dir.display()
    );
    println!("{test}: skipped, {} is absent", dir.display());
    None
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("xembody-rosbag2-{}-{name}", std::process::id()))
}

#[test]
fn cdr_test_bag_decodes_basic_types_with_ros_alignment() {
    let Some(dir) = bags("cdr_test_bag_decodes_basic_types_with_ros_alignment") else {
        return;
    };
    let bag = |name: &str| dir.join(name);
    let source = McapSource::open(&bag("cdr_test_0.mcap")).unwrap();
    let mut basic = Vec::new();
    let mut arrays = 0;
    source
        .for_each_message(|c, _, data| {
            match c.topic.as_str() {
                "/test_topic" => {
                    assert_eq!(
                        (c.schema_name.as_str(), c.message_encoding.as_str()),
                        ("test_msgs/msg/BasicTypes", "cdr")
                    );
                    let mut r = CdrReader::new(data).unwrap();
                    let b = [
                        r.u8("bool").unwrap(),
                        r.u8("byte").unwrap(),
                        r.u8("char").unwrap(),
                    ];
                    let f32v = r.f32("float32").unwrap();
                    let f64v = r.f64("float64").unwrap();
                    let (i8v, u8v) = (r.u8("int8").unwrap(), r.u8("uint8").unwrap());
                    let (i16v, u16v) = (r.u16("int16").unwrap(), r.u16("uint16").unwrap());
                    let i32v = r.u32("int32").unwrap() as i32;
                    let u32v = r.u32("uint32").unwrap();
                    let (i64v, u64v) = (r.u64("int64").unwrap(), r.u64("uint64").unwrap());
                    // Every field aligned to its size: the body is exactly 48 bytes.
                    assert_eq!(r.position(), data.len() - 4);
                    basic.push((b, f32v, f64v, i8v, u8v, i16v, u16v, i32v, u32v, i64v, u64v));
                }
                "/array_topic" => arrays += 1,
                other => panic!("unexpected topic {other}"),
            }
            Ok(())
        })
        .unwrap();
    assert_eq!((basic.len(), arrays), (3, 4));
    // rosbag2's test writes BasicTypes with int32_value = 123 and everything else zero.
    for m in &basic {
        assert_eq!(m.7, 123);
        assert_eq!((m.1, m.2, m.8, m.10), (0.0, 0.0, 0, 0));
    }
}

#[test]
fn talker_bag_zstd_chunks_decode_to_the_published_strings() {
    let Some(dir) = bags("talker_bag_zstd_chunks_decode_to_the_published_strings") else {
        return;
    };
    let bag = |name: &str| dir.join(name);
    let source = McapSource::open(&bag("talker.mcap")).unwrap();
    let mut strings = Vec::new();
    let mut log_names = Vec::new();
    source
        .for_each_message(|c, _, data| {
            let mut r = CdrReader::new(data).unwrap();
            match c.topic.as_str() {
                "/topic" => strings.push(r.string("data").unwrap()),
                "/rosout" => {
                    // rcl_interfaces/msg/Log: stamp, uint8 level, string name, string msg, ...
                    let (_sec, _nsec) = (r.u32("sec").unwrap(), r.u32("nanosec").unwrap());
                    let level = r.u8("level").unwrap();
                    let name = r.string("name").unwrap();
                    let msg = r.string("msg").unwrap();
                    assert_eq!(level, 20, "INFO");
                    log_names.push((name, msg));
                }
                _ => {}
            }
            Ok(())
        })
        .unwrap();
    let want: Vec<String> = (0..10).map(|i| format!("Hello, world! {i}")).collect();
    assert_eq!(strings, want);
    assert_eq!(log_names.len(), 10);
    assert_eq!(
        log_names[3],
        (
            "minimal_publisher".to_string(),
            "Publishing: 'Hello, world! 3'".to_string()
        )
    );
}

#[test]
fn bags_without_joint_states_are_rejected_naming_file_and_topics() {
    let Some(dir) = bags("bags_without_joint_states_are_rejected_naming_file_and_topics") else {
        return;
    };
    let bag = |name: &str| dir.join(name);
    let path = bag("talker.mcap");
    let err = read_joint_states(&path, None).unwrap_err().to_string();
    assert!(
        err.contains("talker.mcap") && err.contains("no sensor_msgs/msg/JointState topic"),
        "{err}"
    );
    assert!(
        err.contains("/topic (std_msgs/msg/String, cdr)")
            && err.contains("/rosout (rcl_interfaces/msg/Log, cdr)"),
        "{err}"
    );
    let err = read_joint_states(&path, Some("/topic"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("topic /topic: schema is std_msgs/msg/String, not sensor_msgs/msg/JointState"),
        "{err}"
    );
    let err = read_joint_states(&path, Some("/joint_states"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("topic /joint_states is not in the file"),
        "{err}"
    );
    let err = read_joint_states(&bag("cdr_test_0.mcap"), Some("/array_topic"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("cdr_test_0.mcap") && err.contains("test_msgs/msg/Arrays"),
        "{err}"
    );
    let err = read_dataset(&path).unwrap_err().to_string();
    assert!(err.contains("not an xembody dataset"), "{err}");
}

#[test]
fn unsupported_message_encoding_is_named() {
    let Some(dir) = bags("unsupported_message_encoding_is_named") else {
        return;
    };
    let bag = |name: &str| dir.join(name);
    let path = bag("wrong_rmw_test_0.mcap");
    let err = read_joint_states(&path, Some("/test_topic"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("wrong_rmw_test_0.mcap") && err.contains("topic /test_topic"),
        "{err}"
    );
    assert!(
        err.contains("unsupported message encoding `wrong_format`"),
        "{err}"
    );
    let err = read_joint_states(&path, None).unwrap_err().to_string();
    assert!(
        err.contains("/test_topic (test_msgs/msg/BasicTypes, wrong_format)"),
        "{err}"
    );
}

#[test]
fn non_mcap_and_truncated_files_are_rejected() {
    let Some(dir) = bags("non_mcap_and_truncated_files_are_rejected") else {
        return;
    };
    let bag = |name: &str| dir.join(name);
    let err = read_joint_states(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"),
        None,
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("Cargo.toml: not an MCAP file"),
        "{err}"
    );
    let err = read_joint_states(&temp("does-not-exist.mcap"), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("does-not-exist.mcap"), "{err}");
    let bytes = std::fs::read(bag("talker.mcap")).unwrap();
    for (name, cut) in [
        ("half.mcap", bytes.len() / 2),
        ("tail.mcap", bytes.len() - 3),
    ] {
        let path = temp(name);
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let err = read_joint_states(&path, None).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(
            err.contains(name) && err.contains("truncated or damaged MCAP file"),
            "{err}"
        );
    }
}
