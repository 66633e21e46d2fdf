//! The adaptive catch: from the moment the tracker confirms free flight, the arm's
//! remaining command is re-planned at every fused detection so that the cup meets the
//! predicted intercept, inside every joint limit.
//!
//! The open-loop command (what a method generated) stays the backbone; the planner adds a
//! joint-space offset to it:
//!
//! 1. **Where**: the tracker's predicted crossing of the cup's own height along the
//!    current command (found by a few fixed-point steps: the ball falls several times
//!    faster than the cup). The cup's horizontal miss there is the error; the vertical is
//!    met by the timing.
//! 2. **How much**: the joint offset that moves the cup point by that error, by damped
//!    least squares on the cup's position Jacobian at the commanded posture of the catch,
//!    weighted by each joint's acceleration room ([`cup_step`]).
//! 3. **How**: per joint a quintic from the offset's current position, velocity and
//!    acceleration to rest at the new offset, [`CatchPlannerConfig::arrive_before`] s
//!    before the catch, held afterwards (so the command stays C2: no acceleration step).
//! 4. **Within the limits**: the whole remaining command (from this tick to the end) is
//!    checked against every limit (`limits::first_breach_from`, torque and torque rate
//!    included). If it breaks one, smaller fractions of the correction are tried; if none
//!    passes, the previous plan stays. So the planner never commands a breach.
//! 5. **The hand**: from the first plan on the planner owns the closure s1: open until
//!    [`FINGER_REACH_TIME`] + [`CatchPlannerConfig::close_early`] before the
//!    predicted catch, then closing, so that the fingers can enclose the ball from just
//!    before it lands (the hand still grasps only on contact, see `sim::hand`).

use super::ball_tracker::{BallTracker, Intercept};
use super::quintic::Quintic;
use crate::error::Result;
use crate::sim::expert::cup_tool;
use crate::sim::hand::FINGER_REACH_TIME;
use crate::sim::interpolate::ControlSamples;
use crate::sim::limits::{first_breach_from, DDQ_MAX};
use crate::sim::{Ball, Panda, DOF};
use nalgebra::{Isometry3, Matrix3, Point3, SMatrix, SVector, Vector3};
use std::time::Instant;

/// Fractions of the full correction tried in turn until one stays inside the limits.
const FRACTIONS: [f64; 4] = [1.0, 0.7, 0.45, 0.2];

/// Settings of [`CatchPlanner`].
#[derive(Clone, Debug, PartialEq)]
pub struct CatchPlannerConfig {
    /// The correction is complete this long before the predicted catch, s.
    pub arrive_before: f64,
    /// No new plan once the predicted catch is nearer than this, s (the last correction
    /// needs time to be executed smoothly).
    pub min_lead: f64,
    /// Damping of the least-squares step, in metres of cup motion per radian.
    pub damping: f64,
    /// Largest cup correction attempted, m; a larger miss is left alone.
    pub max_correction: f64,
    /// How long before the finger reach time the closing starts, s.
    pub close_early: f64,
}

impl Default for CatchPlannerConfig {
    /// Arrive 10 ms early, last plan 60 ms before the catch, damping 0.02, corrections
    /// up to 12 cm, fingers ready 20 ms before the predicted contact.
    fn default() -> Self {
        CatchPlannerConfig {
            arrive_before: 0.010,
            min_lead: 0.060,
            damping: 0.02,
            max_correction: 0.12,
            close_early: 0.020,
        }
    }
}

/// What one call of [`CatchPlanner::update`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlanOutcome {
    /// The track is not (yet) confirmed free flight.
    NotConfirmed,
    /// The ball does not come down through the cup's height.
    NoIntercept,
    /// The predicted catch is too near for another correction.
    TooLate,
    /// The miss is larger than [`CatchPlannerConfig::max_correction`].
    OutOfReach { miss: f64 },
    /// A new command: `fraction` of the correction of `miss` m was committed.
    Planned { miss: f64, fraction: f64 },
    /// Every fraction broke a limit; the previous command stays.
    Infeasible { miss: f64 },
}

/// Counts and cost of a planner's updates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlannerStats {
    /// Updates with a confirmed track.
    pub updates: usize,
    /// Updates that committed a new command.
    pub planned: usize,
    /// Updates where every fraction broke a limit.
    pub infeasible: usize,
    /// Total and largest wall time of one update, s.
    pub seconds: f64,
    pub max_seconds: f64,
}

/// The joint offset currently added to the open-loop command.
#[derive(Clone, Debug)]
struct Offset {
    start_tick: usize,
    joints: [Quintic; DOF],
}

impl Offset {
    fn zero() -> Offset {
        Offset {
            start_tick: 0,
            joints: [Quintic::hold(0.0); DOF],
        }
    }

    /// Every joint's offset once the blend is over.
    fn end(&self) -> [f64; DOF] {
        self.joints.map(|q| q.eval(f64::INFINITY)[0])
    }

    /// Position, velocity, acceleration and jerk of every joint's offset at `tick`.
    fn at(&self, tick: usize, dt: f64) -> [[f64; 4]; DOF] {
        let tau = tick.saturating_sub(self.start_tick) as f64 * dt;
        self.joints.map(|q| q.eval(tau))
    }
}

/// The planner of the module docs, for one episode.
pub struct CatchPlanner<'a> {
    panda: &'a Panda,
    ball: Ball,
    tool: Isometry3<f64>,
    config: CatchPlannerConfig,
    /// The open-loop command.
    base: ControlSamples,
    offset: Offset,
    /// Predicted catch of the last update.
    last_intercept: Option<Intercept>,
    /// Whether the catch was imminent at an update: no plans after that.
    finished: bool,
    pub stats: PlannerStats,
}

impl<'a> CatchPlanner<'a> {
    /// A planner adding to the open-loop command `base` of an episode tossing `ball`.
    pub fn new(
        panda: &'a Panda,
        ball: Ball,
        base: &ControlSamples,
        config: CatchPlannerConfig,
    ) -> CatchPlanner<'a> {
        CatchPlanner {
            panda,
            ball,
            tool: cup_tool(panda, ball),
            config,
            base: base.clone(),
            offset: Offset::zero(),
            last_intercept: None,
            finished: false,
            stats: PlannerStats::default(),
        }
    }

    /// The catch predicted at the last update (None before the first).
    pub fn last_intercept(&self) -> Option<&Intercept> {
        self.last_intercept.as_ref()
    }

    /// Re-plans `command` from `tick` on with the tracker's latest estimate. `command`
    /// must be the base plus the planner's previous offset (what this planner left it).
    pub fn update(
        &mut self,
        tick: usize,
        tracker: &BallTracker,
        command: &mut ControlSamples,
    ) -> Result<PlanOutcome> {
        if self.finished {
            return Ok(PlanOutcome::TooLate);
        }
        if !tracker.confirmed() {
            return Ok(PlanOutcome::NotConfirmed);
        }
        let started = Instant::now();
        let outcome = self.plan(tick, tracker, command);
        let secs = started.elapsed().as_secs_f64();
        self.stats.updates += 1;
        self.stats.seconds += secs;
        self.stats.max_seconds = self.stats.max_seconds.max(secs);
        match outcome {
            Ok(PlanOutcome::Planned { .. }) => self.stats.planned += 1,
            Ok(PlanOutcome::Infeasible { .. }) => self.stats.infeasible += 1,
            _ => {}
        }
        outcome
    }

    fn plan(
        &mut self,
        tick: usize,
        tracker: &BallTracker,
        command: &mut ControlSamples,
    ) -> Result<PlanOutcome> {
        let dt = command.dt;
        let now = tick as f64 * dt;
        let last = command.len() - 1;
        let tick_at = |t: f64| ((t / dt).round().max(0.0) as usize).min(last);
        // The crossing of the cup's height along the current command: the ball falls
        // several times faster than the cup, so a few fixed-point steps settle it.
        let cup_z_at = |t: f64| self.cup(&command.q[tick_at(t)]).z;
        let guess = self.last_intercept.map_or(now + 0.15, |i| i.time);
        let Some(mut intercept) = tracker.intercept_height(cup_z_at(guess)) else {
            return Ok(PlanOutcome::NoIntercept);
        };
        for _ in 0..3 {
            let Some(i) = tracker.intercept_height(cup_z_at(intercept.time)) else {
                return Ok(PlanOutcome::NoIntercept);
            };
            intercept = i;
        }
        self.last_intercept = Some(intercept);
        if intercept.time - now < self.config.min_lead {
            // The catch is imminent: the command stays as it is for this episode.
            self.finished = true;
            return Ok(PlanOutcome::TooLate);
        }
        let catch_tick = tick_at(intercept.time);
        let q_catch = command.q[catch_tick];
        let cup = self.cup(&q_catch);
        let mut error = intercept.position - cup;
        error.z = 0.0;
        let miss = error.norm();
        if miss > self.config.max_correction {
            return Ok(PlanOutcome::OutOfReach { miss });
        }
        let arrive_tick = tick_at(intercept.time - self.config.arrive_before);
        let step = self.least_squares_step(&q_catch, &error, tick..arrive_tick.max(tick + 1));
        // At least 20 ms to blend, or the quintic's acceleration is unbounded.
        let ticks = arrive_tick
            .saturating_sub(tick)
            .max((0.02 / dt).round() as usize);
        let current = self.offset.at(tick, dt);
        let previous_end = self.offset.end();
        let close_at = intercept.time - FINGER_REACH_TIME - self.config.close_early;
        for fraction in FRACTIONS {
            let joints: [Quintic; DOF] = std::array::from_fn(|j| {
                let [x, v, a, _] = current[j];
                // The offset the last plan ends at, plus this plan's share of the step.
                let end = previous_end[j] + fraction * step[j];
                Quintic::to_rest(x, v, a, end, ticks as f64 * dt)
            });
            let offset = Offset {
                start_tick: tick,
                joints,
            };
            let mut candidate = command.clone();
            self.apply(&offset, tick, close_at, &mut candidate);
            if first_breach_from(self.panda, &candidate, self.ball, tick).is_none() {
                *command = candidate;
                self.offset = offset;
                return Ok(PlanOutcome::Planned { miss, fraction });
            }
        }
        Ok(PlanOutcome::Infeasible { miss })
    }

    /// Writes base + `offset` into `command` from `tick` on, and the hand's closure.
    fn apply(&self, offset: &Offset, tick: usize, close_at: f64, command: &mut ControlSamples) {
        let dt = command.dt;
        for k in tick..command.len() {
            for (j, [x, v, a, jerk]) in offset.at(k, dt).into_iter().enumerate() {
                command.q[k][j] = self.base.q[k][j] + x;
                command.qd[k][j] = self.base.qd[k][j] + v;
                command.qdd[k][j] = self.base.qdd[k][j] + a;
                command.qddd[k][j] = self.base.qddd[k][j] + jerk;
            }
            command.s1[k] = if k as f64 * dt >= close_at { 1.0 } else { 0.0 };
        }
    }

    /// The cup point at `q`, base frame.
    fn cup(&self, q: &[f64; DOF]) -> Point3<f64> {
        Point3::from(
            (self.panda.forward_kinematics(q) * self.tool)
                .translation
                .vector,
        )
    }

    /// Joint step moving the cup by `error` (see [`cup_step`]).
    fn least_squares_step(
        &self,
        q: &[f64; DOF],
        error: &Vector3<f64>,
        window: std::ops::Range<usize>,
    ) -> SVector<f64, DOF> {
        let weights = acceleration_room(&self.base, window);
        cup_step(
            self.panda,
            &self.tool,
            q,
            error,
            self.config.damping,
            &weights,
        )
    }
}

/// Squared acceleration room of each joint over the ticks `window` of `command`: its
/// limit less the command's peak there, at least 5 % of the limit (the weights of
/// [`cup_step`]).
pub fn acceleration_room(command: &ControlSamples, window: std::ops::Range<usize>) -> [f64; DOF] {
    std::array::from_fn(|j| {
        let peak = command.qdd[window.start.min(command.len())..window.end.min(command.len())]
            .iter()
            .map(|a| a[j].abs())
            .fold(0.0, f64::max);
        (DDQ_MAX[j] - peak).max(0.05 * DDQ_MAX[j]).powi(2)
    })
}

/// Joint step moving the cup point `tool` at `q` by `error`: weighted damped least
/// squares `W J^T (J W J^T + lambda^2 I)^-1 error` on the cup's 3 x 7 position Jacobian,
/// with `W` = diag(`weights`), so joints with more room move more. The palm's
/// orientation is left free: keeping it exactly takes the wrist and upper-arm joints,
/// whose acceleration the toss has used, while joint 1 alone moves the cup sideways and
/// tilts a 12-degree palm by under a degree for 5 cm (a ball lands on it all the same).
pub fn cup_step(
    panda: &Panda,
    tool: &Isometry3<f64>,
    q: &[f64; DOF],
    error: &Vector3<f64>,
    damping: f64,
    weights: &[f64; DOF],
) -> SVector<f64, DOF> {
    let jacobian = panda.jacobian(q, tool);
    let position = jacobian.fixed_view::<3, DOF>(0, 0).into_owned();
    let w = SMatrix::<f64, DOF, DOF>::from_diagonal(&SVector::from_column_slice(weights));
    let normal_matrix =
        position * w * position.transpose() + Matrix3::identity() * damping * damping;
    // Symmetric positive definite for damping > 0; a zero step otherwise.
    match normal_matrix.cholesky() {
        Some(c) => w * position.transpose() * c.solve(error),
        None => SVector::zeros(),
    }
}
