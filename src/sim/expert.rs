//! The scripted robot expert: toss-and-catch trajectories from task parameters.
//!
//! The physics it respects: once the grasp opens, a ball on an upward-facing palm only
//! leaves it if the palm then accelerates away faster than gravity, or moves out from
//! under it. The Panda cannot pull the palm down much faster than g (its joint limits give
//! about 1.0-1.3 g at the hold point), far too little to open a gap of the capture radius
//! before the ball comes back. So the expert releases at peak upward speed with the palm
//! decelerating a little faster than g, then lets the palm fall with the ball while it
//! slides sideways out from under it and back (see [`plan`]): in the ball's free-falling
//! frame the palm makes a small excursion, which needs about g of sideways acceleration
//! rather than several g of vertical deceleration. The palm meets the ball again moving
//! with it, so the catch is soft, and the hand closes as they meet.
//!
//! Every planned trajectory is executed in the simulator; only successful ones are kept,
//! with the ball channels replaced by the ball position the simulation observed.

use super::ball::Ball;
use super::episode::{ballistic, Episode, EpisodeOptions};
use super::hand::{capture_center, S_CLOSE, S_OPEN};
use super::ik::IkOptions;
use super::panda::{Panda, DOF, GRAVITY};
use crate::data::channels::{Embodiment, STEPS};
use crate::data::{TaskParams, Trajectory};
use crate::error::{Error, Result};
use crate::rng::Rng;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Seconds between frames of expert trajectories (the datasets' 50 Hz, 128 frames = 2.54 s).
pub const FRAME_DT: f64 = crate::data::channels::DT;
/// Where the ball is held at the start (cup point), m in the robot base frame.
pub const HOLD_POINT: [f64; 3] = [0.50, 0.0, 0.45];
/// Heading of the fingers (palm x) about the vertical, rad: +y, sideways. In this posture
/// the Panda's joints can move the palm sideways at about g while it falls at g (checked
/// with the Jacobian over the toss region), which a fingers-back posture cannot.
pub const PALM_YAW: f64 = std::f64::consts::FRAC_PI_2;
/// Joint configuration near which the hold pose is solved (palm up, fingers along +y).
pub const HOLD_SEED: [f64; DOF] = [-0.07, 0.07, -0.35, -2.09, 1.35, 1.21, 0.94];
/// Duration of the upward stroke ending at release, s.
pub const STROKE_TIME: f64 = 0.30;
/// Palm acceleration beyond gravity at release, m/s^2 (downward, so the ball separates).
pub const RELEASE_EXTRA_DECEL: f64 = 2.5;
/// Sideways (towards the wrist, -y) excursion of the palm away from the flying ball, m.
pub const EXCURSION_SIDE: f64 = 0.048;
/// Downward excursion of the palm below the flying ball, m.
pub const EXCURSION_DOWN: f64 = 0.025;
/// Shortest flight from release to catch, s (the time the excursion needs).
pub const MIN_FLIGHT: f64 = 0.27;
/// Duration of the stop after the catch, s.
pub const STOP_TIME: f64 = 0.5;
/// The hand opens (s1 through S_OPEN) this long before the planned release, s.
pub const OPEN_LEAD: f64 = 0.02;
/// The hand closes (s1 through S_CLOSE) this long before the planned catch, s.
pub const CLOSE_LEAD: f64 = 0.04;

/// A quintic polynomial segment matching position, velocity and acceleration at both ends.
#[derive(Clone, Copy, Debug)]
struct Quintic {
    t0: f64,
    t1: f64,
    c: [Vector3<f64>; 6],
}

type State = (Vector3<f64>, Vector3<f64>, Vector3<f64>);

impl Quintic {
    fn new(t0: f64, t1: f64, start: State, end: State) -> Quintic {
        let tau = t1 - t0;
        let (p0, v0, a0) = start;
        let (p1, v1, a1) = end;
        let (t2, t3, t4, t5) = (tau * tau, tau.powi(3), tau.powi(4), tau.powi(5));
        let c3 =
            (20.0 * (p1 - p0) - (8.0 * v1 + 12.0 * v0) * tau - (3.0 * a0 - a1) * t2) / (2.0 * t3);
        let c4 = (-30.0 * (p1 - p0) + (14.0 * v1 + 16.0 * v0) * tau + (3.0 * a0 - 2.0 * a1) * t2)
            / (2.0 * t4);
        let c5 = (12.0 * (p1 - p0) - 6.0 * (v1 + v0) * tau - (a0 - a1) * t2) / (2.0 * t5);
        Quintic {
            t0,
            t1,
            c: [p0, v0, 0.5 * a0, c3, c4, c5],
        }
    }

    fn eval(&self, t: f64) -> State {
        let u = (t - self.t0).clamp(0.0, self.t1 - self.t0);
        let c = &self.c;
        let p = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))));
        let v = c[1] + u * (2.0 * c[2] + u * (3.0 * c[3] + u * (4.0 * c[4] + u * 5.0 * c[5])));
        let a = 2.0 * c[2] + u * (6.0 * c[3] + u * (12.0 * c[4] + u * 20.0 * c[5]));
        (p, v, a)
    }
}

/// A bump 64 u^3 (1 - u)^3 over [t0, t0 + span]: 0 with zero velocity and acceleration at
/// both ends, 1 in the middle; value, first and second time derivative.
fn bump(t: f64, t0: f64, span: f64) -> [f64; 3] {
    let u = ((t - t0) / span).clamp(0.0, 1.0);
    let w = u * (1.0 - u);
    let dw = 1.0 - 2.0 * u;
    [
        64.0 * w.powi(3),
        64.0 * 3.0 * w * w * dw / span,
        64.0 * (6.0 * w * dw * dw - 6.0 * w * w) / (span * span),
    ]
}

/// Smooth step from 0 to 1 over [t0, t0 + w] (cubic 3u^2 - 2u^3).
fn smoothstep(t: f64, t0: f64, w: f64) -> f64 {
    let u = ((t - t0) / w).clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// The u at which the smooth step reaches `level`.
fn smoothstep_at(level: f64) -> f64 {
    // Bisection on a monotone cubic; 40 halvings are exact to f64 rounding here.
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if mid * mid * (3.0 - 2.0 * mid) < level {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// A planned toss: the trajectory and the key times and states behind it.
#[derive(Clone, Debug)]
pub struct ExpertPlan {
    /// The 128-frame robot trajectory (ball channels: the planned ball position).
    pub trajectory: Trajectory,
    /// Planned release time, s.
    pub release_time: f64,
    /// Planned ball velocity at release, m/s.
    pub release_velocity: Vector3<f64>,
    /// Planned release point (cup point), m.
    pub release_point: Vector3<f64>,
    /// Planned catch time, s.
    pub catch_time: f64,
    /// Planned catch point, m.
    pub catch_point: Vector3<f64>,
}

/// The frame whose pose the expert plans: the cup point, rigidly attached to panda_link8.
pub fn cup_tool(panda: &Panda, ball: Ball) -> Isometry3<f64> {
    panda.hand_mount() * Translation3::from(capture_center(ball))
}

/// Plans the toss-and-catch for `task` (no simulation).
///
/// The cup point is planned in Cartesian space with the palm up and the fingers sideways:
/// hold; a dip; an upward stroke ending at the release point with the release velocity
/// and a downward acceleration of g + [`RELEASE_EXTRA_DECEL`] (so the ball separates);
/// then the palm falls with the ball (its acceleration is the ball's, -g, plus a smooth
/// excursion of [`EXCURSION_SIDE`] sideways and [`EXCURSION_DOWN`] down that takes the cup
/// point more than the capture radius away from the ball and back: the ball leaves the
/// hand); it meets the ball again at the catch, moving with it, while the hand closes;
/// then palm and ball stop together. Each frame is mapped to joint angles by inverse
/// kinematics seeded with the previous frame.
pub fn plan(panda: &Panda, task: &TaskParams) -> Result<ExpertPlan> {
    let duration = (STEPS - 1) as f64 * FRAME_DT;
    let params = [
        task.release_speed,
        task.release_lift,
        task.lateral_offset,
        task.release_phase,
    ];
    if !params.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFinite(format!("expert task parameters {task:?}")));
    }
    if !(task.release_speed > 0.5 && task.release_phase > 0.0 && task.release_phase < 1.0) {
        return Err(Error::invalid(
            "expert task",
            format!("unusable parameters {task:?}"),
        ));
    }
    let g = GRAVITY;
    let z = Vector3::zeros();
    let hold = Vector3::from(HOLD_POINT);
    let t_hold = 0.10;
    let t_r = task.release_phase * duration;
    let t_d = t_r - STROKE_TIME;
    if t_d < t_hold + 0.2 {
        return Err(Error::invalid(
            "expert task",
            format!("release at {t_r:.3} s leaves no time to wind up"),
        ));
    }
    let v = task.release_speed;
    let flight = (2.0 * v / g + 0.02).max(MIN_FLIGHT);
    let t_c = t_r + flight;
    let t_e = t_c + STOP_TIME;
    if t_e > duration - 0.1 {
        return Err(Error::invalid(
            "expert task",
            format!("catch at {t_c:.3} s is too late"),
        ));
    }
    let release_point = hold + Vector3::new(0.0, 0.0, task.release_lift);
    let v_r = Vector3::new(0.0, task.lateral_offset / flight, v);
    let a_r = Vector3::new(0.0, 0.0, -(g + RELEASE_EXTRA_DECEL));
    let dip_point = release_point - Vector3::new(0.0, 0.0, 0.55 * v * STROKE_TIME);
    let ball_at = |t: f64| ballistic(&release_point, &v_r, t - t_r);
    let catch_point = ball_at(t_c);
    let v_c = v_r - Vector3::new(0.0, 0.0, g * flight);
    let a_ball = Vector3::new(0.0, 0.0, -g);
    let stop_point = catch_point + v_c * (0.5 * STOP_TIME);
    let wind_up = Quintic::new(t_hold, t_d, (hold, z, z), (dip_point, z, z));
    let stroke = Quintic::new(t_d, t_r, (dip_point, z, z), (release_point, v_r, a_r));
    // The extra deceleration at release fades out over the first third of the flight.
    let fade = Quintic::new(
        t_r,
        t_r + flight / 3.0,
        (z, z, Vector3::new(0.0, 0.0, RELEASE_EXTRA_DECEL)),
        (z, z, z),
    );
    let stop = Quintic::new(t_c, t_e, (catch_point, v_c, a_ball), (stop_point, z, z));
    let excursion = Vector3::new(0.0, EXCURSION_SIDE, EXCURSION_DOWN);
    let cup_at = |t: f64| -> Vector3<f64> {
        if t <= t_hold {
            hold
        } else if t <= t_d {
            wind_up.eval(t).0
        } else if t <= t_r {
            stroke.eval(t).0
        } else if t <= t_c {
            let [b, _, _] = bump(t, t_r, flight);
            let extra = if t <= fade.t1 { fade.eval(t).0 } else { z };
            ball_at(t) - excursion * b - extra
        } else {
            stop.eval(t).0
        }
    };

    // Synergy 1: through S_OPEN just before release, through S_CLOSE just before the catch.
    let w = 0.06;
    let open_start = t_r - OPEN_LEAD - smoothstep_at(1.0 - S_OPEN) * w;
    let close_start = t_c - CLOSE_LEAD - smoothstep_at(S_CLOSE) * w;
    let s1_at = |t: f64| 1.0 - smoothstep(t, open_start, w) + smoothstep(t, close_start, w);

    let tool = cup_tool(panda, task.ball);
    let palm = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PALM_YAW);
    let ik = IkOptions {
        max_iterations: 100,
        ..IkOptions::default()
    };
    let mut seed = HOLD_SEED;
    let mut values = Vec::with_capacity(STEPS * 12);
    for i in 0..STEPS {
        let t = i as f64 * FRAME_DT;
        let p = cup_at(t);
        let target = Isometry3::from_parts(Translation3::from(p), palm);
        let opts = if i == 0 {
            IkOptions {
                max_iterations: 500,
                ..ik
            }
        } else {
            ik
        };
        let q = panda
            .inverse_kinematics_tool(&target, &tool, &seed, &opts)
            .map_err(|e| Error::Robot(format!("expert frame {i} (t = {t:.2} s): {e}")))?;
        seed = q;
        let ball = if t > t_r && t < t_c { ball_at(t) } else { p };
        values.extend(q.iter().map(|v| *v as f32));
        values.push(s1_at(t) as f32);
        values.push(0.0);
        values.extend(ball.iter().map(|v| *v as f32));
    }
    Ok(ExpertPlan {
        trajectory: Trajectory::new(Embodiment::Robot, FRAME_DT, values)?,
        release_time: t_r,
        release_velocity: v_r,
        release_point,
        catch_time: t_c,
        catch_point,
    })
}

/// One accepted expert toss.
#[derive(Clone, Debug)]
pub struct ExpertItem {
    /// Attempt index j of the run (its task came from `Rng::for_item(seed, j)`).
    pub index: u64,
    /// The task performed.
    pub task: TaskParams,
    /// The commanded trajectory with the ball channels the simulation observed.
    pub trajectory: Trajectory,
}

/// Counts of one expert generation run.
#[derive(Clone, Debug, Default)]
pub struct ExpertStats {
    /// Episodes attempted, per ball.
    pub attempted: BTreeMap<&'static str, usize>,
    /// Episodes accepted (successful), per ball.
    pub accepted: BTreeMap<&'static str, usize>,
    /// Rejections by reason (planning errors under "plan failed").
    pub rejected: BTreeMap<&'static str, usize>,
    /// Wall-clock time, s.
    pub seconds: f64,
    /// Worker threads used.
    pub threads: usize,
}

impl ExpertStats {
    /// Accepted / attempted for one ball (None if none attempted).
    pub fn acceptance(&self, ball: Ball) -> Option<f64> {
        let a = *self.attempted.get(ball.name())?;
        Some(*self.accepted.get(ball.name()).unwrap_or(&0) as f64 / a as f64)
    }

    /// Accepted / attempted over all balls.
    pub fn overall_acceptance(&self) -> f64 {
        let a: usize = self.attempted.values().sum();
        let k: usize = self.accepted.values().sum();
        if a == 0 {
            0.0
        } else {
            k as f64 / a as f64
        }
    }

    /// Accepted trajectories per second of wall-clock time.
    pub fn trajectories_per_second(&self) -> f64 {
        let k: usize = self.accepted.values().sum();
        k as f64 / self.seconds.max(1e-9)
    }

    /// One-line report: acceptance per ball, rejections, rate (with units and threads).
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        for ball in Ball::ALL {
            if let Some(r) = self.acceptance(ball) {
                parts.push(format!(
                    "{} {}/{} ({:.1} %)",
                    ball.name(),
                    self.accepted.get(ball.name()).unwrap_or(&0),
                    self.attempted[ball.name()],
                    100.0 * r
                ));
            }
        }
        let rejected: Vec<String> = self
            .rejected
            .iter()
            .map(|(k, v)| format!("{k}: {v}"))
            .collect();
        format!(
            "expert acceptance: {}; rejected: [{}]; {:.1} trajectories/s ({:.1} s, cpu, {} threads)",
            parts.join(", "),
            rejected.join(", "),
            self.trajectories_per_second(),
            self.seconds,
            self.threads
        )
    }
}

/// Result of one attempt: the task, and the accepted trajectory or the rejection reason.
type Attempt = (
    u64,
    TaskParams,
    std::result::Result<Trajectory, &'static str>,
);

/// Generates `n` successful expert trajectories in parallel (rayon), drawing task
/// parameters from `seed`; attempt j tosses `ball_mix[j % len]` with the task drawn from
/// `Rng::for_item(seed, j)`, and attempts are taken in order, so the result does not
/// depend on the number of threads. Shows a progress bar.
pub fn generate(n: usize, ball_mix: &[Ball], seed: u64) -> Result<(Vec<ExpertItem>, ExpertStats)> {
    if ball_mix.is_empty() {
        return Err(Error::invalid("expert::generate", "ball_mix is empty"));
    }
    let panda = Panda::shipped()?;
    let options = EpisodeOptions::default();
    let start = std::time::Instant::now();
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "expert {bar:40} {pos}/{len} accepted [{elapsed_precise}, eta {eta}] {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut stats = ExpertStats {
        threads: rayon::current_num_threads(),
        ..ExpertStats::default()
    };
    let mut accepted = Vec::with_capacity(n);
    let mut next = 0u64;
    while accepted.len() < n {
        // Batches a little larger than what is still missing; results stay in attempt order.
        let missing = n - accepted.len();
        let batch = (missing + missing / 4 + 4) as u64;
        let results: Vec<Result<Attempt>> = (next..next + batch)
            .into_par_iter()
            .map(|j| {
                let mut rng = Rng::for_item(seed, j);
                let ball = ball_mix[(j % ball_mix.len() as u64) as usize];
                let task = TaskParams::sample(&mut rng, ball);
                let result = match plan(panda, &task) {
                    Err(_) => Err("plan failed"),
                    Ok(plan) => {
                        let out = Episode::run_with(panda, &plan.trajectory, ball, &options)?;
                        match out.failure {
                            None => Ok(out.with_observed_ball(&plan.trajectory)),
                            Some(f) => Err(f.name()),
                        }
                    }
                };
                bar.inc(u64::from(result.is_ok()));
                Ok((j, task, result))
            })
            .collect();
        next += batch;
        for r in results {
            let (index, task, result) = r?;
            if accepted.len() >= n {
                // Attempts past the n-th acceptance are not counted, as a serial run
                // would not have made them.
                break;
            }
            *stats.attempted.entry(task.ball.name()).or_default() += 1;
            match result {
                Ok(trajectory) => {
                    *stats.accepted.entry(task.ball.name()).or_default() += 1;
                    accepted.push(ExpertItem {
                        index,
                        task,
                        trajectory,
                    });
                }
                Err(reason) => *stats.rejected.entry(reason).or_default() += 1,
            }
        }
        bar.set_message(format!(
            "acceptance {:.1} %",
            100.0 * stats.overall_acceptance()
        ));
        if next > 20 * n as u64 + 100 && accepted.len() < n {
            bar.abandon();
            return Err(Error::Sim(format!(
                "expert accepted only {} of {} attempts; giving up",
                accepted.len(),
                next
            )));
        }
    }
    bar.finish();
    stats.seconds = start.elapsed().as_secs_f64();
    Ok((accepted, stats))
}
