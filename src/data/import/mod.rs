//! Real human recordings in: tracker output from a depth camera becomes human
//! demonstrations in the dataset's 31 channels.
//!
//! A recording is a folder:
//!
//! | file | required | format |
//! |---|---|---|
//! | `landmarks.jsonl` or `keypoints.jsonl` | one of them | MediaPipe Pose + Hands results ([`mediapipe`]) or 3D keypoint tracks ([`skeleton`]) |
//! | `ball.csv` or `ball.jsonl` | one of them | ball detections ([`ball_detections`]) |
//! | `camera_pose.json` | yes | the camera's pose in the world frame: the calibration file of `platform::calibration` with parent `"world"` |
//! | `intrinsics.json` | with landmarks or pixel detections | RealSense-style intrinsics and depth scale ([`depth`]) |
//! | `depth/<frame>.png` | no | aligned 16-bit depth images ([`depth`]) |
//!
//! Conventions (the importer refuses input that does not fit them):
//! - **Camera frame**: the optical frame, x right, y down, z forward, m.
//! - **World frame** (`camera_pose.json`'s parent, `"world"`): z up against gravity,
//!   the floor at z = 0. The ball's flight model takes gravity along -z.
//! - **Output frame**: the human data's body frame (`human::body_frame`), built from the
//!   two shoulders' mean positions over the recording: x forward, y to the person's left,
//!   z up, the origin on the floor below the throwing shoulder. A left-handed thrower's
//!   recording ([`Side::Left`]) is mirrored through the sagittal plane, so every
//!   demonstration is of a right arm, as the synthetic ones are.
//! - **Clock**: `timestamp_ms` of the landmarks and the detections share one clock; the
//!   output is resampled to 50 Hz ([`resample`]).
//!
//! Steps: per camera frame, the ten arm points ([`ArmPoints`]) in the camera frame, then
//! the world (`camera_pose.json`); the ball's flights found and smoothed through the EKF
//! ([`ball_flight`]); each flight cut into a demonstration ([`segment`]); per 50 Hz frame
//! the seven keypoints, the seven angles (`human::arm::angles_from_keypoints`, as the
//! synthetic data defines them) and the ball.

pub mod arm_points;
pub mod ball_detections;
pub mod ball_flight;
pub mod depth;
pub mod mediapipe;
pub mod render;
pub mod resample;
pub mod segment;
pub mod skeleton;

pub use arm_points::ArmPoints;

use glam::DVec3;
use nalgebra::Point3;
use std::path::{Path, PathBuf};

use self::ball_detections::{BallDetection, BallMeasurement};
use self::ball_flight::{center_from_surface, BallPath, Flight, WorldDetection};
use self::depth::{CameraIntrinsics, DepthFolder, DepthImage};
use self::resample::{FrameSeries, Sample};
use crate::data::channels::{Embodiment, DT, HUMAN_DIM, STEPS};
use crate::data::dataset::{Dataset, ItemInfo};
use crate::data::human::arm::angles_from_keypoints;
use crate::data::human::body_frame::{mirror, BodyFrame};
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};
use crate::platform::ball_tracker::TrackerConfig;
use crate::platform::calibration::HandEye;
use crate::platform::camera::{DepthCamera, Intrinsics};
use crate::task::Ball;
use crate::task::TaskParams;

/// The non-empty lines of a JSON Lines file, each parsed as `T`, with their line numbers
/// (from 1); a line that does not parse is an error naming the file and the line.
pub fn json_lines<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<(usize, T)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map(|v| (i + 1, v))
                .map_err(|e| Error::format(path, format!("line {}: {e}", i + 1)))
        })
        .collect()
}

/// The parent frame of a recording's `camera_pose.json`.
pub const WORLD_FRAME: &str = "world";
/// Frames where the hand tracker's wrist is further than this from the body tracker's are
/// flagged, m.
pub const WRIST_DISAGREEMENT: f64 = 0.04;

/// Which arm throws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Right,
    Left,
}

impl Side {
    /// The other arm.
    pub fn other(self) -> Side {
        match self {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        }
    }
}

/// What the importer cannot read from the files.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImportOptions {
    /// The throwing arm.
    pub side: Side,
    /// The ball tossed (the detections do not say which).
    pub ball: Ball,
    /// Whether the flight model has the ball's air drag (`Ball::air_damping`); the
    /// synthetic human demonstrations are drag-free.
    pub ball_drag: bool,
}

impl ImportOptions {
    /// A right-handed thrower tossing `ball`, with drag.
    pub fn new(ball: Ball) -> ImportOptions {
        ImportOptions {
            side: Side::Right,
            ball,
            ball_drag: true,
        }
    }
}

/// How one demonstration was made.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoSummary {
    /// Its window in the recording, s.
    pub start: f64,
    pub release: f64,
    pub catch: f64,
    /// Camera frames inside the window with arm points.
    pub frames_used: usize,
    /// Camera frames inside the window without arm points, bridged by interpolation.
    pub gaps_filled: usize,
    /// Camera frames inside the window whose two wrists disagree by more than
    /// [`WRIST_DISAGREEMENT`].
    pub wrist_flags: usize,
    /// Arm points inside the window placed from the tracker's shape because their depth
    /// was of something in front of them.
    pub hidden_points: usize,
    /// Ball detections fused and rejected by the tracker in the flight.
    pub ball_fused: usize,
    pub ball_rejected: usize,
    /// RMS distance of the fused detections from the smoothed flight, m.
    pub ball_residual_rms: f64,
}

/// One imported demonstration.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportedDemo {
    /// The 31 channels at 50 Hz, body frame.
    pub trajectory: Trajectory,
    /// The task as estimated from the flight.
    pub task: TaskParams,
    pub summary: DemoSummary,
}

/// A toss that gave no demonstration, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct RejectedToss {
    pub release: f64,
    pub reason: String,
}

/// What a recording gave.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportedRecording {
    pub demos: Vec<ImportedDemo>,
    pub rejected: Vec<RejectedToss>,
    /// Camera frames read, and those with arm points.
    pub frames: usize,
    pub frames_with_arm: usize,
    /// The first frames without arm points and why (at most 5), for the report.
    pub missing_examples: Vec<String>,
}

impl ImportedRecording {
    /// The demonstrations as a human dataset (the items' tasks are the estimates).
    pub fn to_dataset(&self) -> Result<Dataset> {
        if self.demos.is_empty() {
            return Err(Error::invalid(
                "imported recording",
                format!(
                    "no demonstration was imported ({} tosses rejected{})",
                    self.rejected.len(),
                    self.rejected
                        .first()
                        .map(|r| format!("; the first at {:.2} s: {}", r.release, r.reason))
                        .unwrap_or_default()
                ),
            ));
        }
        let info = self
            .demos
            .iter()
            .enumerate()
            .map(|(i, d)| ItemInfo {
                index: i as u64,
                seed: None,
                task: Some(d.task),
                success: true,
                ball: Some(d.task.ball),
            })
            .collect();
        Dataset::new(
            self.demos.iter().map(|d| d.trajectory.clone()).collect(),
            info,
        )
    }
}

/// The files of a recording folder.
#[derive(Clone, Debug)]
pub struct RecordingFiles {
    pub landmarks: Option<PathBuf>,
    pub keypoints: Option<PathBuf>,
    pub ball: PathBuf,
    pub camera_pose: PathBuf,
    pub intrinsics: Option<PathBuf>,
    pub depth: Option<PathBuf>,
}

impl RecordingFiles {
    /// Finds the files of `folder` (module docs); a missing or doubled file is an error
    /// naming it.
    pub fn find(folder: &Path) -> Result<RecordingFiles> {
        if !folder.is_dir() {
            return Err(Error::format(folder, "not a recording folder"));
        }
        let existing = |name: &str| {
            let p = folder.join(name);
            p.exists().then_some(p)
        };
        let one_of = |a: &str, b: &str| match (existing(a), existing(b)) {
            (Some(_), Some(_)) => Err(Error::format(
                folder,
                format!("has both {a} and {b}; keep one"),
            )),
            (x, y) => Ok(x.or(y)),
        };
        let (landmarks, keypoints) = (existing("landmarks.jsonl"), existing("keypoints.jsonl"));
        if landmarks.is_some() == keypoints.is_some() {
            return Err(Error::format(
                folder,
                "needs exactly one of landmarks.jsonl (MediaPipe) and keypoints.jsonl (3D tracks)",
            ));
        }
        let ball = one_of("ball.csv", "ball.jsonl")?
            .ok_or_else(|| Error::format(folder, "has no ball.csv or ball.jsonl"))?;
        let camera_pose = existing("camera_pose.json")
            .ok_or_else(|| Error::format(folder, "has no camera_pose.json"))?;
        Ok(RecordingFiles {
            landmarks,
            keypoints,
            ball,
            camera_pose,
            intrinsics: existing("intrinsics.json"),
            depth: existing("depth"),
        })
    }
}

/// Arm points per camera frame, world frame, with their times.
struct ArmTrack {
    times: Vec<f64>,
    /// Frame index of each (names its depth image).
    frames: Vec<u64>,
    points: Vec<std::result::Result<ArmPoints, String>>,
}

/// Reads and locates the arm in every camera frame.
fn read_arm(
    files: &RecordingFiles,
    options: &ImportOptions,
    pose: &HandEye,
    intrinsics: Option<&CameraIntrinsics>,
    depth: Option<&DepthFolder>,
) -> Result<ArmTrack> {
    let to_world = |p: DVec3| {
        let w = pose.to_base(&Point3::new(p.x, p.y, p.z));
        DVec3::new(w.x, w.y, w.z)
    };
    let mut track = ArmTrack {
        times: Vec::new(),
        frames: Vec::new(),
        points: Vec::new(),
    };
    if let Some(path) = &files.landmarks {
        let intrinsics = intrinsics.ok_or_else(|| {
            Error::format(path, "MediaPipe landmarks need intrinsics.json beside them")
        })?;
        for f in mediapipe::read_frames(path)? {
            let frame = f.frame.unwrap_or(0);
            let image = match depth.and_then(|d| d.path(frame)) {
                Some(p) => Some(DepthImage::read(p, intrinsics)?),
                None => None,
            };
            if depth.is_some() && image.is_none() {
                return Err(Error::format(
                    path,
                    format!("frame {frame} has no depth image in depth/ (depth/{frame:06}.png)"),
                ));
            }
            let points = mediapipe::arm_points(&f, options.side, intrinsics, image.as_ref())
                .map(|a| a.map(to_world))
                .map_err(|e| format!("frame {frame}: {e}"));
            track.times.push(f.timestamp_ms / 1000.0);
            track.frames.push(frame);
            track.points.push(points);
        }
        check_increasing(path, &track.times)?;
    } else if let Some(path) = &files.keypoints {
        for (i, f) in skeleton::read_frames(path)?.iter().enumerate() {
            let points = skeleton::arm_points(f, options.side)
                .map(|a| match f.frame {
                    skeleton::TrackFrame::Camera => a.map(to_world),
                    skeleton::TrackFrame::World => a,
                })
                .map_err(|e| format!("line {}: {e}", i + 1));
            track.times.push(f.timestamp_ms / 1000.0);
            track.frames.push(i as u64);
            track.points.push(points);
        }
        check_increasing(path, &track.times)?;
    }
    Ok(track)
}

fn check_increasing(path: &Path, times: &[f64]) -> Result<()> {
    if let Some(k) = times.windows(2).position(|w| w[1] <= w[0]) {
        return Err(Error::format(
            path,
            format!(
                "frame {} (timestamp_ms {}) does not come after frame {} ({}): timestamps must increase",
                k + 1,
                times[k + 1] * 1000.0,
                k,
                times[k] * 1000.0
            ),
        ));
    }
    Ok(())
}

/// The ball detections in the world frame, with the pixel and depth the tracker fuses.
fn world_detections(
    detections: &[BallDetection],
    camera: &DepthCamera,
    intrinsics: Option<&CameraIntrinsics>,
    depth: Option<&DepthFolder>,
    arm: &ArmTrack,
    ball: Ball,
    path: &Path,
) -> Result<Vec<WorldDetection>> {
    let mut out = Vec::new();
    for d in detections {
        let center_camera = match d.measurement {
            BallMeasurement::Point(p) => p,
            BallMeasurement::Pixel { pixel, depth: z } => {
                let intrinsics = intrinsics.ok_or_else(|| {
                    Error::format(path, "pixel detections need intrinsics.json beside them")
                })?;
                let z = match z {
                    Some(z) => Some(z),
                    None => {
                        // The depth image of the frame exposed at the detection's time.
                        // The frame times increase: the nearest is found by bisection.
                        let k = arm.times.partition_point(|t| *t < d.time - 1e-4);
                        let frame = arm
                            .times
                            .get(k)
                            .filter(|t| (*t - d.time).abs() < 1e-4)
                            .map(|_| arm.frames[k]);
                        match (depth, frame) {
                            (Some(folder), Some(k)) => match folder.path(k) {
                                Some(p) => DepthImage::read(p, intrinsics)?.sample(pixel),
                                None => None,
                            },
                            _ => None,
                        }
                    }
                };
                // Without a depth the detection cannot be placed; it is dropped.
                let Some(z) = z else { continue };
                center_from_surface(intrinsics.pinhole.ray(pixel), z, ball.radius())
            }
        };
        let world = camera.calibration.to_base(&center_camera);
        let Some((pixel, depth)) = camera.ideal(&world, ball.radius()) else {
            continue;
        };
        out.push(WorldDetection {
            time: d.time,
            center: DVec3::new(world.x, world.y, world.z),
            pixel,
            depth,
        });
    }
    Ok(out)
}

/// Imports a recording folder (module docs).
pub fn import_recording(folder: &Path, options: &ImportOptions) -> Result<ImportedRecording> {
    let files = RecordingFiles::find(folder)?;
    let pose = HandEye::read_in(&files.camera_pose, WORLD_FRAME)?;
    let intrinsics = files
        .intrinsics
        .as_deref()
        .map(CameraIntrinsics::read)
        .transpose()?;
    let depth = files.depth.as_deref().map(DepthFolder::list).transpose()?;
    let arm = read_arm(&files, options, &pose, intrinsics.as_ref(), depth.as_ref())?;
    let source = files
        .landmarks
        .clone()
        .or(files.keypoints.clone())
        .unwrap_or_default();
    let frames = arm.times.len();
    let valid: Vec<ArmPoints> = arm
        .points
        .iter()
        .filter_map(|p| p.as_ref().ok())
        .copied()
        .collect();
    let missing_examples: Vec<String> = arm
        .points
        .iter()
        .filter_map(|p| p.as_ref().err().cloned())
        .take(5)
        .collect();
    if valid.is_empty() {
        return Err(Error::format(
            &source,
            format!(
                "no frame of {frames} has the {:?} arm and hand; the first: {}",
                options.side,
                missing_examples
                    .first()
                    .map(String::as_str)
                    .unwrap_or("the file has no frames")
            ),
        ));
    }
    let span = (arm.times[0], arm.times[frames - 1]);
    if span.1 - span.0 < segment::duration() {
        return Err(Error::format(
            &source,
            format!(
                "the recording spans {:.2} s; one demonstration needs {:.2} s",
                span.1 - span.0,
                segment::duration()
            ),
        ));
    }
    // The body frame from the mean shoulders; the throwing shoulder gives the origin.
    let mean = |f: fn(&ArmPoints) -> DVec3| valid.iter().map(f).sum::<DVec3>() / valid.len() as f64;
    let (throwing, other) = (mean(|a| a.shoulder), mean(|a| a.other_shoulder));
    let body = match options.side {
        Side::Right => BodyFrame::from_shoulders(throwing, other)?,
        Side::Left => BodyFrame {
            origin: DVec3::new(throwing.x, throwing.y, 0.0),
            ..BodyFrame::from_shoulders(other, throwing)?
        },
    };
    let to_body = |p: DVec3| match options.side {
        Side::Right => body.to_body(p),
        Side::Left => mirror(body.to_body(p)),
    };

    let series = FrameSeries::new(
        arm.times.clone(),
        arm.points
            .iter()
            .map(|p| p.as_ref().ok().copied())
            .collect(),
    );
    let mut camera = DepthCamera::d435i(pose.clone());
    if let Some(k) = &intrinsics {
        camera.intrinsics = k.pinhole;
    } else {
        // 3D detections only: the tracker's measurement model still needs a pinhole.
        camera.intrinsics = Intrinsics::d435i_color_848x480();
    }
    let detections = ball_detections::read_detections(&files.ball)?;
    let world = world_detections(
        &detections,
        &camera,
        intrinsics.as_ref(),
        depth.as_ref(),
        &arm,
        options.ball,
        &files.ball,
    )?;
    let mut config = TrackerConfig::new(camera, options.ball);
    if !options.ball_drag {
        config.flight.damping = 0.0;
    }
    let path = BallPath::track(&series, &world, &config)?;

    let flights: Vec<(f64, f64)> = path.flights.iter().map(|f| (f.release, f.catch)).collect();
    let mut demos = Vec::new();
    let mut rejected = Vec::new();
    for (i, flight) in path.flights.iter().enumerate() {
        let others: Vec<(f64, f64)> = flights
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, f)| *f)
            .collect();
        let made = segment::window(flight.release, flight.catch, span, &others).and_then(|w| {
            demo(
                &series,
                &arm,
                &path,
                flight,
                &config,
                w,
                &to_body,
                options.ball,
            )
        });
        match made {
            Ok(d) => demos.push(d),
            Err(reason) => rejected.push(RejectedToss {
                release: flight.release,
                reason,
            }),
        }
    }
    Ok(ImportedRecording {
        demos,
        rejected,
        frames,
        frames_with_arm: valid.len(),
        missing_examples,
    })
}

/// One demonstration from its window.
#[allow(clippy::too_many_arguments)]
fn demo(
    series: &FrameSeries<ArmPoints>,
    arm: &ArmTrack,
    path: &BallPath,
    flight: &Flight,
    config: &TrackerConfig,
    window: segment::Window,
    to_body: &dyn Fn(DVec3) -> DVec3,
    ball: Ball,
) -> std::result::Result<ImportedDemo, String> {
    let mut values = Vec::with_capacity(STEPS * HUMAN_DIM);
    let mut ball_body = Vec::with_capacity(STEPS);
    for k in 0..STEPS {
        let t = window.start + k as f64 * DT;
        let a = match series.at(t) {
            Sample::Value { value, .. } => value,
            Sample::Gap { frames, from } => {
                return Err(format!(
                    "the arm is missing for {frames} camera frames from {from:.3} s (at most {} are filled)",
                    resample::MAX_GAP_FRAMES
                ))
            }
            Sample::Outside => return Err(format!("the arm is not known at {t:.3} s")),
        };
        let b = path
            .at(t, &a)
            .ok_or_else(|| format!("the ball is not known at {t:.3} s (no detection near it)"))?;
        let p = a.map(to_body);
        let keypoints = [
            p.shoulder,
            p.elbow,
            p.wrist,
            p.index_mcp,
            p.middle_mcp,
            p.index_pip,
            p.middle_pip,
        ];
        let angles = angles_from_keypoints(&keypoints, p.index_dip, p.middle_dip)
            .map_err(|e| format!("at {t:.3} s: {e}"))?;
        let b = to_body(b);
        ball_body.push(b);
        values.extend(
            keypoints
                .iter()
                .flat_map(|q| q.to_array())
                .map(|v| v as f32),
        );
        values.extend(angles.iter().map(|&v| v as f32));
        values.extend(b.to_array().map(|v| v as f32));
    }
    let trajectory = Trajectory::new(Embodiment::Human, DT, values).map_err(|e| e.to_string())?;
    let end = window.start + segment::duration();
    let inside = |t: &&f64| (window.start..=end).contains(*t);
    let in_window: Vec<usize> = (0..arm.times.len())
        .filter(|&k| inside(&&arm.times[k]))
        .collect();
    let frames_used = in_window.iter().filter(|&&k| arm.points[k].is_ok()).count();
    let wrist_flags = in_window
        .iter()
        .filter(|&&k| {
            arm.points[k]
                .as_ref()
                .ok()
                .and_then(ArmPoints::wrist_disagreement)
                .is_some_and(|d| d > WRIST_DISAGREEMENT)
        })
        .count();
    let hidden_points = in_window
        .iter()
        .filter_map(|&k| arm.points[k].as_ref().ok())
        .map(|a| a.from_shape)
        .sum();
    // The task: release speed from the flight, lift above the hold (the ball's median
    // height in the window's first 0.4 s, before any toss starts), sideways travel.
    let (_, v_release) = flight.state(config, flight.release);
    let release_pos = to_body(flight.state(config, flight.release).0);
    let catch_pos = to_body(flight.state(config, flight.catch).0);
    let hold_frames = (0.4 / DT) as usize;
    let mut hold: Vec<f64> = ball_body[..hold_frames].iter().map(|b| b.z).collect();
    hold.sort_by(f64::total_cmp);
    let task = TaskParams {
        ball,
        release_speed: v_release.z,
        release_lift: release_pos.z - hold[hold.len() / 2],
        lateral_offset: catch_pos.y - release_pos.y,
        release_phase: window.release_phase,
    };
    Ok(ImportedDemo {
        trajectory,
        task,
        summary: DemoSummary {
            start: window.start,
            release: flight.release,
            catch: flight.catch,
            frames_used,
            gaps_filled: in_window.len() - frames_used,
            wrist_flags,
            hidden_points,
            ball_fused: flight.fused,
            ball_rejected: flight.rejected,
            ball_residual_rms: flight.residual_rms,
        },
    })
}
