//! A synthetic recorder: renders demonstrations into a recording folder in the formats the
//! importer reads (MediaPipe landmarks, aligned depth images, ball detections, camera pose,
//! intrinsics), as a depth camera and MediaPipe would have seen them.
//!
//! It exists to test the importer end to end and to try it without a camera. What it
//! renders, and what it leaves out:
//! - the body is not rendered: each used landmark is a disc of [`DISC_RADIUS`] px at its
//!   own depth in the depth image (nearer discs hide farther ones), the rest of the image
//!   is a hole (0). A real depth image holds the skin, a few centimetres in front of the
//!   joint centre; that bias is not modelled here;
//! - the pose's other landmarks are written with visibility 0, the hand's unused ones at
//!   the wrist;
//! - noise, when asked for: Gaussian pixel noise on every landmark and on the ball's
//!   centre, Gaussian noise on the world landmarks (MediaPipe's estimated shape), and
//!   per-pixel stereo depth noise (`platform::camera::StereoDepthNoise`);
//! - the camera samples the demonstrations' 50 Hz frames through a Catmull-Rom spline.

use glam::DVec3;
use nalgebra::Point3;
use std::fmt::Write as _;
use std::path::Path;

use super::ball_detections::write_csv;
use super::depth::{CameraIntrinsics, DepthImage};
use super::mediapipe::{hand_index, pose_index};
use super::{Side, WORLD_FRAME};
use crate::data::channels::{HUMAN_BALL, STEPS};
use crate::data::human::arm::dip_joints;
use crate::data::human::body_frame::{mirror, BodyFrame};
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};
use crate::platform::calibration::HandEye;
use crate::platform::camera::StereoDepthNoise;
use crate::rng::Rng;

/// Radius of a landmark's disc in the depth image, px.
pub const DISC_RADIUS: i64 = 2;
/// Middle-phalanx lengths of the rendered index and middle fingers, m (about 0.13 of a
/// 19 cm hand; the synthetic arm has no DIP joints of its own).
pub const MIDDLE_PHALANX: (f64, f64) = (0.025, 0.028);
/// Time the person stands still before and after each demonstration, s (a recording
/// starts and ends with some rest; the importer needs room around each toss).
pub const REST: f64 = 0.6;
/// Distance between the shoulders of the rendered person, m.
pub const SHOULDER_WIDTH: f64 = 0.36;

/// How a recording is rendered.
#[derive(Clone, Debug)]
pub struct RenderSpec {
    pub intrinsics: CameraIntrinsics,
    /// The camera's pose in the world frame.
    pub camera_pose: HandEye,
    /// Where the person stands: their body frame in the world.
    pub person: BodyFrame,
    /// Camera frames per second.
    pub fps: f64,
    /// Pixel noise of landmarks and ball, px RMS (0 for none).
    pub pixel_sigma: f64,
    /// Noise of MediaPipe's world landmarks (the shape it estimates), m RMS per coordinate.
    pub world_sigma: f64,
    /// Stereo depth noise of the depth images (None for exact depths).
    pub depth_noise: Option<StereoDepthNoise>,
    /// Write depth images (otherwise world landmarks only).
    pub with_depth: bool,
    /// Write 3D keypoint tracks (`keypoints.jsonl`, camera frame, mm) and 3D ball
    /// detections (`ball.jsonl`) instead of MediaPipe landmarks and pixel detections.
    pub keypoint_tracks: bool,
    /// The throwing arm (a left-handed recording is the demonstrations mirrored).
    pub side: Side,
    /// The ball tossed (its radius sets the detections' front-surface depth).
    pub ball: crate::task::Ball,
    /// Camera frames (indices) in which the arm is not detected.
    pub arm_missed: Vec<usize>,
    pub seed: u64,
}

impl RenderSpec {
    /// A D435i colour camera 2.2 m from the person, at their front right (45 degrees), 1.3 m
    /// up, looking at the chest, with the person at the world origin facing +x; exact
    /// measurements, 60 Hz, depth on.
    pub fn bench() -> Result<RenderSpec> {
        let person = BodyFrame {
            forward: DVec3::X,
            left: DVec3::Y,
            origin: DVec3::ZERO,
        };
        let camera_pose =
            HandEye::looking_at(Point3::new(1.85, -1.55, 1.3), Point3::new(0.3, 0.1, 1.15))?;
        let p = crate::platform::camera::Intrinsics::d435i_color_848x480();
        Ok(RenderSpec {
            intrinsics: CameraIntrinsics {
                pinhole: p,
                depth_scale: 0.0001,
            },
            camera_pose,
            person,
            fps: 60.0,
            pixel_sigma: 0.0,
            world_sigma: 0.0,
            depth_noise: None,
            with_depth: true,
            keypoint_tracks: false,
            side: Side::Right,
            ball: crate::task::Ball::Tennis,
            arm_missed: Vec::new(),
            seed: 1,
        })
    }
}

/// What the recording was rendered from.
#[derive(Clone, Debug)]
pub struct RenderedTruth {
    /// Camera frame times, s.
    pub times: Vec<f64>,
    /// Start time of each demonstration, s (its 50 Hz frame k is at `start + k dt`).
    pub starts: Vec<f64>,
    /// Each demonstration's frames (body frame, right arm).
    frames: Vec<Vec<Vec<f32>>>,
    dt: f64,
}

impl RenderedTruth {
    /// The rendered motion's 31 channels at time `t` (body frame of the rendered person,
    /// right arm), or None between demonstrations.
    pub fn channels_at(&self, t: f64) -> Option<Vec<f32>> {
        let d = self.starts.iter().rposition(|s| *s - REST <= t + 1e-9)?;
        let s = (t - self.starts[d]) / self.dt;
        (s <= (STEPS - 1) as f64 + REST / self.dt + 1e-9)
            .then(|| spline(&self.frames[d], s.clamp(0.0, (STEPS - 1) as f64)))
    }
}

/// The 10 arm points and the ball (body frame, right arm) of a 31-channel frame.
fn frame_points(values: &[f32]) -> Result<([DVec3; 7], [f64; 7], DVec3)> {
    let p = |i: usize| {
        DVec3::new(
            values[3 * i] as f64,
            values[3 * i + 1] as f64,
            values[3 * i + 2] as f64,
        )
    };
    let kp = std::array::from_fn(p);
    let angles = std::array::from_fn(|i| values[21 + i] as f64);
    let b = &values[HUMAN_BALL];
    Ok((
        kp,
        angles,
        DVec3::new(b[0] as f64, b[1] as f64, b[2] as f64),
    ))
}

/// A Catmull-Rom spline through 50 Hz frames, at fractional frame `s`.
fn spline(frames: &[Vec<f32>], s: f64) -> Vec<f32> {
    let n = frames.len() as i64;
    let k = (s.floor() as i64).clamp(0, n - 2);
    let u = s - k as f64;
    let at = |i: i64| &frames[i.clamp(0, n - 1) as usize];
    let (p0, p1, p2, p3) = (at(k - 1), at(k), at(k + 1), at(k + 2));
    (0..p1.len())
        .map(|c| {
            let (a, b, cc, d) = (p0[c] as f64, p1[c] as f64, p2[c] as f64, p3[c] as f64);
            let v = 0.5
                * (2.0 * b
                    + (-a + cc) * u
                    + (2.0 * a - 5.0 * b + 4.0 * cc - d) * u * u
                    + (-a + 3.0 * b - 3.0 * cc + d) * u * u * u);
            v as f32
        })
        .collect()
}

fn landmark(pixel: [f64; 2], k: &CameraIntrinsics, visibility: f64) -> String {
    format!(
        "{{\"x\": {}, \"y\": {}, \"z\": 0.0, \"visibility\": {visibility}, \"presence\": {visibility}}}",
        pixel[0] / k.pinhole.width as f64,
        pixel[1] / k.pinhole.height as f64
    )
}

fn world_landmark(p: DVec3, origin: DVec3) -> String {
    let d = p - origin;
    format!(
        "{{\"x\": {}, \"y\": {}, \"z\": {}, \"visibility\": 0.99}}",
        d.x, d.y, d.z
    )
}

/// Renders `demos` (31-channel human trajectories in the body frame, right arm), one
/// after another with [`REST`] of stillness before and after each, into `folder`.
pub fn render_recording(
    folder: &Path,
    demos: &[Trajectory],
    spec: &RenderSpec,
) -> Result<RenderedTruth> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    if spec.with_depth {
        std::fs::create_dir_all(folder.join("depth")).map_err(|e| Error::io(folder, e))?;
    }
    spec.camera_pose
        .write_in(&folder.join("camera_pose.json"), WORLD_FRAME)?;
    crate::fsutil::write_atomic(
        &folder.join("intrinsics.json"),
        spec.intrinsics.to_json().as_bytes(),
    )?;
    let dt = demos
        .first()
        .map(|d| d.dt)
        .ok_or_else(|| Error::invalid("render_recording", "no demonstrations"))?;
    let span = (STEPS - 1) as f64 * dt;
    let starts: Vec<f64> = (0..demos.len())
        .map(|i| REST + i as f64 * (span + 2.0 * REST))
        .collect();
    let frames_of: Vec<Vec<Vec<f32>>> = demos
        .iter()
        .map(|d| (0..d.steps()).map(|k| d.frame(k).to_vec()).collect())
        .collect();
    let end = starts.last().copied().unwrap_or(0.0) + span + REST;
    let count = (end * spec.fps).floor() as usize + 1;
    let mut rng = Rng::new(spec.seed);
    let k = &spec.intrinsics;
    let to_camera = |p: DVec3| {
        let side = match spec.side {
            Side::Right => p,
            Side::Left => mirror(p),
        };
        let w = spec.person.to_world(side);
        spec.camera_pose.to_camera(&Point3::new(w.x, w.y, w.z))
    };
    // The ball's detections are measured as the platform's camera model measures them.
    let ball_camera = crate::platform::camera::DepthCamera::d435i(spec.camera_pose.clone());
    let mut landmarks = String::new();
    let mut balls = Vec::new();
    let mut ball_points = String::new();
    let mut times = Vec::new();
    for f in 0..count {
        let t = f as f64 / spec.fps;
        times.push(t);
        // The demonstration this time falls in, held still at its first and last frames
        // for REST before and after.
        let d = starts
            .iter()
            .rposition(|s| *s - REST <= t + 1e-12)
            .unwrap_or(0);
        let s = ((t - starts[d]) / dt).clamp(0.0, (STEPS - 1) as f64);
        let values = spline(&frames_of[d], s);
        let (kp, angles, ball) = frame_points(&values)?;
        let (index_dip, middle_dip) = dip_joints(&kp, &angles, MIDDLE_PHALANX)?;
        let other_shoulder = kp[0] + SHOULDER_WIDTH * DVec3::Y;
        // The ten points in camera coordinates.
        let points: Vec<Point3<f64>> = [
            kp[0],
            other_shoulder,
            kp[1],
            kp[2],
            kp[3],
            kp[5],
            index_dip,
            kp[4],
            kp[6],
            middle_dip,
        ]
        .iter()
        .map(|p| to_camera(*p))
        .collect();
        let mut pixel = |p: &Point3<f64>| -> Result<[f64; 2]> {
            let px = k.pinhole.project(p).ok_or_else(|| {
                Error::invalid(
                    "render_recording",
                    format!("a landmark is behind the camera at {t:.3} s"),
                )
            })?;
            Ok([
                px[0] + spec.pixel_sigma * rng.normal(),
                px[1] + spec.pixel_sigma * rng.normal(),
            ])
        };
        let pixels: Vec<[f64; 2]> = points.iter().map(&mut pixel).collect::<Result<_>>()?;
        let ball_world = spec.person.to_world(match spec.side {
            Side::Right => ball,
            Side::Left => mirror(ball),
        });
        if let Some((px, depth)) = ball_camera.ideal(
            &Point3::new(ball_world.x, ball_world.y, ball_world.z),
            spec.ball.radius(),
        ) {
            let noisy = [
                px[0] + spec.pixel_sigma * rng.normal(),
                px[1] + spec.pixel_sigma * rng.normal(),
            ];
            let sigma = spec.depth_noise.map_or(0.0, |n| n.sigma(depth));
            balls.push((t, noisy, depth + sigma * rng.normal()));
            let c =
                spec.camera_pose
                    .to_camera(&Point3::new(ball_world.x, ball_world.y, ball_world.z));
            let _ = writeln!(
                ball_points,
                "{{\"timestamp_ms\": {}, \"x\": {}, \"y\": {}, \"z\": {}}}",
                t * 1000.0,
                c.x,
                c.y,
                c.z
            );
        }
        if spec.keypoint_tracks {
            landmarks += &keypoints_json(t, spec.side, &points);
        } else if spec.arm_missed.contains(&f) {
            let _ = writeln!(
                landmarks,
                "{{\"frame\": {f}, \"timestamp_ms\": {}}}",
                t * 1000.0
            );
        } else {
            let shape: Vec<DVec3> = points
                .iter()
                .map(|p| {
                    let noise = DVec3::new(rng.normal(), rng.normal(), rng.normal());
                    DVec3::new(p.x, p.y, p.z) + spec.world_sigma * noise
                })
                .collect();
            landmarks += &frame_json(f, t, spec, &shape, &pixels);
        }
        if spec.with_depth && !spec.keypoint_tracks {
            let image = depth_image(k, &points, &pixels, spec.depth_noise, &mut rng);
            image.write(&folder.join("depth").join(format!("{f:06}.png")))?;
        }
    }
    if spec.keypoint_tracks {
        crate::fsutil::write_atomic(&folder.join("keypoints.jsonl"), landmarks.as_bytes())?;
        crate::fsutil::write_atomic(&folder.join("ball.jsonl"), ball_points.as_bytes())?;
    } else {
        crate::fsutil::write_atomic(&folder.join("landmarks.jsonl"), landmarks.as_bytes())?;
        write_csv(&folder.join("ball.csv"), &balls)?;
    }
    Ok(RenderedTruth {
        times,
        starts,
        frames: frames_of,
        dt,
    })
}

/// One keypoint-track line: the ten points in the camera frame, in mm, named as Azure
/// Kinect names the body joints and MediaPipe the finger joints.
fn keypoints_json(t: f64, side: Side, points: &[Point3<f64>]) -> String {
    let (s, o) = match side {
        Side::Right => ("RIGHT", "LEFT"),
        Side::Left => ("LEFT", "RIGHT"),
    };
    let names = [
        format!("SHOULDER_{s}"),
        format!("SHOULDER_{o}"),
        format!("ELBOW_{s}"),
        format!("WRIST_{s}"),
        format!("{s}_INDEX_FINGER_MCP"),
        format!("{s}_INDEX_FINGER_PIP"),
        format!("{s}_INDEX_FINGER_DIP"),
        format!("{s}_MIDDLE_FINGER_MCP"),
        format!("{s}_MIDDLE_FINGER_PIP"),
        format!("{s}_MIDDLE_FINGER_DIP"),
    ];
    let joints: Vec<String> = names
        .iter()
        .zip(points)
        .map(|(n, p)| format!("\"{n}\": [{}, {}, {}]", p.x * 1e3, p.y * 1e3, p.z * 1e3))
        .collect();
    format!(
        "{{\"timestamp_ms\": {}, \"unit\": \"mm\", \"frame_id\": \"camera\", \"joints\": {{{}}}}}\n",
        t * 1000.0,
        joints.join(", ")
    )
}

/// One landmarks line: pose (the used landmarks visible, the rest not) and one hand;
/// `points` are the camera-frame points the world landmarks are made from.
fn frame_json(
    f: usize,
    t: f64,
    spec: &RenderSpec,
    points: &[DVec3],
    pixels: &[[f64; 2]],
) -> String {
    use pose_index::*;
    let k = &spec.intrinsics;
    let (shoulder, other, elbow, wrist) = match spec.side {
        Side::Right => (RIGHT_SHOULDER, LEFT_SHOULDER, RIGHT_ELBOW, RIGHT_WRIST),
        Side::Left => (LEFT_SHOULDER, RIGHT_SHOULDER, LEFT_ELBOW, LEFT_WRIST),
    };
    let v = |p: &DVec3| *p;
    let pose_of = [(shoulder, 0), (other, 1), (elbow, 2), (wrist, 3)];
    let hidden = landmark([0.0, 0.0], k, 0.0);
    let pose_origin = v(&points[0]);
    let pose: Vec<String> = (0..pose_index::COUNT)
        .map(|i| match pose_of.iter().find(|(id, _)| *id == i) {
            Some((_, j)) => landmark(pixels[*j], k, 0.99),
            None => hidden.clone(),
        })
        .collect();
    let pose_world: Vec<String> = (0..pose_index::COUNT)
        .map(|i| match pose_of.iter().find(|(id, _)| *id == i) {
            Some((_, j)) => world_landmark(v(&points[*j]), pose_origin),
            None => world_landmark(pose_origin, pose_origin),
        })
        .collect();
    use hand_index::*;
    let hand_of = [
        (WRIST, 3),
        (INDEX_MCP, 4),
        (INDEX_PIP, 5),
        (INDEX_DIP, 6),
        (MIDDLE_MCP, 7),
        (MIDDLE_PIP, 8),
        (MIDDLE_DIP, 9),
    ];
    let hand_origin = v(&points[4]);
    let hand_point = |i: usize| {
        hand_of
            .iter()
            .find(|(id, _)| *id == i)
            .map_or(3, |(_, j)| *j)
    };
    let hand: Vec<String> = (0..hand_index::COUNT)
        .map(|i| {
            let l = landmark(pixels[hand_point(i)], k, 0.99);
            // Hand landmarks carry no visibility in MediaPipe.
            l.replace(", \"visibility\": 0.99, \"presence\": 0.99", "")
        })
        .collect();
    let hand_world: Vec<String> = (0..hand_index::COUNT)
        .map(|i| world_landmark(v(&points[hand_point(i)]), hand_origin))
        .collect();
    // MediaPipe labels a right hand in an unmirrored image "Left".
    let label = match spec.side {
        Side::Right => "Left",
        Side::Left => "Right",
    };
    format!(
        "{{\"frame\": {f}, \"timestamp_ms\": {}, \"pose_landmarks\": [[{}]], \"pose_world_landmarks\": [[{}]], \"handedness\": [[{{\"category_name\": \"{label}\", \"score\": 0.98}}]], \"hand_landmarks\": [[{}]], \"hand_world_landmarks\": [[{}]]}}\n",
        t * 1000.0,
        pose.join(", "),
        pose_world.join(", "),
        hand.join(", "),
        hand_world.join(", ")
    )
}

/// The depth image of one frame: a disc per landmark at its depth, nearest in front.
fn depth_image(
    k: &CameraIntrinsics,
    points: &[Point3<f64>],
    pixels: &[[f64; 2]],
    noise: Option<StereoDepthNoise>,
    rng: &mut Rng,
) -> DepthImage {
    let (w, h) = (k.pinhole.width as i64, k.pinhole.height as i64);
    let mut depth = vec![f64::INFINITY; (w * h) as usize];
    for (p, px) in points.iter().zip(pixels) {
        let (cu, cv) = (px[0].floor() as i64, px[1].floor() as i64);
        for v in cv - DISC_RADIUS..=cv + DISC_RADIUS {
            for u in cu - DISC_RADIUS..=cu + DISC_RADIUS {
                let inside = (u - cu).pow(2) + (v - cv).pow(2) <= DISC_RADIUS * DISC_RADIUS;
                if inside && (0..w).contains(&u) && (0..h).contains(&v) {
                    let cell = &mut depth[(v * w + u) as usize];
                    *cell = cell.min(p.z);
                }
            }
        }
    }
    let raw = depth
        .iter()
        .map(|&z| {
            if z.is_finite() {
                let z = z + noise.map_or(0.0, |n| n.sigma(z) * rng.normal());
                (z / k.depth_scale).round().clamp(1.0, u16::MAX as f64) as u16
            } else {
                0
            }
        })
        .collect();
    DepthImage {
        width: k.pinhole.width,
        height: k.pinhole.height,
        raw,
        scale: k.depth_scale,
    }
}
