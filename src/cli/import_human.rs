//! `xembody import-human`: a recording folder (MediaPipe landmarks or 3D keypoint tracks,
//! depth images, ball detections, camera pose) in, a human MCAP dataset out, with a
//! summary per demonstration and a picture of one imported demonstration beside a
//! synthetic one of the same task. `--example DIR` first renders a synthetic recording
//! into DIR (`data::import::render`) to try it without a camera.

use super::simulate::BallArg;
use super::Run;
use crate::data::human::{generate_one, simulate_demo, CameraModel};
use crate::data::import::render::{render_recording, RenderSpec};
use crate::data::import::{import_recording, ImportOptions, ImportedRecording, Side};
use crate::data::mcap::write_dataset;
use crate::data::{TaskParams, Trajectory};
use crate::error::{Error, Result};
use crate::platform::camera::StereoDepthNoise;
use crate::plot::{line_chart, ChartSpec, Series};
use crate::rng::Rng;
use crate::sim::Ball;
use clap::{Parser, ValueEnum};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The throwing arm on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SideArg {
    Right,
    /// Mirrored into a right arm.
    Left,
}

/// Arguments of `import-human`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Imports a human recording (MediaPipe landmarks or 3D keypoints, depth, ball detections, camera pose) as toss demonstrations in a human MCAP dataset"
)]
pub struct ImportHumanArgs {
    /// The recording folder (see the README's "Real human recordings").
    #[arg(long, default_value = "recording")]
    pub recording: PathBuf,
    /// Human MCAP to write.
    #[arg(long, default_value = "data/imported_human.mcap")]
    pub out: PathBuf,
    /// The ball tossed.
    #[arg(long, value_enum, default_value = "tennis")]
    pub ball: BallArg,
    /// The throwing arm.
    #[arg(long, value_enum, default_value = "right")]
    pub side: SideArg,
    /// Fit the flight without air drag (as the synthetic demonstrations are).
    #[arg(long)]
    pub no_drag: bool,
    /// Picture of the first imported demonstration beside a synthetic one [default: the
    /// output with .png].
    #[arg(long)]
    pub picture: Option<PathBuf>,
    /// First render a synthetic recording of this many tosses (with camera noise) into
    /// --recording, then import it.
    #[arg(long)]
    pub example: Option<usize>,
}

impl Run for ImportHumanArgs {
    fn run(self) -> Result<()> {
        let ball = Ball::from(self.ball);
        let side = match self.side {
            SideArg::Right => Side::Right,
            SideArg::Left => Side::Left,
        };
        if let Some(n) = self.example {
            render_example(&self.recording, n, ball, side)?;
            println!(
                "rendered a synthetic recording of {n} tosses into {}",
                self.recording.display()
            );
        }
        // Refused before the work: neither output may be one of the recording's files.
        let picture = self
            .picture
            .clone()
            .unwrap_or_else(|| self.out.with_extension("png"));
        let files = crate::data::import::RecordingFiles::find(&self.recording)?;
        let inputs: Vec<&Path> = [
            files.landmarks.as_deref(),
            files.keypoints.as_deref(),
            Some(files.ball.as_path()),
            Some(files.camera_pose.as_path()),
            files.intrinsics.as_deref(),
        ]
        .into_iter()
        .flatten()
        .collect();
        crate::fsutil::refuse_overwrite(&self.out, &inputs)?;
        crate::fsutil::refuse_overwrite(&picture, &inputs)?;
        let start = Instant::now();
        let imported = import_recording(
            &self.recording,
            &ImportOptions {
                side,
                ball,
                ball_drag: !self.no_drag,
            },
        )?;
        let seconds = start.elapsed().as_secs_f64();
        print_summary(&imported, seconds);
        let dataset = imported.to_dataset()?;
        if let Some(dir) = self.out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        write_dataset(&self.out, &dataset)?;
        let first = &imported.demos[0];
        picture_beside_synthetic(&picture, &first.trajectory, &first.task)?;
        println!(
            "wrote {} demonstrations to {} and {}",
            dataset.len(),
            self.out.display(),
            picture.display()
        );
        Ok(())
    }
}

/// Renders `n` synthetic tosses with the bench camera's noise (1 px, D435i stereo depth,
/// 5 mm on the world landmarks).
fn render_example(folder: &Path, n: usize, ball: Ball, side: Side) -> Result<()> {
    let camera = CameraModel {
        yaw_range: 0.0,
        tilt_sigma: 0.0,
        offset_range: 0.0,
        ..CameraModel::default().noiseless()
    };
    let mut rng = Rng::new(17);
    let demos: Vec<Trajectory> = (0..n)
        .map(|_| {
            let task = TaskParams {
                release_phase: 0.38,
                ..TaskParams::sample(&mut rng, ball)
            };
            simulate_demo(&task, &camera, &mut rng).map(|d| d.trajectory)
        })
        .collect::<Result<_>>()?;
    let spec = RenderSpec {
        pixel_sigma: 1.0,
        world_sigma: 0.005,
        depth_noise: Some(StereoDepthNoise::d435i()),
        side,
        ball,
        ..RenderSpec::bench()?
    };
    render_recording(folder, &demos, &spec)?;
    Ok(())
}

fn print_summary(r: &ImportedRecording, seconds: f64) {
    println!(
        "{} camera frames ({} with the arm) in {seconds:.2} s ({:.0} frames/s); {} demonstrations, {} tosses rejected",
        r.frames,
        r.frames_with_arm,
        r.frames as f64 / seconds.max(1e-9),
        r.demos.len(),
        r.rejected.len()
    );
    for m in &r.missing_examples {
        println!("  no arm: {m}");
    }
    println!("| demo | release, s | frames used | gaps filled | wrist flags | hidden points | ball fused / rejected | ball residual, mm | release speed, m/s | lift, m | lateral, m |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (i, d) in r.demos.iter().enumerate() {
        let s = &d.summary;
        println!(
            "| {i} | {:.3} | {} | {} | {} | {} | {} / {} | {:.1} | {:.2} | {:.3} | {:.3} |",
            s.release,
            s.frames_used,
            s.gaps_filled,
            s.wrist_flags,
            s.hidden_points,
            s.ball_fused,
            s.ball_rejected,
            s.ball_residual_rms * 1e3,
            d.task.release_speed,
            d.task.release_lift,
            d.task.lateral_offset
        );
    }
    for t in &r.rejected {
        println!("  rejected the toss at {:.3} s: {}", t.release, t.reason);
    }
}

/// Wrist and ball height of `imported` and of a synthetic demonstration of `task`.
fn picture_beside_synthetic(path: &Path, imported: &Trajectory, task: &TaskParams) -> Result<()> {
    let synthetic = generate_one(task, &mut Rng::new(5))?;
    let series = |t: &Trajectory, channel: usize, name: &str| Series {
        name: name.to_string(),
        points: (0..t.steps())
            .map(|k| (k as f64 * t.dt, t.frame(k)[channel] as f64))
            .collect(),
    };
    // Channel 8: wrist z; 30: ball z.
    line_chart(
        path,
        &ChartSpec {
            title: "imported demonstration beside a synthetic one of the same task",
            x_label: "time, s",
            y_label: "height, m",
            log_y: false,
        },
        &[
            series(imported, 8, "imported: wrist"),
            series(imported, 30, "imported: ball"),
            series(&synthetic, 8, "synthetic: wrist"),
            series(&synthetic, 30, "synthetic: ball"),
        ],
    )
}
