//! 3D keypoint tracks from markerless motion capture or a depth camera's skeleton SDK:
//! one JSON object per frame (JSON Lines).
//!
//! ```json
//! {"timestamp_ms": 400.0, "unit": "mm", "frame_id": "camera",
//!  "joints": {"SHOULDER_RIGHT": [102.0, -310.5, 1620.0], "ELBOW_RIGHT": [...], ...}}
//! ```
//!
//! - `unit`: `"m"` (the default), `"cm"` or `"mm"`.
//! - `frame_id`: `"camera"` (the camera's optical frame: x right, y down, z forward; the
//!   recording's camera pose carries it into the world) or `"world"` (already the world
//!   frame: z up, floor at z = 0).
//! - `joints`: named xyz triples. A joint that was not tracked is left out or `null`.
//!
//! Names are matched after lower-casing and dropping `_`, `-`, `.` and spaces, with the
//! side written as a prefix or a suffix, in full or as one letter: `right_shoulder`,
//! `RightShoulder`, `SHOULDER_RIGHT` (Azure Kinect), `RShoulder` (OpenPose),
//! `shoulder_r`. [`JOINT_NAMES`] lists the joints and their accepted spellings of the
//! part; the fingers' may carry `finger` (`right_index_finger_mcp`, as MediaPipe's hand
//! landmark names).

use glam::DVec3;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

use super::arm_points::{ArmPoints, ARM_POINT_NAMES};
use super::Side;
use crate::error::{Error, Result};

/// The joints read, in [`ARM_POINT_NAMES`] order, each with its accepted part spellings
/// (normalised; the side is added as `right`/`r`/`left`/`l` before or after).
/// The second entry is the other side's shoulder.
pub const JOINT_NAMES: [&[&str]; 10] = [
    &["shoulder"],
    &["shoulder"],
    &["elbow"],
    &["wrist"],
    &["indexmcp", "indexfingermcp"],
    &["indexpip", "indexfingerpip"],
    &["indexdip", "indexfingerdip"],
    &["middlemcp", "middlefingermcp"],
    &["middlepip", "middlefingerpip"],
    &["middledip", "middlefingerdip"],
];

/// Whose frame a track's coordinates are in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackFrame {
    /// The camera's optical frame.
    Camera,
    /// The gravity-aligned world frame (z up, floor at z = 0).
    World,
}

/// One frame of a keypoint track.
#[derive(Clone, Debug, PartialEq)]
pub struct SkeletonFrame {
    pub timestamp_ms: f64,
    pub frame: TrackFrame,
    /// Normalised joint name -> position in metres.
    pub joints: BTreeMap<String, DVec3>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameJson {
    timestamp_ms: f64,
    #[serde(default)]
    unit: Option<String>,
    #[serde(default)]
    frame_id: Option<String>,
    #[serde(default)]
    #[serde(rename = "frame")]
    _frame: Option<u64>,
    joints: BTreeMap<String, Option<[f64; 3]>>,
}

/// A joint name lower-cased without separators.
pub fn normalise_name(name: &str) -> String {
    name.chars()
        .filter(|c| !matches!(c, '_' | '-' | '.' | ' '))
        .flat_map(char::to_lowercase)
        .collect()
}

/// Reads a keypoint-track file; errors name the file, the line and the field.
pub fn read_frames(path: &Path) -> Result<Vec<SkeletonFrame>> {
    let mut frames = Vec::new();
    for (line, f) in super::json_lines::<FrameJson>(path)? {
        let at = |reason: String| Error::format(path, format!("line {line}: {reason}"));
        if !f.timestamp_ms.is_finite() {
            return Err(at(format!("timestamp_ms is {}", f.timestamp_ms)));
        }
        let scale = match f.unit.as_deref().unwrap_or("m") {
            "m" => 1.0,
            "cm" => 0.01,
            "mm" => 0.001,
            other => {
                return Err(at(format!(
                    "unit {other:?}; expected \"m\", \"cm\" or \"mm\""
                )))
            }
        };
        let frame = match f.frame_id.as_deref().unwrap_or("camera") {
            "camera" => TrackFrame::Camera,
            "world" => TrackFrame::World,
            other => {
                return Err(at(format!(
                    "frame_id {other:?}; expected \"camera\" or \"world\""
                )))
            }
        };
        let mut joints = BTreeMap::new();
        for (name, xyz) in f.joints {
            let Some(xyz) = xyz else { continue };
            if xyz.iter().any(|v| !v.is_finite()) {
                return Err(at(format!("joint {name:?} is {xyz:?}")));
            }
            joints.insert(normalise_name(&name), DVec3::from_array(xyz) * scale);
        }
        frames.push(SkeletonFrame {
            timestamp_ms: f.timestamp_ms,
            frame,
            joints,
        });
    }
    Ok(frames)
}

/// The accepted normalised names of joint `part` on `side`.
fn spellings(part: &str, side: Side) -> [String; 4] {
    let (full, letter) = match side {
        Side::Right => ("right", "r"),
        Side::Left => ("left", "l"),
    };
    [
        format!("{full}{part}"),
        format!("{part}{full}"),
        format!("{letter}{part}"),
        format!("{part}{letter}"),
    ]
}

/// The ten arm points of one frame, in the track's own frame, or the first joint missing.
pub fn arm_points(frame: &SkeletonFrame, side: Side) -> std::result::Result<ArmPoints, String> {
    let mut points = [DVec3::ZERO; 10];
    for (k, parts) in JOINT_NAMES.iter().enumerate() {
        // The second joint is the other shoulder.
        let joint_side = if k == 1 { side.other() } else { side };
        points[k] = parts
            .iter()
            .flat_map(|p| spellings(p, joint_side))
            .find_map(|n| frame.joints.get(&n).copied())
            .ok_or_else(|| {
                format!(
                    "no {} joint ({:?} side; e.g. {:?})",
                    ARM_POINT_NAMES[k],
                    joint_side,
                    spellings(parts[0], joint_side)[0]
                )
            })?;
    }
    Ok(ArmPoints::from_array(points, None, 0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("xembody-skel-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("keypoints.jsonl");
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn every_spelling_family_is_accepted_and_units_scale() {
        let joints = [
            ("SHOULDER_RIGHT", 1.0),
            ("LShoulder", 2.0),
            ("right_elbow", 3.0),
            ("wrist_r", 4.0),
            ("RightIndexFingerMCP", 5.0),
            ("right-index-pip", 6.0),
            ("right_index_finger_dip", 7.0),
            ("MIDDLE_MCP_RIGHT", 8.0),
            ("r_middle_pip", 9.0),
            ("rmiddledip", 10.0),
        ]
        .map(|(n, v)| format!("\"{n}\": [{v}, 0, 0]"))
        .join(", ");
        let path = write(
            "ok",
            &format!("{{\"timestamp_ms\": 5, \"unit\": \"mm\", \"joints\": {{{joints}, \"nose\": null}}}}\n"),
        );
        let frames = read_frames(&path).unwrap();
        let arm = arm_points(&frames[0], Side::Right).unwrap();
        for (k, p) in arm.to_array().iter().enumerate() {
            assert!((p.x - 0.001 * (k + 1) as f64).abs() < 1e-12, "{k}: {p}");
        }
        let err = arm_points(&frames[0], Side::Left).unwrap_err();
        assert!(err.contains("elbow") && err.contains("Left"), "{err}");
    }

    #[test]
    fn a_bad_unit_names_the_line() {
        let path = write(
            "unit",
            "{\"timestamp_ms\": 5, \"joints\": {}}\n{\"timestamp_ms\": 6, \"unit\": \"in\", \"joints\": {}}\n",
        );
        let err = read_frames(&path).unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("unit"), "{err}");
    }
}
