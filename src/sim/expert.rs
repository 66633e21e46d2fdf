//! The scripted robot expert: toss-and-catch trajectories inside every limit of the Panda.
//!
//! All joints move along one straight joint-space line ([`TossLine`]: at the anchor the
//! cup point goes straight up and the palm barely tilts; the posture is chosen so that a
//! +-0.05 rad offset on every joint barely bends the path) with one jerk-limited time law
//! ([`TimeLaw`]), so every joint's speed, acceleration and jerk are a fixed multiple of the
//! law's and the limits are met by construction (checked again at 1 kHz for every
//! trajectory, torque and torque rate included). One posture serves both balls. The toss,
//! from rest at the hold point:
//! 1. a slow dip (or rise) along the line to the stroke's start, so that the release
//!    happens [`TaskParams::release_lift`] above the hold point;
//! 2. the stroke: acceleration ramps up to about 10 m/s^2 (its level sets the release
//!    speed), holds, then swings down through zero to -[`DECELERATION`]; the hand lets
//!    go [`RELEASE_LEAD`] before the palm's acceleration passes -g, where the ball
//!    separates by itself with the palm's speed and flies ballistically, while the palm
//!    keeps falling away from it faster than g for [`FALL_TIME`];
//! 3. braking: the acceleration swings up to at most [`BRAKE_LIMIT`] and back to zero,
//!    ending at rest; the ball lands on the palm while it is still moving down (a soft
//!    catch), and the hand starts closing [`CLOSE_LEAD`] before the planned landing.
//!
//! Ramps from and to zero last [`RAMP`] (three frames), swings across zero [`SWITCH`]
//! (five frames), and every breakpoint falls on a frame time, so the 1 kHz interpolation
//! reproduces the law exactly. Where on the line the release happens is chosen per task so
//! that the planned landing is on the cup (see [`plan`]). The lateral offset of the task is
//! not performed by the robot (the palm meets the ball only on a vertical line); the human
//! model still performs it.
//!
//! Every planned trajectory is executed in the simulator; only successful ones are kept,
//! with the ball channels replaced by the ball position the simulation observed.

use super::episode::{Episode, EpisodeOptions};
use super::hand::{capture_center, S_CLOSE, S_OPEN};
use super::panda::{Panda, DOF, GRAVITY};
use super::time_law::{Piece, TimeLaw};
use super::toss_line::TossLine;
use crate::data::channels::{Embodiment, STEPS};
use crate::data::{TaskParams, Trajectory};
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::task::Ball;
use nalgebra::{Isometry3, Translation3, Vector3};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Seconds between frames of expert trajectories (the datasets' 50 Hz, 128 frames = 2.54 s).
pub const FRAME_DT: f64 = crate::data::channels::DT;
/// Duration of every acceleration ramp of the law, s (three frames: a datasheet-jerk
/// switch of a few ms cannot be carried by 20 ms frames).
pub const RAMP: f64 = 3.0 * FRAME_DT;
/// Duration of the two ramps that swing the acceleration across zero (up to down at the
/// release, down to braking), s: five frames, because a faster swing of joint 2's torque
/// breaks the 1000 Nm/s torque-rate limit.
pub const SWITCH: f64 = 5.0 * FRAME_DT;
/// Deceleration of the palm after the release, m/s^2: 3.2 m/s^2 beyond g, so the ball
/// separates by itself and keeps separating under a 5-frame moving average of the
/// trajectory (11 m/s^2 did not).
pub const DECELERATION: f64 = 13.0;
/// How long the palm holds [`DECELERATION`], s (0.16 s: the downward speed it reaches
/// stays inside joint 7's speed limit; 0.2 s broke it by 2-8 %).
pub const FALL_TIME: f64 = 0.16;
/// Largest braking acceleration after the catch, m/s^2.
pub const BRAKE_LIMIT: f64 = 10.0;
/// The hand lets go (s1 through S_OPEN) this long before the planned separation, s.
/// Until then the fingers hold the ball; from then it lies loose on the palm, which
/// still accelerates sideways (the bend of the straight joint line), so the ball rolls.
/// On the first toss line (0.25 rad/m of tilt, 3.6 m/s^2 sideways) opening at the
/// acceleration's zero crossing, 50 ms earlier, rolled the ball 2.6-3.4 cm off the cup by
/// the landing; 10 ms left 0.8-1.6 cm. The palm then presses the ball with about 0.1 g,
/// so the fingers opening is all that changes.
pub const RELEASE_LEAD: f64 = 0.01;
/// Time the hand needs to open fully (s1 from 1 to 0) and to close (0 to 1), s.
pub const SYNERGY_SWITCH: f64 = 0.06;
/// The hand starts closing (s1 through S_CLOSE) this long before the planned landing, s:
/// the fingers then reach the ball [`super::hand::FINGER_REACH_TIME`] later, once it
/// lies in the palm.
pub const CLOSE_LEAD: f64 = 0.1;
/// The centre of the toss region (the cup point at the line's anchor), m in the base frame:
/// where other planners (the RRT* baseline) put their hold point.
pub const HOLD_POINT: [f64; 3] = super::toss_line::TOSS_ANCHOR;
/// A palm yaw for other planners' hold pose in the toss region, rad (the RRT* baseline's;
/// not the expert's own, which [`TossLine::expert`] searches: 1.57 rad today).
pub const PALM_YAW: f64 = std::f64::consts::FRAC_PI_2;
/// A seed posture for inverse kinematics in the toss region (used by the RRT* baseline;
/// not the expert's anchor, which [`TossLine::expert`] searches).
pub const HOLD_SEED: [f64; DOF] = [-0.07, 0.07, -0.35, -2.09, 1.35, 1.21, 0.94];
/// Range of release positions on the line that [`plan`] chooses from, m above the anchor.
pub const RELEASE_PLACEMENTS: (f64, f64) = (-0.06, 0.09);
/// Duration of the dip before the stroke, s.
const DIP_TIME: f64 = 0.4;

/// Rounds a time to the frame grid.
fn on_frames(t: f64) -> f64 {
    (t / FRAME_DT).round() * FRAME_DT
}

/// The stroke (from rest, at time 0 and position 0) for an upward acceleration `a_up` held
/// for `hold_up` s, then falling at [`DECELERATION`] and braking to rest.
fn stroke_pieces(a_up: f64, hold_up: f64) -> Vec<Piece> {
    let down = DECELERATION;
    let mut pieces = vec![
        Piece::new(RAMP, 0.0, a_up),
        Piece::new(hold_up, a_up, a_up),
        Piece::new(SWITCH, a_up, -down),
        Piece::new(FALL_TIME, -down, -down),
    ];
    // The speed the braking must cancel (the down level's share of both swings counted
    // here: each linear swing contributes half its duration at either level), then the
    // shortest frame-aligned braking hold with the brake level at most BRAKE_LIMIT:
    // v + a_b (SWITCH / 2 + hold + RAMP / 2) = 0.
    let v = a_up * (0.5 * RAMP + hold_up + 0.5 * SWITCH) - down * (SWITCH + FALL_TIME);
    let mut hold = 0.0;
    let brake = loop {
        let a_b = -v / (0.5 * SWITCH + hold + 0.5 * RAMP);
        if a_b <= BRAKE_LIMIT || hold > 1.0 {
            break a_b;
        }
        hold += FRAME_DT;
    };
    pieces.push(Piece::new(SWITCH, -down, brake));
    if hold > 0.0 {
        pieces.push(Piece::new(hold, brake, brake));
    }
    pieces.push(Piece::new(RAMP, brake, 0.0));
    pieces
}

/// Time (s from the law's start) at which the law's acceleration first falls to `level`
/// during the release ramp (piece 2), found by bisection on the linear ramp.
fn ramp_crossing(law: &TimeLaw, level: f64) -> Option<f64> {
    let (t0, t1) = (law.piece_start(2)?, law.piece_start(3)?);
    if !(law.eval(t0 + 1e-9)[2] >= level && law.eval(t1 - 1e-9)[2] <= level) {
        return None;
    }
    let (mut lo, mut hi) = (t0, t1);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if law.eval(mid)[2] > level {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The toss stroke of one release speed: its pieces and the time into them at which the
/// ball separates from the palm.
#[derive(Clone, Debug)]
struct Stroke {
    pieces: Vec<Piece>,
    /// Separation time from the stroke's start, s.
    separation: f64,
}

/// The stroke whose ball leaves the palm at `speed` m/s: the hold of the upward
/// acceleration on the frame grid (the shortest that keeps the level at or below 10.5
/// m/s^2), the level by bisection.
fn stroke_for_speed(speed: f64) -> Result<Stroke> {
    let separation_speed = |a_up: f64, hold: f64| -> Option<f64> {
        let law = TimeLaw::new(0.0, 0.0, &stroke_pieces(a_up, hold));
        ramp_crossing(&law, -GRAVITY).map(|t| law.eval(t)[1])
    };
    for k in 0..20 {
        let hold = k as f64 * FRAME_DT;
        let top = 10.0;
        if separation_speed(top, hold).is_none_or(|v| v < speed) {
            continue;
        }
        let (mut lo, mut hi) = (1.0, top);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if separation_speed(mid, hold).is_some_and(|v| v < speed) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let pieces = stroke_pieces(hi, hold);
        let law = TimeLaw::new(0.0, 0.0, &pieces);
        let separation = ramp_crossing(&law, -GRAVITY)
            .ok_or_else(|| Error::invalid("expert", "stroke without separation"))?;
        return Ok(Stroke { pieces, separation });
    }
    Err(Error::invalid(
        "expert task",
        format!("release speed {speed} m/s is beyond the arm's stroke"),
    ))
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
    /// Planned release time (the ball separates from the palm), s.
    pub release_time: f64,
    /// Planned ball velocity at release, m/s.
    pub release_velocity: Vector3<f64>,
    /// Planned release point (cup point), m.
    pub release_point: Vector3<f64>,
    /// Planned catch (landing) time, s.
    pub catch_time: f64,
    /// Planned catch point, m.
    pub catch_point: Vector3<f64>,
    /// Horizontal distance of the ball from the cup point at the planned landing, m.
    pub catch_offset: f64,
}

/// The frame whose pose the expert plans: the cup point, rigidly attached to panda_link8.
pub fn cup_tool(panda: &Panda, ball: Ball) -> Isometry3<f64> {
    panda.hand_mount() * Translation3::from(capture_center(ball))
}

/// The expert's toss line, searched once per process (for the first `panda` it is asked
/// with: the shipped model everywhere in this crate). It is one posture for every ball,
/// searched with the heaviest (the tennis ball, whose weight bounds the torques of the
/// lighter one); the light ball's own best posture needs more of joint 7's speed (1.01-1.05x
/// its limit at the task's release speeds).
pub fn expert_line(panda: &Panda) -> Result<&'static TossLine> {
    static LINE: std::sync::OnceLock<std::result::Result<TossLine, String>> =
        std::sync::OnceLock::new();
    LINE.get_or_init(|| TossLine::expert(panda, Ball::Tennis).map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|e| Error::Robot(format!("expert toss line: {e}")))
}

/// Plans the toss-and-catch for `task` (no simulation; see the module notes).
///
/// A straight joint line bends the cup's path by about c s^2 / 2, so where on the line
/// the release happens decides how far off the cup the ball lands (it leaves with the
/// tangent's horizontal speed and the palm drifts meanwhile). The release is placed, per
/// task, where the planned landing is closest to the cup: a scan of
/// [`RELEASE_PLACEMENTS`] then a golden-section refinement around the best.
pub fn plan(panda: &Panda, task: &TaskParams) -> Result<ExpertPlan> {
    check_task(task)?;
    // The stroke depends on the release speed alone: found once, not at every release
    // position the search below tries (its bisections were 9 % of the data stage, all of
    // planning 21 %).
    let stroke = stroke_for_speed(task.release_speed)?;
    // The golden-section search below meets some release positions again, bit for bit
    // (about a quarter of its points): each is planned once. Only identical inputs are
    // reused, so the plan is the one without the memo.
    let memo = std::cell::RefCell::new(Vec::<(u64, f64)>::new());
    let offset_at = |r: f64| -> Result<f64> {
        if let Some(&(_, o)) = memo.borrow().iter().find(|(bits, _)| *bits == r.to_bits()) {
            return Ok(o);
        }
        let o = plan_with_release_at(panda, task, &stroke, r)?.catch_offset;
        memo.borrow_mut().push((r.to_bits(), o));
        Ok(o)
    };
    let (lo, hi) = RELEASE_PLACEMENTS;
    let steps = 12;
    let grid: Vec<f64> = (0..=steps)
        .map(|k| lo + (hi - lo) * k as f64 / steps as f64)
        .collect();
    let mut best: Option<(f64, f64)> = None;
    let mut first_error = None;
    for &r in &grid {
        match offset_at(r) {
            Ok(o) if best.is_none_or(|(_, b)| o < b) => best = Some((r, o)),
            Ok(_) => {}
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    let Some((r0, _)) = best else {
        return Err(first_error.unwrap_or_else(|| Error::invalid("expert task", "no plan")));
    };
    // Golden-section search on the bracket around the best grid point.
    let h = (hi - lo) / steps as f64;
    let (mut a, mut b) = ((r0 - h).max(lo), (r0 + h).min(hi));
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let score = |r: f64| offset_at(r).unwrap_or(f64::INFINITY);
    for _ in 0..30 {
        let (c, d) = (b - ratio * (b - a), a + ratio * (b - a));
        if score(c) < score(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let refined = 0.5 * (a + b);
    let r = if score(refined) <= score(r0) {
        refined
    } else {
        r0
    };
    plan_with_release_at(panda, task, &stroke, r)
}

/// Checks that `task`'s parameters are finite and usable by the planner.
fn check_task(task: &TaskParams) -> Result<()> {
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
    Ok(())
}

/// The plan of `task`, whose stroke is `stroke` (of the task's release speed), with the
/// release `release_above_anchor` m above the line's anchor.
fn plan_with_release_at(
    panda: &Panda,
    task: &TaskParams,
    stroke: &Stroke,
    release_above_anchor: f64,
) -> Result<ExpertPlan> {
    let duration = (STEPS - 1) as f64 * FRAME_DT;
    let line = expert_line(panda)?;
    let sep_in_stroke = stroke.separation;
    let stroke_law = TimeLaw::new(0.0, 0.0, &stroke.pieces);
    let rise_to_release = stroke_law.eval(sep_in_stroke)[0];
    // Positions on the line (m of cup travel from the anchor).
    let stroke_start = release_above_anchor - rise_to_release;
    let hold = release_above_anchor - task.release_lift;
    // Times: the stroke starts on a frame so that the release is near the task's phase.
    let t_stroke = on_frames(task.release_phase * duration - sep_in_stroke);
    let t_dip = t_stroke - FRAME_DT - DIP_TIME;
    if t_dip < 0.1 {
        return Err(Error::invalid(
            "expert task",
            format!(
                "release at {:.3} s leaves no time to wind up",
                task.release_phase * duration
            ),
        ));
    }
    // The dip: ramp to -a, ramp to +a, ramp to 0 (quarter, half, quarter), moving by
    // (stroke_start - hold); its distance is linear in a.
    let dip = |a: f64| {
        let q = DIP_TIME / 4.0;
        [
            Piece::new(q, 0.0, -a),
            Piece::new(2.0 * q, -a, a),
            Piece::new(q, a, 0.0),
        ]
    };
    let unit = TimeLaw::new(0.0, 0.0, &dip(1.0)).end_state().0;
    let a_dip = (stroke_start - hold) / unit;
    let mut pieces: Vec<Piece> = dip(a_dip).to_vec();
    pieces.push(Piece::new(FRAME_DT, 0.0, 0.0));
    pieces.extend_from_slice(&stroke.pieces);
    let law = TimeLaw::new(t_dip, hold, &pieces);
    if law.end_time() > duration - 0.3 {
        return Err(Error::invalid(
            "expert task",
            format!("the toss ends at {:.3} s, too late", law.end_time()),
        ));
    }
    // The law must end at rest: a trajectory that stops moving only because its frames
    // run out is one libfranka would abort (an unbounded deceleration at the end).
    let (_, end_speed) = law.end_state();
    if end_speed.abs() > 1e-9 {
        return Err(Error::invalid(
            "expert",
            format!("the toss law ends moving at {end_speed:.3e} m/s"),
        ));
    }

    // The ball: separates at t_r with the cup point's velocity, then flies ballistically.
    let tool = cup_tool(panda, task.ball);
    // The cup point's position (the landing search calls it hundreds of times, so no
    // Jacobian here; the release below adds the velocity once).
    let cup_point_at = |t: f64| -> Vector3<f64> {
        (panda.forward_kinematics(&line.at(law.eval(t)[0])) * tool)
            .translation
            .vector
    };
    let t_r = t_stroke + sep_in_stroke;
    let release_point = cup_point_at(t_r);
    let release_velocity = {
        let [s, v, a, _] = law.eval(t_r);
        let [q, qd, _] = line.state(s, v, a);
        let qd = nalgebra::SVector::<f64, DOF>::from_column_slice(&qd);
        (panda.jacobian(&q, &tool) * qd)
            .fixed_rows::<3>(0)
            .into_owned()
    };
    let ball_at = |t: f64| super::episode::ballistic(&release_point, &release_velocity, t - t_r);
    // Landing: the first time after the apex at which the ball is back at the cup point's
    // height (1 ms steps, then bisection).
    let gap = |t: f64| ball_at(t).z - cup_point_at(t).z;
    let mut t_c = t_r + release_velocity.z / GRAVITY;
    while gap(t_c) > 0.0 {
        t_c += 1e-3;
        if t_c > law.end_time() {
            return Err(Error::invalid(
                "expert task",
                "the ball lands after the stroke",
            ));
        }
    }
    let (mut lo, mut hi) = (t_c - 1e-3, t_c);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if gap(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let t_c = hi;
    let catch_point = ball_at(t_c);
    let catch_offset = (catch_point - cup_point_at(t_c)).xy().norm();

    // Synergy 1: through S_OPEN where the stroke's acceleration crosses zero (the ball is
    // pressed on the palm until then), through S_CLOSE CLOSE_LEAD before the landing.
    let open_at = t_r - RELEASE_LEAD;
    let w = SYNERGY_SWITCH;
    let open_start = open_at - smoothstep_at(1.0 - S_OPEN) * w;
    let close_start = t_c - CLOSE_LEAD - smoothstep_at(S_CLOSE) * w;
    let s1_at = |t: f64| 1.0 - smoothstep(t, open_start, w) + smoothstep(t, close_start, w);

    let mut values = Vec::with_capacity(STEPS * 12);
    for i in 0..STEPS {
        let t = i as f64 * FRAME_DT;
        let q = line.at(law.eval(t)[0]);
        let ball = if t > t_r && t < t_c {
            ball_at(t)
        } else {
            cup_point_at(t)
        };
        values.extend(q.iter().map(|v| *v as f32));
        values.push(s1_at(t) as f32);
        values.push(0.0);
        values.extend(ball.iter().map(|v| *v as f32));
    }
    Ok(ExpertPlan {
        trajectory: Trajectory::new(Embodiment::Robot, FRAME_DT, values)?,
        release_time: t_r,
        release_velocity,
        release_point,
        catch_time: t_c,
        catch_point,
        catch_offset,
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
pub type Attempt = (
    u64,
    TaskParams,
    std::result::Result<Trajectory, &'static str>,
);

/// Attempts `range` of an expert run seeded with `seed`, in parallel: attempt j tosses
/// `ball_mix[j % len]` with the task drawn from `Rng::for_item(seed, j)`; results in
/// attempt order. A shard of a run is a range of its attempts.
pub fn attempt_range(
    panda: &Panda,
    range: std::ops::Range<u64>,
    ball_mix: &[Ball],
    seed: u64,
    options: &EpisodeOptions,
    bar: &indicatif::ProgressBar,
) -> Result<Vec<Attempt>> {
    if ball_mix.is_empty() {
        return Err(Error::invalid("expert::attempt_range", "ball_mix is empty"));
    }
    range
        .into_par_iter()
        .map(|j| {
            let mut rng = Rng::for_item(seed, j);
            let ball = ball_mix[(j % ball_mix.len() as u64) as usize];
            let task = TaskParams::sample(&mut rng, ball);
            let result = match plan(panda, &task) {
                Err(_) => Err("plan failed"),
                Ok(plan) => {
                    let out = Episode::run_with(panda, &plan.trajectory, ball, options)?;
                    match out.failure {
                        None => Ok(out.with_observed_ball(&plan.trajectory)),
                        Some(f) => Err(f.name()),
                    }
                }
            };
            bar.inc(u64::from(result.is_ok()));
            Ok((j, task, result))
        })
        .collect()
}

/// The next batch of attempts [`generate`] makes when `missing` trajectories are still
/// missing: what the acceptance seen so far (`None`: nothing attempted yet, taken as all)
/// needs on average, at least one attempt per thread.
///
/// The result is the first `n` accepted attempts in attempt order however the attempts
/// are batched; a batch larger than needed only simulates episodes that are thrown away
/// (a quarter more than `n`, as [`first_batch`] makes, was a fifth of the data stage at
/// the expert's 100 % acceptance).
fn next_batch(missing: usize, acceptance: Option<f64>, threads: usize) -> u64 {
    // Floored so that a run that has accepted nothing yet still grows its batches boundedly.
    let rate = acceptance.unwrap_or(1.0).max(0.05);
    ((missing as f64 / rate).ceil() as usize).max(threads.max(1)) as u64
}

/// The first batch of attempts a sharded expert run splits between its shards for `n`
/// trajectories: a little more than `n`, so that at an acceptance above 80 % it holds
/// the `n` trajectories the unsharded run keeps (the merge refuses otherwise).
pub fn first_batch(n: usize) -> u64 {
    (n + n / 4 + 4) as u64
}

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
        let missing = n - accepted.len();
        let acceptance =
            (stats.attempted.values().sum::<usize>() > 0).then(|| stats.overall_acceptance());
        let batch = next_batch(missing, acceptance, stats.threads);
        let results = attempt_range(panda, next..next + batch, ball_mix, seed, &options, &bar);
        next += batch;
        for (index, task, result) in results? {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_is_what_the_acceptance_so_far_needs_and_at_least_one_per_thread() {
        assert_eq!(next_batch(200, None, 2), 200);
        assert_eq!(next_batch(200, Some(1.0), 2), 200);
        // 20 / 0.9 = 22.2.
        assert_eq!(next_batch(20, Some(0.9), 2), 23);
        assert_eq!(next_batch(1, Some(1.0), 2), 2);
        assert_eq!(next_batch(1, Some(1.0), 0), 1);
        // Nothing accepted yet: twenty times what is missing, not unbounded.
        assert_eq!(next_batch(10, Some(0.0), 2), 200);
    }
}
