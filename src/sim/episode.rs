//! One toss-and-catch episode: a robot trajectory executed in the rapier world and scored.
//!
//! The arm starts at the trajectory's first frame holding the ball; the trajectory's
//! joints are interpolated to the control rate (natural cubic spline) and tracked by PD
//! motors with a computed-torque feedforward (M(q_d) qdd_d + g(q_d), the gravity part being
//! what Franka's controller compensates internally), clamped to the torque limits. The
//! synergy s1 drives the grasp (see `hand.rs`). The ball channels of the input are ignored:
//! the ball is simulated, and its observed position is what the executed trajectory carries.
//!
//! Success: the ball is released, leaves the capture region, rises at least
//! [`EpisodeOptions::min_apex`] above its release height, is grasped again before it touches
//! anything but the palm (table, floor, other links), and is still held at the end
//! (after [`EpisodeOptions::hold_after`] s of holding the last frame).

use super::ball::Ball;
use super::hand::{capture_center, GraspEvent, GraspLatch, CAPTURE_RADIUS};
use super::interpolate::{validate_robot, ControlSamples, CONTROL_RATE_HZ};
use super::limits::{check_samples, LimitReport};
use super::panda::{Panda, DOF};
use super::world::{SimWorld, KD, KP};
use crate::data::channels::{Embodiment, ROBOT_DIM};
use crate::data::Trajectory;
use crate::error::{Error, Result};
use nalgebra::{SVector, Vector3};

/// Settings of an episode.
#[derive(Clone, Debug)]
pub struct EpisodeOptions {
    /// Control (and physics) rate, Hz.
    pub control_rate_hz: f64,
    /// Time the last frame is held after the trajectory ends, s.
    pub hold_after: f64,
    /// Least rise of the ball above its release height for a toss to count, m.
    ///
    /// 0.06 m by default: the real Panda's joint limits allow an upward palm speed of only
    /// about 1.1-1.6 m/s at the toss region (the expert's range, `TaskParams::sample`),
    /// an ideal apex of 0.062-0.13 m, so a 0.10 m minimum would reject most tosses the
    /// arm can make; 0.06 m still needs the ball clearly thrown (about 1.1 m/s).
    pub min_apex: f64,
    /// Seconds between samples of the ball-height record.
    pub ball_record_dt: f64,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        Self {
            control_rate_hz: CONTROL_RATE_HZ,
            hold_after: 0.3,
            min_apex: 0.06,
            ball_record_dt: 0.005,
        }
    }
}

/// Why an episode failed (the first reason found, in the order of the task).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Failure {
    /// The hand never opened.
    NotReleased,
    /// The hand opened but the ball never left the capture region.
    NeverLeftHand,
    /// The ball rose less than the minimum apex height.
    TooLow,
    /// The ball touched the table, the floor or another link before it was caught.
    TouchedOther,
    /// The ball was not grasped again.
    NotCaught,
    /// The ball was caught but dropped before the end.
    Dropped,
}

impl Failure {
    /// Short lower-case description.
    pub fn name(self) -> &'static str {
        match self {
            Failure::NotReleased => "not released",
            Failure::NeverLeftHand => "never left the hand",
            Failure::TooLow => "toss too low",
            Failure::TouchedOther => "touched something else",
            Failure::NotCaught => "not caught",
            Failure::Dropped => "dropped after the catch",
        }
    }
}

/// What happened in an episode.
#[derive(Clone, Debug)]
pub struct EpisodeOutcome {
    /// The ball tossed.
    pub ball: Ball,
    /// Whether the toss and catch succeeded (see the module notes).
    pub success: bool,
    /// The first reason it failed, if it did.
    pub failure: Option<Failure>,
    /// Time the hand let the ball go, s.
    pub release_time: Option<f64>,
    /// Ball height at release, m.
    pub release_height: Option<f64>,
    /// Highest ball height after release minus the release height, m.
    pub apex_above_release: Option<f64>,
    /// Time the hand grasped the ball again, s.
    pub catch_time: Option<f64>,
    /// Distance of the ball centre from the cup point when it was caught, m.
    pub catch_position_error: Option<f64>,
    /// Whether the ball touched the table top or the floor.
    pub touched_table_or_floor: bool,
    /// Whether the ball touched a robot link other than the palm.
    pub touched_arm: bool,
    /// Whether the ball is held at the end.
    pub held_at_end: bool,
    /// Largest commanded joint torque over the episode as a fraction of each joint's limit
    /// (PD + feedforward, 1.0 = saturated).
    pub peak_torque_fraction: [f64; DOF],
    /// Largest joint tracking error, rad, per joint.
    pub peak_tracking_error: [f64; DOF],
    /// The input trajectory against the Panda's limits at the control rate.
    pub limits: LimitReport,
    /// What was executed, at the input's frame times: measured joint angles, the commanded
    /// synergies, the simulated ball position (12 robot channels).
    pub executed: Trajectory,
    /// Ball height over time: (t s, z m), every `ball_record_dt`.
    pub ball_height: Vec<(f64, f64)>,
    /// Simulated time, s.
    pub sim_time: f64,
}

impl EpisodeOutcome {
    /// `commanded` (the input trajectory) with its ball channels replaced by the ball
    /// position observed in this episode, frame by frame.
    pub fn with_observed_ball(&self, commanded: &Trajectory) -> Trajectory {
        let mut out = commanded.clone();
        for (dst, src) in out
            .values
            .chunks_mut(ROBOT_DIM)
            .zip(self.executed.values.chunks(ROBOT_DIM))
        {
            dst[9..12].copy_from_slice(&src[9..12]);
        }
        out
    }

    /// Largest entry of [`Self::peak_torque_fraction`].
    pub fn peak_torque(&self) -> f64 {
        self.peak_torque_fraction.iter().fold(0.0, |a, b| a.max(*b))
    }
}

/// The toss-and-catch episode runner.
pub struct Episode;

impl Episode {
    /// Runs `traj` (a 12-channel robot trajectory) with the shipped Panda model.
    pub fn run(traj: &Trajectory, ball: Ball, options: &EpisodeOptions) -> Result<EpisodeOutcome> {
        Self::run_with(Panda::shipped()?, traj, ball, options)
    }

    /// Runs `traj` with a given arm model.
    pub fn run_with(
        panda: &Panda,
        traj: &Trajectory,
        ball: Ball,
        options: &EpisodeOptions,
    ) -> Result<EpisodeOutcome> {
        validate_robot(traj, "Episode::run")?;
        if !(options.control_rate_hz >= 100.0 && options.control_rate_hz.is_finite()) {
            return Err(Error::invalid(
                "EpisodeOptions",
                "control rate must be >= 100 Hz",
            ));
        }
        let samples = ControlSamples::from_trajectory(traj, options.control_rate_hz)?;
        let limits = check_samples(panda, &samples, ball);
        let dt = samples.dt;
        let q0 = samples.q[0];
        if !panda.within_limits(&q0) {
            return Err(Error::invalid(
                "Episode::run",
                format!("first frame {q0:?} is outside the joint limits"),
            ));
        }
        let mut sim = SimWorld::new(panda, ball, &q0, dt)?;
        let cup = capture_center(ball);
        let mut latch = GraspLatch::new(true);
        sim.grasp();

        let traj_ticks = samples.len();
        let total_ticks =
            traj_ticks + (options.hold_after * options.control_rate_hz).round() as usize;
        let frame_every = traj.dt * options.control_rate_hz;
        let ball_every =
            ((options.ball_record_dt * options.control_rate_hz).round() as usize).max(1);

        let mut executed = Vec::with_capacity(traj.values.len());
        let mut next_frame = 0usize;
        let mut ball_height = Vec::new();
        let mut peak_tau = [0.0f64; DOF];
        let mut peak_err = [0.0f64; DOF];
        let mut release: Option<(f64, f64)> = None;
        let mut left_hand = false;
        let mut apex = f64::NEG_INFINITY;
        let mut caught: Option<(f64, f64)> = None;
        let mut touched_table = false;
        let mut touched_arm = false;
        let mut touched_before_catch = false;
        let zero = [0.0; DOF];

        for k in 0..total_ticks {
            let t = k as f64 * dt;
            let i = k.min(traj_ticks - 1);
            let (q_ref, qd_ref, qdd_ref) = if k < traj_ticks {
                (samples.q[i], samples.qd[i], samples.qdd[i])
            } else {
                (samples.q[i], zero, zero)
            };
            let (q, qd) = sim.joint_state()?;
            let ball_pos = sim.ball_position();
            let palm = sim.palm_pose();
            let in_region = (palm.inverse() * nalgebra::Point3::from(ball_pos)).coords - cup;
            let in_region = in_region.norm() < CAPTURE_RADIUS;

            // Record the executed frame at the input's frame times.
            while next_frame < traj.steps()
                && (next_frame as f64 * frame_every).round() as usize == k
            {
                let frame = traj.frame(next_frame);
                executed.extend(q.iter().map(|v| *v as f32));
                executed.extend_from_slice(&frame[7..9]);
                executed.extend(ball_pos.iter().map(|v| *v as f32));
                next_frame += 1;
            }
            if k % ball_every == 0 {
                ball_height.push((t, ball_pos.z));
            }

            match latch.update(t, samples.s1[i], in_region) {
                GraspEvent::Release => {
                    sim.release();
                    if release.is_none() {
                        release = Some((t, ball_pos.z));
                    }
                }
                GraspEvent::Grasp => {
                    if release.is_some() && caught.is_none() {
                        let err = (palm.inverse() * nalgebra::Point3::from(ball_pos)).coords - cup;
                        caught = Some((t, err.norm()));
                    }
                    sim.grasp();
                }
                GraspEvent::None => {}
            }
            if release.is_some() && caught.is_none() {
                if !in_region {
                    left_hand = true;
                }
                apex = apex.max(ball_pos.z);
            }

            // Computed-torque feedforward at the reference, plus the held ball's weight.
            let payload = if sim.grasped() {
                Some((ball.mass(), cup))
            } else {
                None
            };
            let g = panda.gravity_torques(&q_ref, payload);
            let m = panda.mass_matrix(&q_ref);
            let inertial = m * SVector::<f64, DOF>::from_column_slice(&qdd_ref);
            let mut tau_ff = [0.0; DOF];
            for j in 0..DOF {
                tau_ff[j] = g[j] + inertial[j];
                let cmd = KP[j] * (q_ref[j] - q[j]) + KD[j] * (qd_ref[j] - qd[j]) + tau_ff[j];
                let limit = panda.limits()[j].effort;
                peak_tau[j] = peak_tau[j].max((cmd.abs() / limit).min(1.0));
                peak_err[j] = peak_err[j].max((q_ref[j] - q[j]).abs());
            }
            sim.command(&q_ref, &qd_ref, &tau_ff)?;
            sim.step();

            let contacts = sim.ball_contacts();
            if contacts.table_or_floor || contacts.arm {
                touched_table |= contacts.table_or_floor;
                touched_arm |= contacts.arm;
                if caught.is_none() {
                    touched_before_catch = true;
                }
            }
            if !sim.ball_position().iter().all(|v| v.is_finite()) {
                return Err(Error::Sim(format!(
                    "ball state became non-finite at t = {t:.3} s"
                )));
            }
        }
        // Frames whose time rounds past the last tick (none for whole-ms time steps).
        while executed.len() < traj.values.len() {
            let (q, _) = sim.joint_state()?;
            let frame = traj.frame(executed.len() / ROBOT_DIM);
            executed.extend(q.iter().map(|v| *v as f32));
            executed.extend_from_slice(&frame[7..9]);
            executed.extend(sim.ball_position().iter().map(|v| *v as f32));
        }
        let held_at_end = latch.holding();
        let apex_above = release.map(|(_, z)| apex - z);
        let failure = if release.is_none() {
            Some(Failure::NotReleased)
        } else if !left_hand {
            Some(Failure::NeverLeftHand)
        } else if apex_above.unwrap_or(0.0) < options.min_apex {
            Some(Failure::TooLow)
        } else if touched_before_catch {
            Some(Failure::TouchedOther)
        } else if caught.is_none() {
            Some(Failure::NotCaught)
        } else if !held_at_end || touched_table || touched_arm {
            Some(Failure::Dropped)
        } else {
            None
        };
        Ok(EpisodeOutcome {
            ball,
            success: failure.is_none(),
            failure,
            release_time: release.map(|r| r.0),
            release_height: release.map(|r| r.1),
            apex_above_release: apex_above,
            catch_time: caught.map(|c| c.0),
            catch_position_error: caught.map(|c| c.1),
            touched_table_or_floor: touched_table,
            touched_arm,
            held_at_end,
            peak_torque_fraction: peak_tau,
            peak_tracking_error: peak_err,
            limits,
            executed: Trajectory::new(Embodiment::Robot, traj.dt, executed)?,
            ball_height,
            sim_time: total_ticks as f64 * dt,
        })
    }
}

/// Ball position of a ballistic flight (gravity only) after `tau` seconds.
pub fn ballistic(p0: &Vector3<f64>, v0: &Vector3<f64>, tau: f64) -> Vector3<f64> {
    p0 + v0 * tau - Vector3::new(0.0, 0.0, 0.5 * super::panda::GRAVITY * tau * tau)
}
