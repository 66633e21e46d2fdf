//! The importer of real human recordings, end to end: synthetic demonstrations rendered as
//! a depth camera and MediaPipe would record them, imported back into the 31 channels.

use std::path::{Path, PathBuf};
use xembody::data::human::{simulate_demo, CameraModel};
use xembody::data::import::render::{render_recording, RenderSpec, RenderedTruth};
use xembody::data::import::{import_recording, ImportOptions, ImportedRecording, Side};
use xembody::data::{TaskParams, Trajectory, HUMAN_DIM};
use xembody::platform::camera::StereoDepthNoise;
use xembody::rng::Rng;
use xembody::sim::Ball;

fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("xembody-import-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// `n` noise-free synthetic demonstrations in the body frame (no camera rig spread).
fn demos(n: usize, ball: Ball, seed: u64) -> Vec<Trajectory> {
    let camera = CameraModel {
        yaw_range: 0.0,
        tilt_sigma: 0.0,
        offset_range: 0.0,
        ..CameraModel::default().noiseless()
    };
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            let task = TaskParams {
                release_phase: 0.38,
                ..TaskParams::sample(&mut rng, ball)
            };
            simulate_demo(&task, &camera, &mut rng).unwrap().trajectory
        })
        .collect()
}

fn options(side: Side) -> ImportOptions {
    ImportOptions {
        side,
        // The synthetic flights are drag-free.
        ball_drag: false,
        ..ImportOptions::new(Ball::Tennis)
    }
}

/// RMS errors of the imported demonstrations against the rendered truth: keypoints (m),
/// angles (rad), ball (m), over every imported frame that lies inside a rendered one.
struct Errors {
    keypoints: f64,
    angles: f64,
    finger_angles: f64,
    ball: f64,
    frames: usize,
}

fn errors(imported: &ImportedRecording, truth: &RenderedTruth) -> Errors {
    // The importer's body frame: the mean shoulders over the camera frames. The rendered
    // person faces +x with the left shoulder straight to the left, so only the origin
    // (the mean right shoulder's x and y) differs from the rendered body frame.
    let shoulders: Vec<Vec<f32>> = truth
        .times
        .iter()
        .filter_map(|t| truth.channels_at(*t))
        .collect();
    let ox = shoulders.iter().map(|c| c[0] as f64).sum::<f64>() / shoulders.len() as f64;
    let oy = shoulders.iter().map(|c| c[1] as f64).sum::<f64>() / shoulders.len() as f64;
    let (mut kp, mut ang, mut fing, mut ball, mut frames) = (0.0, 0.0, 0.0, 0.0, 0);
    for d in &imported.demos {
        for k in 0..d.trajectory.steps() {
            let t = d.summary.start + k as f64 * d.trajectory.dt;
            let Some(want) = truth.channels_at(t) else {
                continue;
            };
            let got = d.trajectory.frame(k);
            frames += 1;
            for c in 0..HUMAN_DIM {
                // Position channels are xyz triples from channel 0 (keypoints) and 28 (ball).
                let shift = match c {
                    0..21 | 28..31 => [ox, oy, 0.0][(c - if c < 21 { 0 } else { 28 }) % 3],
                    _ => 0.0,
                };
                let e = (got[c] as f64 - (want[c] as f64 - shift)).powi(2);
                if std::env::var("XEMBODY_DEBUG_IMPORT").is_ok() && c >= 28 && e > 1e-6 {
                    eprintln!(
                        "t {t:.3} k {k} c {c} got {} want {}",
                        got[c],
                        want[c] as f64 - shift
                    );
                }
                match c {
                    0..21 => kp += e,
                    21..24 => ang += e,
                    24..28 => fing += e,
                    _ => ball += e,
                }
            }
        }
    }
    let n = frames as f64;
    Errors {
        keypoints: (kp / (21.0 * n)).sqrt(),
        angles: (ang / (3.0 * n)).sqrt(),
        finger_angles: (fing / (4.0 * n)).sqrt(),
        ball: (ball / (3.0 * n)).sqrt(),
        frames,
    }
}

/// One toss rendered with `spec` comes back as one demonstration within a millimetre.
fn one_toss_within_a_millimetre(name: &str, spec: &RenderSpec) {
    let (imported, e) = round_trip(name, spec, 1);
    assert_eq!(imported.demos.len(), 1, "{:?}", imported.rejected);
    assert!(
        e.keypoints < 1e-3 && e.ball < 1e-3,
        "{} {}",
        e.keypoints,
        e.ball
    );
}

fn round_trip(name: &str, spec: &RenderSpec, n: usize) -> (ImportedRecording, Errors) {
    let dir = folder(name);
    let truth = render_recording(&dir, &demos(n, Ball::Tennis, 3), spec).unwrap();
    let start = std::time::Instant::now();
    let imported = import_recording(&dir, &options(spec.side)).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    let e = errors(&imported, &truth);
    println!(
        "{name}: {} demos of {n}, {} camera frames in {seconds:.2} s ({:.0} frames/s); RMS keypoints {:.2} mm, arm angles {:.2} mrad, finger angles {:.2} mrad, ball {:.2} mm over {} frames; rejected {:?}",
        imported.demos.len(),
        imported.frames,
        imported.frames as f64 / seconds,
        e.keypoints * 1e3,
        e.angles * 1e3,
        e.finger_angles * 1e3,
        e.ball * 1e3,
        e.frames,
        imported.rejected
    );
    for d in &imported.demos {
        println!("  {:?}; task {:?}", d.summary, d.task);
    }
    std::fs::remove_dir_all(&dir).unwrap();
    (imported, e)
}

#[test]
fn three_tosses_round_trip_through_landmarks_and_depth_within_a_millimetre() {
    let (imported, e) = round_trip("exact", &RenderSpec::bench().unwrap(), 3);
    assert_eq!(imported.demos.len(), 3, "{:?}", imported.rejected);
    assert!(e.frames > 3 * 120, "{}", e.frames);
    assert!(e.keypoints < 1e-3, "keypoints {} m", e.keypoints);
    assert!(e.ball < 1e-3, "ball {} m", e.ball);
    assert!(e.angles < 5e-3, "angles {} rad", e.angles);
    for d in &imported.demos {
        assert_eq!(d.summary.gaps_filled, 0);
        assert_eq!(d.summary.wrist_flags, 0);
        // The estimated task is that of a toss like the synthetic ones.
        assert!((1.0..1.45).contains(&d.task.release_speed), "{:?}", d.task);
        assert!(
            (0.33..=0.43).contains(&d.task.release_phase),
            "{:?}",
            d.task
        );
    }
    let dataset = imported.to_dataset().unwrap();
    assert_eq!(dataset.len(), 3);
}

#[test]
fn without_depth_the_world_landmarks_give_the_same_channels() {
    let spec = RenderSpec {
        with_depth: false,
        ..RenderSpec::bench().unwrap()
    };
    one_toss_within_a_millimetre("world", &spec);
}

#[test]
fn keypoint_tracks_and_3d_ball_detections_give_the_same_channels() {
    let spec = RenderSpec {
        keypoint_tracks: true,
        ..RenderSpec::bench().unwrap()
    };
    one_toss_within_a_millimetre("tracks", &spec);
}

#[test]
fn with_camera_noise_the_error_stays_near_the_noise() {
    // 5 mm on MediaPipe's world landmarks is an assumption (Google publishes no figure we
    // could cite for them).
    let spec = RenderSpec {
        pixel_sigma: 1.0,
        world_sigma: 0.005,
        depth_noise: Some(StereoDepthNoise::d435i()),
        ..RenderSpec::bench().unwrap()
    };
    let (imported, e) = round_trip("noisy", &spec, 2);
    assert_eq!(imported.demos.len(), 2, "{:?}", imported.rejected);
    // 1 px at 2.2 m is 3.6 mm sideways; the stereo depth error there is 17 mm per pixel,
    // about 4 mm after the window's median; the hand's shape has the world landmarks' 5 mm.
    assert!(e.keypoints < 0.01, "keypoints {} m", e.keypoints);
    assert!(e.ball < 0.01, "ball {} m", e.ball);
}

#[test]
fn a_left_handed_recording_is_mirrored_into_a_right_arm() {
    let spec = RenderSpec {
        side: Side::Left,
        ..RenderSpec::bench().unwrap()
    };
    one_toss_within_a_millimetre("left", &spec);
}

/// A one-toss recording with the arm missed in camera frames `missed`.
fn with_gap(name: &str, missed: std::ops::Range<usize>) -> ImportedRecording {
    let dir = folder(name);
    let spec = RenderSpec {
        arm_missed: missed.collect(),
        ..RenderSpec::bench().unwrap()
    };
    render_recording(&dir, &demos(1, Ball::Tennis, 3), &spec).unwrap();
    let imported = import_recording(&dir, &options(Side::Right)).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    imported
}

#[test]
fn a_gap_of_five_frames_is_filled_and_one_of_six_rejects_the_toss() {
    // Frames 40-44 at 60 Hz: 0.67-0.73 s, inside the demonstration, before the toss.
    let filled = with_gap("gap5", 40..45);
    assert_eq!(filled.demos.len(), 1, "{:?}", filled.rejected);
    assert_eq!(filled.demos[0].summary.gaps_filled, 5);
    let rejected = with_gap("gap6", 40..46);
    assert!(rejected.demos.is_empty());
    let reason = &rejected.rejected[0].reason;
    assert!(reason.contains("missing for 6 camera frames"), "{reason}");
}

/// Renders one toss, lets `spoil` change the folder, and returns the import's error.
fn spoiled(name: &str, spoil: impl Fn(&Path)) -> String {
    let dir = folder(name);
    render_recording(
        &dir,
        &demos(1, Ball::Tennis, 3),
        &RenderSpec::bench().unwrap(),
    )
    .unwrap();
    spoil(&dir);
    let err = import_recording(&dir, &options(Side::Right))
        .and_then(|r| r.to_dataset().map(|_| ()))
        .unwrap_err()
        .to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    err
}

fn edit_lines(path: &Path, edit: impl Fn(usize, &str) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    let out: Vec<String> = text.lines().enumerate().map(|(i, l)| edit(i, l)).collect();
    std::fs::write(path, out.join("\n") + "\n").unwrap();
}

#[test]
fn bad_recordings_name_the_file_frame_and_field() {
    let hands = spoiled("nohand", |d| {
        edit_lines(&d.join("landmarks.jsonl"), |_, l| {
            let cut = l.find(", \"handedness\"").unwrap_or(l.len());
            format!("{}}}", &l[..cut].trim_end_matches('}'))
        })
    });
    assert!(
        hands.contains("landmarks.jsonl") && hands.contains("no hand detected"),
        "{hands}"
    );

    let backwards = spoiled("backwards", |d| {
        edit_lines(&d.join("landmarks.jsonl"), |i, l| {
            if i == 10 {
                l.replace("\"timestamp_ms\": ", "\"timestamp_ms\": -")
            } else {
                l.to_string()
            }
        })
    });
    assert!(
        backwards.contains("landmarks.jsonl") && backwards.contains("frame 10"),
        "{backwards}"
    );

    let size = spoiled("size", |d| {
        let path = d.join("intrinsics.json");
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, text.replace("\"width\": 848", "\"width\": 640")).unwrap();
    });
    assert!(
        size.contains("000000.png") && size.contains("aligned"),
        "{size}"
    );

    let scale = spoiled("scale", |d| {
        let path = d.join("intrinsics.json");
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(
            &path,
            text.replace("\"depth_scale\": 0.0001", "\"depth_scale\": 0"),
        )
        .unwrap();
    });
    assert!(
        scale.contains("intrinsics.json") && scale.contains("depth_scale"),
        "{scale}"
    );

    let nan = spoiled("nan", |d| {
        edit_lines(&d.join("ball.csv"), |i, l| {
            if i == 3 {
                let mut cells: Vec<&str> = l.split(',').collect();
                cells[1] = "NaN";
                cells.join(",")
            } else {
                l.to_string()
            }
        })
    });
    assert!(
        nan.contains("ball.csv") && nan.contains("line 4") && nan.contains("u is NaN"),
        "{nan}"
    );

    let short = spoiled("short", |d| {
        let path = d.join("landmarks.jsonl");
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().take(60).collect();
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    });
    assert!(
        short.contains("landmarks.jsonl") && short.contains("spans 0.98 s"),
        "{short}"
    );

    let missing = spoiled("missing", |d| {
        std::fs::remove_file(d.join("landmarks.jsonl")).unwrap()
    });
    assert!(missing.contains("landmarks.jsonl"), "{missing}");
}
