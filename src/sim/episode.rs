//! One toss-and-catch episode: a robot trajectory executed in the rapier world and scored
//! as a person at the bench would score it.
//!
//! Execution, as libfranka does it: the trajectory's joints are interpolated to the 1 kHz
//! control rate (natural cubic spline), optionally passed through libfranka's rate limiter
//! ([`EpisodeOptions::rate_limiter`], see `rate_limit.rs`), and checked against every
//! joint limit (position, velocity, acceleration, jerk, torque, torque rate; `limits.rs`).
//! A command that breaks a limit is aborted at that tick, as libfranka's reflex aborts the
//! motion: the episode ends there and fails with [`Failure::Limit`] (which joint, which
//! limit, when). Otherwise the commands are tracked by PD motors with a computed-torque
//! feedforward (M(q_d) qdd_d + g(q_d), the gravity part being what Franka's controller
//! compensates internally), clamped to the torque limits. The synergy s1 drives the hand
//! (see `hand.rs`): the ball leaves and is caught by contact. The input's ball channels are
//! ignored: the ball is simulated, and its observed position is what the executed
//! trajectory carries.
//!
//! Success, in the order of the task (the first unmet step is the failure reason):
//! 1. no limit is broken ([`Failure::Limit`]);
//! 2. the hand opens ([`Failure::NotReleased`]);
//! 3. the ball leaves the hand: after the release, no palm contact for at least
//!    [`EpisodeOptions::min_flight_without_contact`] and a rise of at least
//!    [`EpisodeOptions::min_rise_in_palm`] above its resting point in the palm's frame
//!    ([`Failure::NeverLeftHand`]);
//! 4. it rises at least [`EpisodeOptions::min_apex`] above its release height
//!    ([`Failure::TooLow`]);
//! 5. it touches nothing but the palm before the catch ([`Failure::TouchedOther`]);
//! 6. the fingers close on it in the palm ([`Failure::NotCaught`]);
//! 7. it is still held, having touched nothing else, at the end, after
//!    [`EpisodeOptions::hold_after`] s of holding the last frame ([`Failure::Dropped`]).

use super::checked_commands::CheckedCommands;
use super::hand::{capture_center, within_grasp, GraspEvent, GraspLatch};
use super::interpolate::{validate_robot, ControlSamples, CONTROL_RATE_HZ};
use super::limits::{check_samples, LimitKind, LimitReport, LimitViolation};
use super::panda::{Panda, DOF};
use super::rate_limit::limit_rate;
use super::world::{SimWorld, KD, KP, SOLVER_ITERATIONS};
use crate::data::channels::{Embodiment, ROBOT_DIM};
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::platform::{AdaptiveCatch, ClosedLoop, PlatformRecord};
use crate::task::Ball;
use nalgebra::{Point3, Vector3};

/// Settings of an episode.
#[derive(Clone, Debug)]
pub struct EpisodeOptions {
    /// Control (and physics) rate, Hz.
    pub control_rate_hz: f64,
    /// Pass the commands through libfranka's rate limiter before execution.
    pub rate_limiter: bool,
    /// Time the last frame is held after the trajectory ends, s.
    pub hold_after: f64,
    /// Least rise of the ball above its release height for a toss to count, m.
    ///
    /// 0.06 m by default: the Panda's joint limits allow a release at about 1.1-1.4 m/s
    /// (an ideal apex of 0.062-0.10 m); 0.06 m still needs the ball clearly thrown.
    pub min_apex: f64,
    /// Shortest stretch without palm contact after the release for the ball to have left
    /// the hand, s (0.08 s: visible to a person as a flight, not a jiggle in the palm).
    pub min_flight_without_contact: f64,
    /// Least rise of the ball above its resting point, in the palm's frame, for the ball
    /// to have left the hand, m.
    pub min_rise_in_palm: f64,
    /// Seconds between samples of the ball-height record.
    pub ball_record_dt: f64,
    /// The platform's closed loop (camera, tracker, catch planner); None: open loop.
    pub adaptive_catch: Option<AdaptiveCatch>,
    /// Constraint-solver iterations per control tick ([`SOLVER_ITERATIONS`] by default).
    pub solver_iterations: usize,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        Self {
            control_rate_hz: CONTROL_RATE_HZ,
            rate_limiter: false,
            hold_after: 0.3,
            min_apex: 0.06,
            min_flight_without_contact: 0.08,
            min_rise_in_palm: 0.02,
            ball_record_dt: 0.005,
            adaptive_catch: None,
            solver_iterations: SOLVER_ITERATIONS,
        }
    }
}

/// Why an episode failed (the first reason found, in the order of the task).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Failure {
    /// A commanded joint signal broke a limit: the motion was aborted (see
    /// [`EpisodeOutcome::aborted`] for the tick and the value).
    Limit {
        /// Joint index 0..7.
        joint: usize,
        /// The limit broken.
        kind: LimitKind,
    },
    /// The hand never opened.
    NotReleased,
    /// The hand opened but the ball never left it (see the module notes).
    NeverLeftHand,
    /// The ball rose less than the minimum apex height.
    TooLow,
    /// The ball touched the table, the floor or another link before it was caught.
    TouchedOther,
    /// The ball was not grasped again.
    NotCaught,
    /// The ball was caught but dropped (or it touched something else) before the end.
    Dropped,
}

impl Failure {
    /// Short lower-case description ("limit" for every limit breach).
    pub fn name(self) -> &'static str {
        match self {
            Failure::Limit { .. } => "limit",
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
    /// The limit breach the motion was aborted at, if any.
    pub aborted: Option<LimitViolation>,
    /// Time the hand let the ball go, s.
    pub release_time: Option<f64>,
    /// Ball height at release, m.
    pub release_height: Option<f64>,
    /// Highest ball height after release minus the release height, m.
    pub apex_above_release: Option<f64>,
    /// Longest stretch without palm contact between release and catch, s.
    pub longest_flight: f64,
    /// Highest rise of the ball above its resting point in the palm's frame after release, m.
    pub rise_in_palm: f64,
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
    /// The executed commands (after the rate limiter when it is on) against the Panda's
    /// limits at the control rate.
    pub limits: LimitReport,
    /// What was executed, at the input's frame times: measured joint angles, the commanded
    /// synergies, the simulated ball position (12 robot channels). After an abort the
    /// frames repeat the state at the abort.
    pub executed: Trajectory,
    /// The 1 kHz command as executed (after the rate limiter, or as the adaptive catch
    /// re-planned it), sampled at the input's frame times: joints and synergies, with the
    /// input's ball channels.
    pub commanded: Trajectory,
    /// Ball height over time: (t s, z m), every `ball_record_dt` (at least one point, the
    /// start, even when the motion was aborted there).
    pub ball_height: Vec<(f64, f64)>,
    /// Simulated time, s.
    pub sim_time: f64,
    /// What the adaptive catch did (None: open loop).
    pub platform: Option<PlatformRecord>,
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

/// What the ball did between release and catch, tick by tick.
#[derive(Default)]
struct FlightRecord {
    release: Option<(f64, f64)>,
    caught: Option<(f64, f64)>,
    apex: f64,
    /// Start of the current stretch without palm contact.
    free_since: Option<f64>,
    longest_free: f64,
    rise_in_palm: f64,
    touched_table: bool,
    touched_arm: bool,
    touched_before_catch: bool,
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
        Self::run_inner(panda, traj, ball, options, None)
    }

    /// [`Self::run`] of a trajectory whose 1 kHz commands and their limit check are
    /// known: `commands` must be `CheckedCommands::new(traj, ball)` (or carry that
    /// report). The evaluation makes them once per trajectory and runs it several ways;
    /// an episode at [`CONTROL_RATE_HZ`] starts from those samples instead of
    /// interpolating again, and without the rate limiter also skips its own check, a
    /// tenth of its time. The outcome is the one of [`Self::run`].
    pub fn run_checked(
        traj: &Trajectory,
        ball: Ball,
        options: &EpisodeOptions,
        commands: &CheckedCommands,
    ) -> Result<EpisodeOutcome> {
        if commands.ball() != ball {
            return Err(Error::invalid(
                "Episode::run_checked",
                format!(
                    "commands checked for the {:?} ball, episode with the {ball:?} ball",
                    commands.ball()
                ),
            ));
        }
        Self::run_inner(Panda::shipped()?, traj, ball, options, Some(commands))
    }

    fn run_inner(
        panda: &Panda,
        traj: &Trajectory,
        ball: Ball,
        options: &EpisodeOptions,
        known: Option<&CheckedCommands>,
    ) -> Result<EpisodeOutcome> {
        validate_robot(traj, "Episode::run")?;
        if !(options.control_rate_hz >= 100.0 && options.control_rate_hz.is_finite()) {
            return Err(Error::invalid(
                "EpisodeOptions",
                "control rate must be >= 100 Hz",
            ));
        }
        // Known commands are the 1 kHz samples: at another rate the episode makes its own.
        let known = known.filter(|_| options.control_rate_hz == CONTROL_RATE_HZ);
        let mut samples = match known {
            Some(commands) => commands.samples().clone(),
            None => ControlSamples::from_trajectory(traj, options.control_rate_hz)?,
        };
        if options.rate_limiter {
            samples = limit_rate(&samples);
        }
        if options.adaptive_catch.is_some() && options.rate_limiter {
            return Err(Error::invalid(
                "EpisodeOptions",
                "the adaptive catch re-plans the command itself; run it without the rate limiter",
            ));
        }
        let limits = match known {
            // The known check is of the unlimited 1 kHz samples.
            Some(commands) if !options.rate_limiter => commands.report().clone(),
            _ => check_samples(panda, &samples, ball),
        };
        let mut aborted = limits.first().cloned();
        let mut abort_tick = aborted
            .as_ref()
            .map(|v| (v.start / samples.dt).round() as usize);
        let dt = samples.dt;
        let q0 = samples.q[0];
        if !panda.within_limits(&q0) {
            return Err(Error::invalid(
                "Episode::run",
                format!("first frame {q0:?} is outside the joint limits"),
            ));
        }
        let mut sim =
            SimWorld::with_solver_iterations(panda, ball, &q0, dt, options.solver_iterations)?;
        let cup = capture_center(ball);
        let mut latch = GraspLatch::new(true);
        sim.grasp();

        let traj_ticks = samples.len();
        let total_ticks =
            traj_ticks + (options.hold_after * options.control_rate_hz).round() as usize;
        let mut run_ticks = abort_tick.map_or(total_ticks, |k| k.min(total_ticks));
        let mut platform = options
            .adaptive_catch
            .as_ref()
            .map(|a| ClosedLoop::new(panda, ball, &samples, a));
        let frame_every = traj.dt * options.control_rate_hz;
        let ball_every =
            ((options.ball_record_dt * options.control_rate_hz).round() as usize).max(1);

        let mut executed = Vec::with_capacity(traj.values.len());
        let mut next_frame = 0usize;
        let mut ball_height = Vec::with_capacity(total_ticks / ball_every + 1);
        let mut peak_tau = [0.0f64; DOF];
        let mut peak_err = [0.0f64; DOF];
        let mut flight = FlightRecord {
            apex: f64::NEG_INFINITY,
            ..FlightRecord::default()
        };
        let zero = [0.0; DOF];

        let mut contacts_now = sim.ball_contacts();
        let mut k = 0;
        while k < run_ticks {
            let t = k as f64 * dt;
            let i = k.min(traj_ticks - 1);
            // The platform re-plans the command from this tick on while the ball flies.
            if let Some(platform) = platform.as_mut() {
                if k < traj_ticks && flight.release.is_some() && flight.caught.is_none() {
                    let ball_now = Point3::from(sim.ball_position());
                    let palm_now = sim.palm_pose();
                    if platform.tick(k, t, &ball_now, &palm_now, &mut samples)? {
                        // The committed command passed the limit check from this tick
                        // to the end, so a breach the open-loop command had later is gone.
                        if abort_tick.is_some_and(|a| a >= k) {
                            aborted = None;
                            abort_tick = None;
                            run_ticks = total_ticks;
                        }
                    }
                }
            }
            let (q_ref, qd_ref, qdd_ref) = if k < traj_ticks {
                (samples.q[i], samples.qd[i], samples.qdd[i])
            } else {
                (samples.q[i], zero, zero)
            };
            let (q, qd) = sim.joint_state()?;
            let ball_pos = sim.ball_position();
            let palm = sim.palm_pose();
            let in_palm_frame = (palm.inverse() * Point3::from(ball_pos)).coords;
            let from_cup = (in_palm_frame - cup).norm();
            let contacts = contacts_now;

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

            let in_palm = within_grasp(contacts.palm, from_cup);
            match latch.update(t, samples.s1[i], in_palm) {
                GraspEvent::Release => {
                    sim.release();
                    if flight.release.is_none() {
                        flight.release = Some((t, ball_pos.z));
                    }
                }
                GraspEvent::Grasp => {
                    if flight.release.is_some() && flight.caught.is_none() {
                        flight.caught = Some((t, from_cup));
                    }
                    sim.grasp();
                }
                GraspEvent::None => {}
            }
            if flight.release.is_some() && flight.caught.is_none() {
                flight.apex = flight.apex.max(ball_pos.z);
                flight.rise_in_palm = flight.rise_in_palm.max(in_palm_frame.z - cup.z);
                if contacts.palm {
                    flight.free_since = None;
                } else {
                    let since = *flight.free_since.get_or_insert(t);
                    flight.longest_free = flight.longest_free.max(t - since);
                }
            }

            // Computed-torque feedforward at the reference, plus the held ball's weight.
            let payload = sim.grasped().then_some((ball.mass(), cup));
            let tau_ff = panda.feedforward_torques(&q_ref, &qdd_ref, payload);
            for j in 0..DOF {
                let cmd = KP[j] * (q_ref[j] - q[j]) + KD[j] * (qd_ref[j] - qd[j]) + tau_ff[j];
                let limit = panda.limits()[j].effort;
                peak_tau[j] = peak_tau[j].max((cmd.abs() / limit).min(1.0));
                peak_err[j] = peak_err[j].max((q_ref[j] - q[j]).abs());
            }
            sim.command(&q_ref, &qd_ref, &tau_ff)?;
            sim.step();

            // Nothing moves between here and the next tick's look at the ball: its
            // contacts then are these.
            let contacts = sim.ball_contacts();
            contacts_now = contacts;
            if contacts.table_or_floor || contacts.arm {
                flight.touched_table |= contacts.table_or_floor;
                flight.touched_arm |= contacts.arm;
                if flight.caught.is_none() {
                    flight.touched_before_catch = true;
                }
            }
            if !sim.ball_position().iter().all(|v| v.is_finite()) {
                return Err(Error::Sim(format!(
                    "ball state became non-finite at t = {t:.3} s"
                )));
            }
            k += 1;
        }
        // With the platform, the command executed is the re-planned one: its check is the
        // report, and it must agree with what was aborted (the planner commits only
        // commands that pass, so a breach can only be one before its first plan).
        let limits = if platform.is_some() {
            let executed = check_samples(panda, &samples, ball);
            let first = executed.first().map(|v| (v.start / dt).round() as usize);
            if first != abort_tick && first.is_some_and(|f| f < run_ticks) {
                return Err(Error::Sim(format!(
                    "the adaptive catch executed a command that breaks a limit at tick {first:?} (invariant: plans pass the check)"
                )));
            }
            executed
        } else {
            limits
        };
        let platform = platform.map(|p| p.finish(flight.caught.map(|c| c.0)));
        let commanded = commanded_frames(traj, &samples, frame_every);
        // An abort at the first tick ran no tick at all: the ball's height at the abort is
        // still one point of its record.
        if ball_height.is_empty() {
            ball_height.push((run_ticks as f64 * dt, sim.ball_position().z));
        }
        // Frames after an abort, or whose time rounds past the last tick: the state now.
        while executed.len() < traj.values.len() {
            let (q, _) = sim.joint_state()?;
            let frame = traj.frame(executed.len() / ROBOT_DIM);
            executed.extend(q.iter().map(|v| *v as f32));
            executed.extend_from_slice(&frame[7..9]);
            executed.extend(sim.ball_position().iter().map(|v| *v as f32));
        }
        let held_at_end = latch.holding();
        let apex_above = flight.release.map(|(_, z)| flight.apex - z);
        let left_hand = flight.longest_free >= options.min_flight_without_contact - 0.5 * dt
            && flight.rise_in_palm >= options.min_rise_in_palm;
        let failure = if let Some(v) = &aborted {
            Some(Failure::Limit {
                joint: v.joint,
                kind: v.kind,
            })
        } else if flight.release.is_none() {
            Some(Failure::NotReleased)
        } else if !left_hand {
            Some(Failure::NeverLeftHand)
        } else if apex_above.unwrap_or(0.0) < options.min_apex {
            Some(Failure::TooLow)
        } else if flight.touched_before_catch {
            Some(Failure::TouchedOther)
        } else if flight.caught.is_none() {
            Some(Failure::NotCaught)
        } else if !held_at_end || flight.touched_table || flight.touched_arm {
            Some(Failure::Dropped)
        } else {
            None
        };
        Ok(EpisodeOutcome {
            ball,
            success: failure.is_none(),
            failure,
            aborted,
            release_time: flight.release.map(|r| r.0),
            release_height: flight.release.map(|r| r.1),
            apex_above_release: apex_above,
            longest_flight: flight.longest_free,
            rise_in_palm: flight.rise_in_palm,
            catch_time: flight.caught.map(|c| c.0),
            catch_position_error: flight.caught.map(|c| c.1),
            touched_table_or_floor: flight.touched_table,
            touched_arm: flight.touched_arm,
            held_at_end,
            peak_torque_fraction: peak_tau,
            peak_tracking_error: peak_err,
            limits,
            executed: Trajectory::new(Embodiment::Robot, traj.dt, executed)?,
            commanded,
            ball_height,
            sim_time: run_ticks as f64 * dt,
            platform,
        })
    }
}

/// `samples` at the frame times of `traj` (one frame every `frame_every` ticks): joints and
/// synergies from the samples, ball channels from `traj`.
fn commanded_frames(traj: &Trajectory, samples: &ControlSamples, frame_every: f64) -> Trajectory {
    let last = samples.len().saturating_sub(1);
    let mut out = traj.clone();
    for (i, frame) in out.values.chunks_mut(ROBOT_DIM).enumerate() {
        let k = ((i as f64 * frame_every).round() as usize).min(last);
        for (dst, q) in frame[..DOF].iter_mut().zip(samples.q[k]) {
            *dst = q as f32;
        }
        frame[7] = samples.s1[k] as f32;
        frame[8] = samples.s2[k] as f32;
    }
    out
}

/// Ball position of a ballistic flight (gravity only) after `tau` seconds.
pub fn ballistic(p0: &Vector3<f64>, v0: &Vector3<f64>, tau: f64) -> Vector3<f64> {
    p0 + v0 * tau - Vector3::new(0.0, 0.0, 0.5 * super::panda::GRAVITY * tau * tau)
}
