//! MediaPipe Pose and Hands results, one JSON object per camera frame (JSON Lines).
//!
//! Each line is the union of the fields of MediaPipe Tasks' `PoseLandmarkerResult` and
//! `HandLandmarkerResult` (their names do not collide) plus a timestamp, so a recorder
//! only dumps them:
//!
//! ```json
//! {"frame": 12, "timestamp_ms": 400.0,
//!  "pose_landmarks": [[{"x": 0.51, "y": 0.32, "z": -0.2, "visibility": 0.99, "presence": 0.99}, ...33]],
//!  "pose_world_landmarks": [[{"x": 0.1, "y": -0.4, "z": -0.1, "visibility": 0.99}, ...33]],
//!  "handedness": [[{"category_name": "Left", "score": 0.97}]],
//!  "hand_landmarks": [[{"x": 0.6, "y": 0.4, "z": -0.01}, ...21]],
//!  "hand_world_landmarks": [[{"x": 0.01, "y": 0.02, "z": 0.0}, ...21]]}
//! ```
//!
//! - `frame` (optional, else the line's index) names the frame's depth image.
//! - Image landmarks are normalised: `x` by the image width, `y` by its height.
//! - World landmarks are metres in MediaPipe's camera-aligned axes (x right, y down, z away
//!   from the camera), hip-centred for the pose and hand-centred for a hand. Only their
//!   shape is used: their position comes from the image landmarks (see [`arm_points`]).
//! - A pose landmark counts only with `visibility` and `presence` (where given) at least
//!   [`MIN_VISIBILITY`].
//! - With depth, a pose landmark hidden behind another (its depth far from where the
//!   world landmarks' shape puts it) is taken from that shape ([`HIDDEN_GAP`]). The hand's
//!   joints are a few pixels apart, so their depths mix: the hand's world landmarks give
//!   its shape, placed by the median offset of its deprojected landmarks.
//! - The hand used is the detected hand whose wrist is nearest, in the image, to the
//!   pose's wrist of the throwing arm. MediaPipe's `handedness` labels assume a mirrored
//!   (selfie) image, so a depth camera's unmirrored image gives the opposite label; the
//!   label is therefore not trusted, only reported.

use glam::DVec3;
use nalgebra::{Matrix3, Point3, Vector3};
use serde::Deserialize;
use std::path::Path;

use super::arm_points::ArmPoints;
use super::depth::{CameraIntrinsics, DepthImage};
use super::Side;
use crate::error::{Error, Result};

/// Pose landmark indices used (MediaPipe Pose's 33-point topology).
pub mod pose_index {
    pub const LEFT_SHOULDER: usize = 11;
    pub const RIGHT_SHOULDER: usize = 12;
    pub const LEFT_ELBOW: usize = 13;
    pub const RIGHT_ELBOW: usize = 14;
    pub const LEFT_WRIST: usize = 15;
    pub const RIGHT_WRIST: usize = 16;
    /// Landmarks in a pose.
    pub const COUNT: usize = 33;
}

/// Hand landmark indices used (MediaPipe Hands' 21-point topology).
pub mod hand_index {
    pub const WRIST: usize = 0;
    pub const INDEX_MCP: usize = 5;
    pub const INDEX_PIP: usize = 6;
    pub const INDEX_DIP: usize = 7;
    pub const MIDDLE_MCP: usize = 9;
    pub const MIDDLE_PIP: usize = 10;
    pub const MIDDLE_DIP: usize = 11;
    /// Landmarks in a hand.
    pub const COUNT: usize = 21;
}

/// Lowest visibility and presence of a pose landmark that is used.
pub const MIN_VISIBILITY: f64 = 0.5;
/// Largest image distance between the pose's wrist and a hand's wrist for that hand to be
/// the throwing hand, in normalised image units (a tenth of the image).
pub const MAX_HAND_TO_POSE_WRIST: f64 = 0.1;

/// One landmark as MediaPipe reports it.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct Landmark {
    pub x: f64,
    pub y: f64,
    #[serde(default)]
    pub z: f64,
    #[serde(default)]
    pub visibility: Option<f64>,
    #[serde(default)]
    pub presence: Option<f64>,
}

impl Landmark {
    fn usable(&self) -> bool {
        let ok = |v: Option<f64>| v.is_none_or(|v| v >= MIN_VISIBILITY);
        self.x.is_finite()
            && self.y.is_finite()
            && self.z.is_finite()
            && ok(self.visibility)
            && ok(self.presence)
    }

    fn vector(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z)
    }
}

/// A handedness category.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct Category {
    #[serde(default)]
    pub category_name: Option<String>,
    pub score: f64,
}

/// One line of the file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct MediaPipeFrame {
    /// Frame index (names the depth image); the line index where absent.
    #[serde(default)]
    pub frame: Option<u64>,
    pub timestamp_ms: f64,
    #[serde(default)]
    pub pose_landmarks: Vec<Vec<Landmark>>,
    #[serde(default)]
    pub pose_world_landmarks: Vec<Vec<Landmark>>,
    #[serde(default)]
    pub handedness: Vec<Vec<Category>>,
    #[serde(default)]
    pub hand_landmarks: Vec<Vec<Landmark>>,
    #[serde(default)]
    pub hand_world_landmarks: Vec<Vec<Landmark>>,
}

/// Reads a JSON Lines file of [`MediaPipeFrame`]s, checking each line's shape: the
/// landmark counts, finite timestamps, one world list per image list. Errors name the
/// file, the line and the field.
pub fn read_frames(path: &Path) -> Result<Vec<MediaPipeFrame>> {
    let mut frames = Vec::new();
    for (line, mut f) in super::json_lines::<MediaPipeFrame>(path)? {
        let at = |reason: String| Error::format(path, format!("line {line}: {reason}"));
        f.frame.get_or_insert(line as u64 - 1);
        if !f.timestamp_ms.is_finite() {
            return Err(at(format!("timestamp_ms is {}", f.timestamp_ms)));
        }
        for (name, lists, count) in [
            ("pose_landmarks", &f.pose_landmarks, pose_index::COUNT),
            (
                "pose_world_landmarks",
                &f.pose_world_landmarks,
                pose_index::COUNT,
            ),
            ("hand_landmarks", &f.hand_landmarks, hand_index::COUNT),
            (
                "hand_world_landmarks",
                &f.hand_world_landmarks,
                hand_index::COUNT,
            ),
        ] {
            if let Some(l) = lists.iter().find(|l| l.len() != count) {
                return Err(at(format!(
                    "{name} has a list of {} landmarks; MediaPipe gives {count}",
                    l.len()
                )));
            }
        }
        if !f.pose_world_landmarks.is_empty()
            && f.pose_world_landmarks.len() != f.pose_landmarks.len()
        {
            return Err(at(
                "pose_world_landmarks and pose_landmarks list different poses".into(),
            ));
        }
        if !f.hand_world_landmarks.is_empty()
            && f.hand_world_landmarks.len() != f.hand_landmarks.len()
        {
            return Err(at(
                "hand_world_landmarks and hand_landmarks list different hands".into(),
            ));
        }
        frames.push(f);
    }
    Ok(frames)
}

/// Why a frame gives no arm.
pub type Missing = String;

/// The ten arm points of one frame in the camera's optical frame (x right, y down,
/// z forward, m), or why the frame has none.
///
/// With a depth image, each landmark is deprojected through its robust depth sample.
/// Without one, the world landmarks give the shape and the image landmarks the position:
/// the translation that puts every world landmark on its pixel's ray, in least squares
/// (metric scale is then MediaPipe's model's guess).
pub fn arm_points(
    frame: &MediaPipeFrame,
    side: Side,
    intrinsics: &CameraIntrinsics,
    depth: Option<&DepthImage>,
) -> std::result::Result<ArmPoints, Missing> {
    use pose_index::*;
    let pose = frame.pose_landmarks.first().ok_or("no pose detected")?;
    let (shoulder, other, elbow, wrist) = match side {
        Side::Right => (RIGHT_SHOULDER, LEFT_SHOULDER, RIGHT_ELBOW, RIGHT_WRIST),
        Side::Left => (LEFT_SHOULDER, RIGHT_SHOULDER, LEFT_ELBOW, LEFT_WRIST),
    };
    let pose_ids = [shoulder, other, elbow, wrist];
    for (id, name) in pose_ids
        .iter()
        .zip(["shoulder", "other shoulder", "elbow", "wrist"])
    {
        if !pose[*id].usable() {
            return Err(format!(
                "pose {name} (landmark {id}) not visible: visibility {:?}, presence {:?}",
                pose[*id].visibility, pose[*id].presence
            ));
        }
    }
    let hand_number = nearest_hand(frame, &pose[wrist])?;
    let hand = &frame.hand_landmarks[hand_number];
    use hand_index::*;
    let hand_ids = [
        WRIST, INDEX_MCP, INDEX_PIP, INDEX_DIP, MIDDLE_MCP, MIDDLE_PIP, MIDDLE_DIP,
    ];
    let size = |l: &Landmark| {
        [
            l.x * intrinsics.pinhole.width as f64,
            l.y * intrinsics.pinhole.height as f64,
        ]
    };
    let world_pose = frame.pose_world_landmarks.first();
    let world_hand = frame.hand_world_landmarks.get(hand_number);
    let mut from_shape = 0;
    let located: Vec<Point3<f64>> = match depth {
        Some(image) => {
            let sample = |l: &Landmark| {
                image
                    .sample(size(l))
                    .map(|z| intrinsics.deproject(size(l), z))
            };
            let pose_depth = pose_ids.map(|i| sample(&pose[i]));
            let hand_depth = hand_ids.map(|i| sample(&hand[i]));
            match (world_pose, world_hand) {
                (Some(wp), Some(wh)) => {
                    let (p, np) = reconcile(&pose_depth, &pose_ids.map(|i| wp[i].vector()))
                        .ok_or("fewer than two pose landmarks have a depth")?;
                    // The hand's joints are 1-2 cm apart, a few pixels in the image, so
                    // their depth windows mix neighbouring joints: the hand's depth places
                    // its shape (the median offset), and the shape gives the joints.
                    let shape = hand_ids.map(|i| wh[i].vector());
                    let h = place_by_median(&hand_depth, &shape)
                        .ok_or("fewer than two hand landmarks have a depth")?;
                    from_shape = np;
                    p.into_iter().chain(h).collect()
                }
                _ => pose_depth
                    .iter()
                    .zip(pose_ids.iter().map(|i| ("pose", *i)))
                    .chain(hand_depth.iter().zip(hand_ids.iter().map(|i| ("hand", *i))))
                    .map(|(p, (what, i))| {
                        p.ok_or_else(|| format!("no depth at {what} landmark {i}"))
                    })
                    .collect::<std::result::Result<_, Missing>>()?,
            }
        }
        None => {
            let world_pose = world_pose.ok_or("no depth image and no pose_world_landmarks")?;
            let world_hand = world_hand.ok_or("no depth image and no hand_world_landmarks")?;
            let pose_points = place_on_rays(
                &pose_ids.map(|i| world_pose[i].vector()),
                &pose_ids.map(|i| intrinsics.unit_ray(size(&pose[i]))),
            )
            .ok_or("the pose's world landmarks do not fit their pixels")?;
            let hand_points = place_on_rays(
                &hand_ids.map(|i| world_hand[i].vector()),
                &hand_ids.map(|i| intrinsics.unit_ray(size(&hand[i]))),
            )
            .ok_or("the hand's world landmarks do not fit their pixels")?;
            pose_points.into_iter().chain(hand_points).collect()
        }
    };
    let v = |p: &Point3<f64>| DVec3::new(p.x, p.y, p.z);
    let p: Vec<DVec3> = located.iter().map(v).collect();
    Ok(ArmPoints {
        shoulder: p[0],
        other_shoulder: p[1],
        elbow: p[2],
        wrist: p[4],
        index_mcp: p[5],
        index_pip: p[6],
        index_dip: p[7],
        middle_mcp: p[8],
        middle_pip: p[9],
        middle_dip: p[10],
        body_wrist: Some(p[3]),
        from_shape,
    })
}

/// The component-wise median of `deprojected - shape` over the landmarks with a depth
/// (None with fewer than two).
fn median_offset<const N: usize>(
    deprojected: &[Option<Point3<f64>>; N],
    shape: &[Vector3<f64>; N],
) -> Option<Vector3<f64>> {
    let offsets: Vec<Vector3<f64>> = deprojected
        .iter()
        .zip(shape)
        .filter_map(|(d, s)| d.map(|d| d.coords - s))
        .collect();
    if offsets.len() < 2 {
        return None;
    }
    let median = |axis: usize| {
        let mut v: Vec<f64> = offsets.iter().map(|o| o[axis]).collect();
        v.sort_by(f64::total_cmp);
        // The mean of the two middle values for an even count.
        let n = v.len();
        0.5 * (v[(n - 1) / 2] + v[n / 2])
    };
    Some(Vector3::new(median(0), median(1), median(2)))
}

/// The shape placed by the median offset of the landmarks with a depth.
fn place_by_median<const N: usize>(
    deprojected: &[Option<Point3<f64>>; N],
    shape: &[Vector3<f64>; N],
) -> Option<Vec<Point3<f64>>> {
    let t = median_offset(deprojected, shape)?;
    Some(shape.iter().map(|s| Point3::from(s + t)).collect())
}

/// Landmarks whose depth lies further than this from where the world landmarks' shape
/// puts them are taken as hidden (the depth is of whatever is in front), m.
pub const HIDDEN_GAP: f64 = 0.05;

/// Deprojected landmarks checked against the world landmarks' shape: the shape is placed
/// by the median offset of the landmarks that have a depth, and a landmark without a
/// depth, or more than [`HIDDEN_GAP`] from its place in the shape, is taken from the
/// shape. Returns the points and how many came from the shape; None with fewer than two
/// depths.
fn reconcile<const N: usize>(
    deprojected: &[Option<Point3<f64>>; N],
    shape: &[Vector3<f64>; N],
) -> Option<(Vec<Point3<f64>>, usize)> {
    let t = median_offset(deprojected, shape)?;
    let mut from_shape = 0;
    let points = deprojected
        .iter()
        .zip(shape)
        .map(|(d, s)| {
            let placed = Point3::from(s + t);
            match d {
                Some(d) if (d - placed).norm() <= HIDDEN_GAP => *d,
                _ => {
                    from_shape += 1;
                    placed
                }
            }
        })
        .collect();
    Some((points, from_shape))
}

/// The index of the detected hand whose wrist is nearest the pose's wrist in the image.
fn nearest_hand(
    frame: &MediaPipeFrame,
    pose_wrist: &Landmark,
) -> std::result::Result<usize, Missing> {
    let (best, distance) = frame
        .hand_landmarks
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let w = &h[hand_index::WRIST];
            (i, (w.x - pose_wrist.x).hypot(w.y - pose_wrist.y))
        })
        .filter(|(_, d)| d.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or("no hand detected")?;
    if distance > MAX_HAND_TO_POSE_WRIST {
        return Err(format!(
            "the nearest detected hand's wrist is {distance:.3} image widths from the pose's wrist (at most {MAX_HAND_TO_POSE_WRIST})"
        ));
    }
    Ok(best)
}

/// The camera-frame points `shape + t` for the translation `t` that puts each point on
/// its unit ray in least squares: `sum_i (I - r_i r_i^T) (s_i + t) = 0`. None for fewer
/// than two independent rays.
fn place_on_rays<const N: usize>(
    shape: &[Vector3<f64>; N],
    rays: &[Vector3<f64>; N],
) -> Option<Vec<Point3<f64>>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (s, r) in shape.iter().zip(rays) {
        let perp = Matrix3::identity() - r * r.transpose();
        a += perp;
        b -= perp * s;
    }
    let t = a.try_inverse()? * b;
    t.iter()
        .all(|v| v.is_finite())
        .then(|| shape.iter().map(|s| Point3::from(s + t)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_landmarks_are_placed_on_their_rays() {
        let truth = [
            Vector3::new(0.1, -0.3, 1.6),
            Vector3::new(-0.2, -0.3, 1.7),
            Vector3::new(0.15, 0.0, 1.5),
        ];
        let rays = truth.map(|p| p.normalize());
        // MediaPipe's hip-centred shape: the same points about another origin.
        let origin = Vector3::new(0.0, 0.2, 1.65);
        let shape = truth.map(|p| p - origin);
        let placed = place_on_rays(&shape, &rays).unwrap();
        for (p, t) in placed.iter().zip(truth) {
            assert!((p.coords - t).norm() < 1e-9, "{p} vs {t}");
        }
    }

    #[test]
    fn a_wrong_landmark_count_names_the_line_and_field() {
        let dir = std::env::temp_dir().join(format!("xembody-mp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("landmarks.jsonl");
        let lm = r#"{"x": 0.5, "y": 0.5, "z": 0.0}"#;
        let short = vec![lm; 20].join(",");
        std::fs::write(
            &path,
            format!("{{\"timestamp_ms\": 0}}\n{{\"timestamp_ms\": 33, \"hand_landmarks\": [[{short}]]}}\n"),
        )
        .unwrap();
        let err = read_frames(&path).unwrap_err().to_string();
        assert!(
            err.contains("landmarks.jsonl")
                && err.contains("line 2")
                && err.contains("hand_landmarks"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
