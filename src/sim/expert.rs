//! The scripted robot expert: toss-and-catch trajectories from task parameters.
//!
//! The expert plans the cup point (where the ball sits in the hand) in Cartesian space with
//! the palm facing up, as quintic segments with position, velocity and acceleration matched
//! at every junction: hold, a dip (the wind-up the paper describes), an upward stroke that
//! ends at the release point with the release velocity and a deceleration of
//! [`RELEASE_DECEL`] g (faster than gravity, so the ball separates cleanly from the palm), a
//! move under the falling ball to the predicted intercept, arriving with a fraction
//! [`CATCH_SPEED_RATIO`] of the ball's downward speed (a soft catch), and a stop. Each of the
//! 128 frames is mapped to joint angles by inverse kinematics seeded with the previous
//! frame, so the joint profiles are as smooth as the Cartesian ones and the release joint
//! velocity is the Jacobian solution J^+ v of the planned release velocity. The hand opens
//! (s1 through [`S_OPEN`]) at the release time and closes shortly before the intercept.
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

/// Seconds between frames of expert trajectories (50 Hz, 128 frames = 2.54 s).
pub const FRAME_DT: f64 = 0.02;
/// Where the ball is held at the start (cup point), m in the robot base frame.
pub const HOLD_POINT: [f64; 3] = [0.40, 0.0, 0.25];
/// Palm deceleration at release, in g.
pub const RELEASE_DECEL: f64 = 1.8;
/// Palm downward speed at the intercept as a fraction of the ball's.
pub const CATCH_SPEED_RATIO: f64 = 0.4;
/// Duration of the upward stroke ending at release, s.
pub const STROKE_TIME: f64 = 0.20;
/// How far below the release height the ball is caught, m.
pub const CATCH_DROP: f64 = 0.05;
/// Duration of the stop after the catch, s.
pub const STOP_TIME: f64 = 0.30;
/// Joint configuration near which the hold pose is solved (flange forward, palm up).
pub const HOLD_SEED: [f64; DOF] = [0.0, 0.8, 0.0, -1.7, 0.0, 0.9, 0.0];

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
    /// Planned intercept time, s.
    pub catch_time: f64,
    /// Planned intercept point, m.
    pub catch_point: Vector3<f64>,
}

/// The frame whose pose the expert plans: the cup point, rigidly attached to panda_link8.
pub fn cup_tool(panda: &Panda, ball: Ball) -> Isometry3<f64> {
    panda.hand_mount() * Translation3::from(capture_center(ball))
}

/// Plans the toss-and-catch for `task` (no simulation).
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
    let flight = (v + (v * v + 2.0 * g * CATCH_DROP).sqrt()) / g;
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
    let a_r = Vector3::new(0.0, 0.0, -RELEASE_DECEL * g);
    // Distance of the stroke: about 0.55 v T keeps a smooth monotone velocity profile.
    let dip_point = release_point - Vector3::new(0.0, 0.0, 0.55 * v * STROKE_TIME);
    let catch_point = ballistic(&release_point, &v_r, flight);
    let v_ball_c = v_r - Vector3::new(0.0, 0.0, g * flight);
    let v_palm_c = Vector3::new(0.0, v_ball_c.y, CATCH_SPEED_RATIO * v_ball_c.z);
    let stop_point = catch_point + v_palm_c * (0.5 * STOP_TIME);

    // After release the palm keeps decelerating at RELEASE_DECEL g until it stops (a
    // parabola, which a quintic reproduces exactly), then drops under the ball to the intercept.
    let t_s = t_r + v / (RELEASE_DECEL * g);
    let stop_high =
        release_point + Vector3::new(0.0, v_r.y * (t_s - t_r), v * v / (2.0 * RELEASE_DECEL * g));
    let v_s = Vector3::new(0.0, v_r.y, 0.0);
    let segments = [
        Quintic::new(0.0, t_hold, (hold, z, z), (hold, z, z)),
        Quintic::new(t_hold, t_d, (hold, z, z), (dip_point, z, z)),
        Quintic::new(t_d, t_r, (dip_point, z, z), (release_point, v_r, a_r)),
        Quintic::new(t_r, t_s, (release_point, v_r, a_r), (stop_high, v_s, a_r)),
        Quintic::new(t_s, t_c, (stop_high, v_s, a_r), (catch_point, v_palm_c, z)),
        Quintic::new(t_c, t_e, (catch_point, v_palm_c, z), (stop_point, z, z)),
        Quintic::new(t_e, duration + 1.0, (stop_point, z, z), (stop_point, z, z)),
    ];
    let cup_at = |t: f64| -> Vector3<f64> {
        let seg = segments
            .iter()
            .find(|s| t <= s.t1)
            .unwrap_or(&segments[segments.len() - 1]);
        seg.eval(t).0
    };
    // The palm must stay below the falling ball until the intercept.
    for k in 1..40 {
        let t = t_r + flight * k as f64 / 40.0;
        let gap = ballistic(&release_point, &v_r, t - t_r).z - cup_at(t).z;
        if gap < -1e-9 {
            return Err(Error::invalid(
                "expert task",
                format!("palm would hit the ball at {t:.3} s"),
            ));
        }
    }

    // Synergy 1: through S_OPEN at the release time, through S_CLOSE 75 ms before the intercept.
    let w = 0.08;
    let open_start = t_r - smoothstep_at(1.0 - S_OPEN) * w;
    let close_start = t_c - 0.075 - smoothstep_at(S_CLOSE) * w;
    let s1_at = |t: f64| 1.0 - smoothstep(t, open_start, w) + smoothstep(t, close_start, w);

    let tool = cup_tool(panda, task.ball);
    // Palm up, fingers pointing back towards the robot (see the URDF's hand mount).
    let palm_up = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let ik = IkOptions {
        max_iterations: 100,
        ..IkOptions::default()
    };
    let mut seed = HOLD_SEED;
    let mut values = Vec::with_capacity(STEPS * 12);
    for i in 0..STEPS {
        let t = i as f64 * FRAME_DT;
        let p = cup_at(t);
        let target = Isometry3::from_parts(Translation3::from(p), palm_up);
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
        let ball = if t < t_r {
            p
        } else if t < t_c {
            ballistic(&release_point, &v_r, t - t_r)
        } else {
            p
        };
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
}

/// Result of one attempt: the task, and the accepted trajectory or the rejection reason.
type Attempt = (TaskParams, std::result::Result<Trajectory, &'static str>);

/// Generates `n` successful expert trajectories in parallel (rayon), drawing task
/// parameters from `seed`; attempt j tosses `ball_mix[j % len]`. Shows a progress bar.
pub fn generate(
    n: usize,
    ball_mix: &[Ball],
    seed: u64,
) -> Result<(Vec<(TaskParams, Trajectory)>, ExpertStats)> {
    if ball_mix.is_empty() {
        return Err(Error::invalid("expert::generate", "ball_mix is empty"));
    }
    let panda = Panda::load()?;
    let options = EpisodeOptions::default();
    let start = std::time::Instant::now();
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "expert {bar:40} {pos}/{len} accepted [{elapsed_precise}, eta {eta}] {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut stats = ExpertStats::default();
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
                let result = match plan(&panda, &task) {
                    Err(_) => Err("plan failed"),
                    Ok(plan) => {
                        let out = Episode::run_with(&panda, &plan.trajectory, ball, &options)?;
                        match out.failure {
                            None => Ok(out.with_observed_ball(&plan.trajectory)),
                            Some(f) => Err(f.name()),
                        }
                    }
                };
                bar.inc(u64::from(result.is_ok()));
                Ok((task, result))
            })
            .collect();
        next += batch;
        for r in results {
            let (task, result) = r?;
            *stats.attempted.entry(task.ball.name()).or_default() += 1;
            match result {
                Ok(traj) => {
                    *stats.accepted.entry(task.ball.name()).or_default() += 1;
                    if accepted.len() < n {
                        accepted.push((task, traj));
                    }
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
