//! Kinematic retargeting, the classical baseline: the human wrist path mapped into the
//! robot workspace, damped-least-squares IK per frame, finger flexion to synergy 1.
//!
//! Calibration uses only the unpaired datasets the CycleVAE gets:
//! - workspace map: the shoulder-relative wrist position's mean and RMS spread over the
//!   human dataset are matched to the palm position's (by forward kinematics) over the
//!   robot dataset, `p_R = mu_R + (p_H - mu_H) * s` with one scale `s = rms_R / rms_H`
//!   for all axes, so the shape of the path is kept (a per-axis scale would flatten the
//!   forward axis, along which the robot data hardly move); axes are taken as
//!   corresponding: both frames are x forward, y left, z up, up to the tracker's camera
//!   yaw, which the classical method does not know;
//! - orientation: the hand frame (x from the wrist to the MCP midpoint, y across the two
//!   MCPs) is averaged over the human dataset and the palm frame over the robot dataset;
//!   each frame's palm target is `R_H(t) R_H_mean^-1 R_R_mean`, so the human's rotations
//!   away from its mean pose are reproduced about the robot's mean palm pose;
//! - synergy 1: the mean of the four finger flexion angles (MCP and PIP of both fingers)
//!   splits into a held and an open cluster (1-D two-means over the human frames); the
//!   threshold is their midpoint and s1 ramps linearly from 0 at the open centre to 1 at
//!   the held one;
//! - the first frame's IK starts from the robot dataset's mean first frame; every later
//!   frame is warm-started from the previous solution.
//!
//! Tracker noise is low-passed before differentiation-free IK (a 5-tap binomial filter on
//! the keypoints, about 8 Hz at 50 Hz), as a practitioner would. Timing is the demo's.

use crate::data::channels::{HUMAN_ANGLES, HUMAN_BALL, ROBOT_DIM, ROBOT_JOINTS};
use crate::data::{Dataset, Embodiment, Trajectory};
use crate::error::{Error, Result};
use crate::sim::panda::DOF;
use crate::sim::Panda;
use nalgebra::{
    Isometry3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};

/// Index of a keypoint's x channel in a human frame.
const SHOULDER: usize = 0;
const WRIST: usize = 6;
const INDEX_MCP: usize = 9;
const MIDDLE_MCP: usize = 12;
/// The four finger angle channels (index/middle MCP, index/middle PIP).
const FINGERS: std::ops::Range<usize> = HUMAN_ANGLES.start + 3..HUMAN_ANGLES.end;

/// Scaled translation from shoulder-relative human positions to robot base coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorkspaceMap {
    /// Mean shoulder-relative wrist position over the human dataset, m.
    pub human_mean: Vector3<f64>,
    /// Mean palm position over the robot dataset, m.
    pub robot_mean: Vector3<f64>,
    /// Robot RMS spread over human RMS spread (one scale for all axes).
    pub scale: f64,
}

impl WorkspaceMap {
    /// A map that only shifts by `offset` (unit scale).
    pub fn translation(offset: Vector3<f64>) -> Self {
        Self {
            human_mean: Vector3::zeros(),
            robot_mean: offset,
            scale: 1.0,
        }
    }

    /// Robot-frame position of a shoulder-relative human position.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.robot_mean + (p - self.human_mean) * self.scale
    }
}

/// Settings of the retargeting IK and filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RetargetOptions {
    /// Low-pass the keypoints (5-tap binomial) before mapping.
    pub smooth: bool,
    /// DLS iterations for the first frame.
    pub first_iterations: usize,
    /// DLS iterations for every later frame (warm-started).
    pub iterations: usize,
    /// Damping of the least-squares step.
    pub damping: f64,
    /// Weight of the orientation error against the position error (m per rad).
    pub orientation_weight: f64,
}

impl Default for RetargetOptions {
    fn default() -> Self {
        Self {
            smooth: true,
            first_iterations: 300,
            iterations: 40,
            damping: 0.03,
            orientation_weight: 0.3,
        }
    }
}

/// A calibrated kinematic retargeter (see the module notes).
#[derive(Clone, Debug)]
pub struct Retargeter {
    /// Human-to-robot position map.
    pub map: WorkspaceMap,
    /// Mean human hand orientation (camera frame).
    pub human_mean_rotation: UnitQuaternion<f64>,
    /// Mean robot palm orientation (base frame).
    pub robot_mean_rotation: UnitQuaternion<f64>,
    /// Mean finger flexion of the open cluster, rad.
    pub flexion_open: f64,
    /// Mean finger flexion of the held cluster, rad.
    pub flexion_closed: f64,
    /// Joint angles the first frame's IK starts from.
    pub seed: [f64; DOF],
    /// IK and filter settings.
    pub options: RetargetOptions,
}

fn point(frame: &[f32], start: usize) -> Vector3<f64> {
    Vector3::new(
        frame[start] as f64,
        frame[start + 1] as f64,
        frame[start + 2] as f64,
    )
}

/// Hand frame of a human frame: x wrist -> MCP midpoint, y across MCPs (middle -> index).
fn hand_rotation(frame: &[f32]) -> Result<UnitQuaternion<f64>> {
    let wrist = point(frame, WRIST);
    let (index, middle) = (point(frame, INDEX_MCP), point(frame, MIDDLE_MCP));
    let x = (0.5 * (index + middle) - wrist)
        .try_normalize(1e-9)
        .ok_or_else(|| Error::invalid("retarget", "wrist and MCPs coincide"))?;
    let across = index - middle;
    let z = x
        .cross(&across)
        .try_normalize(1e-9)
        .ok_or_else(|| Error::invalid("retarget", "MCPs in line with the wrist"))?;
    let y = z.cross(&x);
    Ok(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])),
    ))
}

/// Chordal mean of rotations (quaternions sign-aligned to the first, averaged, normalised).
fn mean_rotation(rotations: &[UnitQuaternion<f64>]) -> Result<UnitQuaternion<f64>> {
    let first = rotations
        .first()
        .ok_or_else(|| Error::invalid("mean_rotation", "no rotations"))?;
    let mut sum = nalgebra::Vector4::zeros();
    for q in rotations {
        let c = q.coords;
        sum += if c.dot(&first.coords) < 0.0 { -c } else { c };
    }
    Ok(UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(
        sum,
    )))
}

/// Mean and RMS distance from the mean of a point set.
fn mean_rms(points: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let n = points.len().max(1) as f64;
    let mean: Vector3<f64> = points.iter().sum::<Vector3<f64>>() / n;
    let var = points
        .iter()
        .map(|p| (p - mean).norm_squared())
        .sum::<f64>()
        / n;
    (mean, var.sqrt())
}

/// Mean finger flexion of a human frame, rad.
fn flexion(frame: &[f32]) -> f64 {
    frame[FINGERS].iter().map(|&v| v as f64).sum::<f64>() / FINGERS.len() as f64
}

/// Centres of a 1-D two-means clustering (low, high).
fn two_means(values: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        let (mut sl, mut nl, mut sh, mut nh) = (0.0, 0usize, 0.0, 0usize);
        for &v in values {
            if v < mid {
                sl += v;
                nl += 1;
            } else {
                sh += v;
                nh += 1;
            }
        }
        if nl == 0 || nh == 0 {
            break;
        }
        (lo, hi) = (sl / nl as f64, sh / nh as f64);
    }
    (lo, hi)
}

/// Keypoint positions low-passed over time with the 5-tap binomial [1 4 6 4 1] / 16
/// (weights renormalised at the ends).
fn smooth_positions(demo: &Trajectory) -> Vec<f32> {
    const W: [f64; 5] = [1.0, 4.0, 6.0, 4.0, 1.0];
    let (dim, steps) = (demo.dim(), demo.steps());
    let mut out = demo.values.clone();
    for t in 0..steps {
        for c in 0..HUMAN_BALL.end {
            if HUMAN_ANGLES.contains(&c) {
                continue;
            }
            let (mut sum, mut weight) = (0.0, 0.0);
            for (k, w) in W.iter().enumerate() {
                let s = t as isize + k as isize - 2;
                if s >= 0 && (s as usize) < steps {
                    sum += w * demo.values[s as usize * dim + c] as f64;
                    weight += w;
                }
            }
            out[t * dim + c] = (sum / weight) as f32;
        }
    }
    out
}

/// Damped least squares toward `target` for the frame `tool` (relative to panda_link8),
/// clamped to the joint limits; returns the last iterate (best effort: a target out of
/// reach gives the closest pose found, as a retargeting pipeline must produce a frame).
pub fn dls_track(
    panda: &Panda,
    target: &Isometry3<f64>,
    tool: &Isometry3<f64>,
    seed: &[f64; DOF],
    iterations: usize,
    damping: f64,
    orientation_weight: f64,
) -> [f64; DOF] {
    let limits = panda.limits();
    let margin = 1e-3;
    let mut q = *seed;
    for (v, l) in q.iter_mut().zip(limits) {
        *v = v.clamp(l.lower + margin, l.upper - margin);
    }
    let w = SVector::<f64, 6>::from_column_slice(&[
        1.0,
        1.0,
        1.0,
        orientation_weight,
        orientation_weight,
        orientation_weight,
    ]);
    for _ in 0..iterations {
        let current = panda.forward_kinematics(&q) * tool;
        let e = SVector::<f64, 6>::from_column_slice(&Panda::pose_error(&current, target));
        let ep = e.fixed_rows::<3>(0).norm();
        let er = e.fixed_rows::<3>(3).norm();
        if ep < 1e-5 && er < 1e-4 {
            break;
        }
        let mut j = panda.jacobian(&q, tool);
        for r in 0..6 {
            j.row_mut(r).scale_mut(w[r]);
        }
        let ew = e.component_mul(&w);
        let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * damping * damping;
        let Some(chol) = jjt.cholesky() else { break };
        let dq = j.transpose() * chol.solve(&ew);
        let step = dq.amax();
        let scale = if step > 0.2 { 0.2 / step } else { 1.0 };
        for i in 0..DOF {
            let l = &limits[i];
            q[i] = (q[i] + scale * dq[i]).clamp(l.lower + margin, l.upper - margin);
        }
    }
    q
}

impl Retargeter {
    /// Calibrates the retargeter on an unpaired human dataset and a robot dataset.
    pub fn calibrate(human: &Dataset, robot: &Dataset, options: RetargetOptions) -> Result<Self> {
        if human.embodiment() != Embodiment::Human || robot.embodiment() != Embodiment::Robot {
            return Err(Error::invalid(
                "Retargeter::calibrate",
                "needs a human dataset and a robot dataset",
            ));
        }
        let panda = Panda::shipped()?;
        // Every 4th frame is plenty for first and second moments.
        const STRIDE: usize = 4;
        let mut wrists = Vec::new();
        let mut hand_rotations = Vec::new();
        let mut flex = Vec::new();
        for demo in human.trajectories() {
            for t in (0..demo.steps()).step_by(STRIDE) {
                let f = demo.frame(t);
                wrists.push(point(f, WRIST) - point(f, SHOULDER));
                hand_rotations.push(hand_rotation(f)?);
                flex.push(flexion(f));
            }
        }
        let mut palms = Vec::new();
        let mut palm_rotations = Vec::new();
        let mut first = [0.0; DOF];
        for traj in robot.trajectories() {
            for t in (0..traj.steps()).step_by(STRIDE) {
                let f = traj.frame(t);
                let q: [f64; DOF] = std::array::from_fn(|j| f[ROBOT_JOINTS.start + j] as f64);
                let pose = panda.palm_pose(&q);
                palms.push(pose.translation.vector);
                palm_rotations.push(pose.rotation);
            }
            for (j, v) in first.iter_mut().enumerate() {
                *v += traj.frame(0)[j] as f64 / robot.len() as f64;
            }
        }
        let (human_mean, human_rms) = mean_rms(&wrists);
        let (robot_mean, robot_rms) = mean_rms(&palms);
        if !(human_rms > 1e-6 && robot_rms > 1e-6) {
            return Err(Error::invalid(
                "Retargeter::calibrate",
                format!(
                    "a dataset does not move (RMS spread human {human_rms} m, robot {robot_rms} m)"
                ),
            ));
        }
        let (flexion_open, flexion_closed) = two_means(&flex);
        if flexion_closed.partial_cmp(&flexion_open) != Some(std::cmp::Ordering::Greater) {
            return Err(Error::invalid(
                "Retargeter::calibrate",
                "finger flexion of the human dataset does not separate into open and held",
            ));
        }
        Ok(Self {
            map: WorkspaceMap {
                human_mean,
                robot_mean,
                scale: robot_rms / human_rms,
            },
            human_mean_rotation: mean_rotation(&hand_rotations)?,
            robot_mean_rotation: mean_rotation(&palm_rotations)?,
            flexion_open,
            flexion_closed,
            seed: first,
            options,
        })
    }

    /// Flexion threshold between open and held, rad (midpoint of the clusters).
    pub fn flexion_threshold(&self) -> f64 {
        0.5 * (self.flexion_open + self.flexion_closed)
    }

    /// Synergy 1 for a mean finger flexion (0 at the open centre, 1 at the held one).
    pub fn synergy(&self, flexion: f64) -> f64 {
        let width = self.flexion_closed - self.flexion_open;
        (0.5 + (flexion - self.flexion_threshold()) / width).clamp(0.0, 1.0)
    }

    /// Robot-frame position of a camera-frame point of `frame` (relative to its shoulder).
    pub fn map_point(&self, frame: &[f32], start: usize) -> Vector3<f64> {
        self.map
            .apply(&(point(frame, start) - point(frame, SHOULDER)))
    }

    /// The retargeted 12-channel robot trajectory of a human demonstration.
    pub fn retarget(&self, demo: &Trajectory) -> Result<Trajectory> {
        if demo.embodiment != Embodiment::Human {
            return Err(Error::invalid(
                "Retargeter::retarget",
                "needs a human demonstration",
            ));
        }
        let panda = Panda::shipped()?;
        let tool = panda.hand_mount();
        let values = if self.options.smooth {
            smooth_positions(demo)
        } else {
            demo.values.clone()
        };
        let dim = demo.dim();
        let to_robot = self.human_mean_rotation.inverse();
        let mut q = self.seed;
        let mut out = Vec::with_capacity(demo.steps() * ROBOT_DIM);
        for t in 0..demo.steps() {
            let f = &values[t * dim..(t + 1) * dim];
            let p = self.map_point(f, WRIST);
            let r = hand_rotation(f)? * to_robot * self.robot_mean_rotation;
            let target = Isometry3::from_parts(Translation3::from(p), r);
            let iterations = if t == 0 {
                self.options.first_iterations
            } else {
                self.options.iterations
            };
            q = dls_track(
                panda,
                &target,
                &tool,
                &q,
                iterations,
                self.options.damping,
                self.options.orientation_weight,
            );
            let ball = self.map_point(f, HUMAN_BALL.start);
            out.extend(q.iter().map(|&v| v as f32));
            out.push(self.synergy(flexion(f)) as f32);
            out.push(0.0);
            out.extend([ball.x as f32, ball.y as f32, ball.z as f32]);
        }
        Trajectory::new(Embodiment::Robot, demo.dt, out)
    }
}
