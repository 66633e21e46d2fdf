//! The nearest trajectory inside the Panda's limits with the same timing.
//!
//! A learned decoder's trajectory can break a limit by a little here and there (an
//! acceleration overshoot at the toss, frame-to-frame roughness that the 1 kHz torque rate
//! feels). Slowing the whole trajectory down would fix the limits and break the task: the
//! ball leaves the palm only while the palm decelerates faster than g. So this changes the
//! joint angles, not the clock: per joint it finds the frames closest (least squares) to
//! the given ones whose cubic spline (the one [`ControlSamples`] executes) keeps
//!
//! - angles inside the joint range,
//! - velocity at every frame and half-frame, acceleration at every frame and jerk on every
//!   interval within `margin` of their limits,
//! - velocity zero at the first and last frame (the arm starts at rest and holds the last
//!   frame afterwards; the check of one trajectory does not see either jump).
//!
//! These constraints are linear in the frames, so each joint is a small convex quadratic
//! programme, solved by ADMM (Boyd et al., "Distributed Optimization and Statistical
//! Learning via the Alternating Direction Method of Multipliers", 2011, sec. 5).
//!
//! Torque couples the joints through the arm's inertia, so it is not one of the linear
//! constraints: after each projection the full [`limits::check`] runs; where torque still
//! exceeds a joint's limit, that joint's acceleration bound shrinks by the excess, and
//! where torque rate does, every joint's jerk bound shrinks by it (the mass matrix couples
//! them); then those joints are projected again. The result carries the last check: a
//! trajectory this cannot bring inside the limits within [`ProjectionOptions::rounds`] is
//! returned as far as it got, and its report says so; nothing is passed off as feasible
//! that is not.

use super::cholesky::Cholesky;
use super::interpolate::{validate_robot, ControlSamples, CONTROL_RATE_HZ};
use super::limits::{self, LimitKind, LimitReport, DDDQ_MAX, DDQ_MAX, DQ_MAX, Q_MAX, Q_MIN};
use super::panda::DOF;
use super::spline_operator::SplineOperator;
use crate::data::Trajectory;
use crate::error::Result;
use crate::task::Ball;
use nalgebra::{DMatrix, DVector};

/// One tick of the 1 kHz control loop, s.
const CONTROL_DT: f64 = 1.0 / CONTROL_RATE_HZ;

/// Settings of [`project`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectionOptions {
    /// Fraction of each velocity, acceleration and jerk limit the result may use.
    pub margin: f64,
    /// Largest number of projections (each followed by the full limit check).
    pub rounds: usize,
    /// Largest number of ADMM iterations per joint and projection.
    pub iterations: usize,
    /// Stop ADMM when no constraint is off by more than this fraction of its bound.
    pub tolerance: f64,
}

impl Default for ProjectionOptions {
    fn default() -> Self {
        // 0.95: the expert's own margin. The spline's velocity peaks between the sampled
        // half-frames and its torque is checked only after the fact, so a little room is
        // needed for the check at 1 kHz to pass.
        Self {
            margin: 0.95,
            rounds: 6,
            iterations: 4000,
            tolerance: 1e-3,
        }
    }
}

/// What [`project`] returns.
#[derive(Clone, Debug)]
pub struct Projection {
    /// The projected trajectory (synergies and ball channels untouched).
    pub trajectory: Trajectory,
    /// The full limit check of `trajectory`.
    pub report: LimitReport,
    /// Projections made (0: the input already passed).
    pub rounds: usize,
    /// ADMM iterations used, summed over joints and rounds.
    pub iterations: usize,
    /// RMS change of the joint angles, rad.
    pub change_rms: f64,
}

/// The joint angles of `traj` moved as little as possible (per joint, least squares) so
/// that it passes the limit check when tossing `ball`, with the same frames and timing.
pub fn project(traj: &Trajectory, ball: Ball, options: &ProjectionOptions) -> Result<Projection> {
    validate_robot(traj, "limit projection")?;
    let report = limits::check(traj, ball)?;
    if report.ok() && starts_and_ends_at_rest(traj)? {
        return Ok(Projection {
            trajectory: traj.clone(),
            report,
            rounds: 0,
            iterations: 0,
            change_rms: 0.0,
        });
    }
    let frames = traj.steps();
    let operator = ProjectionOperator::new(frames, traj.dt);
    let mut acceleration_bound: [f64; DOF] = std::array::from_fn(|j| options.margin * DDQ_MAX[j]);
    let mut jerk_bound: [f64; DOF] = std::array::from_fn(|j| options.margin * DDDQ_MAX[j]);
    let mut out = traj.clone();
    let mut report = report;
    let mut rounds = 0;
    let mut iterations = 0;
    let mut dirty = [true; DOF];
    // Factors and the matrix buffer, handed from joint to joint and round to round.
    let mut workspace = FactorWorkspace::default();
    while rounds < options.rounds && dirty.iter().any(|d| *d) {
        rounds += 1;
        for joint in (0..DOF).filter(|&j| dirty[j]) {
            let target: Vec<f64> = traj.channel(joint).iter().map(|v| *v as f64).collect();
            let bounds = JointBounds {
                lower: Q_MIN[joint],
                upper: Q_MAX[joint],
                velocity: options.margin * DQ_MAX[joint],
                acceleration: acceleration_bound[joint],
                jerk: jerk_bound[joint],
            };
            let (q, used) = operator.project(&target, &bounds, options, &mut workspace)?;
            iterations += used;
            for (frame, v) in out.values.chunks_mut(traj.dim()).zip(&q) {
                frame[joint] = *v as f32;
            }
        }
        report = limits::check(&out, ball)?;
        dirty = [false; DOF];
        let mut torque_rate_excess: f64 = 1.0;
        for v in &report.violations {
            let ratio = (v.value / v.limit).abs().max(1.0) * 1.05;
            match v.kind {
                // A joint's torque is mostly gravity plus its own inertia times its
                // acceleration.
                LimitKind::Torque => {
                    acceleration_bound[v.joint] /= ratio;
                    dirty[v.joint] = true;
                }
                // Torque rate is mostly M(q) times the jerk of every joint (the mass
                // matrix couples them), so all jerks come down by the excess.
                LimitKind::TorqueRate => torque_rate_excess = torque_rate_excess.max(ratio),
                // The linear constraints already hold these with margin; a breach here
                // means the solver did not converge, and another round will not help.
                _ => {}
            }
        }
        if torque_rate_excess > 1.0 {
            let peaks = peak_jerks(&out)?;
            for (joint, bound) in jerk_bound.iter_mut().enumerate() {
                // Floored: a joint that does not jerk at all would get a zero bound.
                let floor = 1e-3 * DDDQ_MAX[joint];
                *bound = bound.min(peaks[joint]).max(floor) / torque_rate_excess;
                dirty[joint] = true;
            }
        }
    }
    let change_rms = joint_rms_difference(traj, &out);
    Ok(Projection {
        trajectory: out,
        report,
        rounds,
        iterations,
        change_rms,
    })
}

/// ADMM's z- and scaled dual update, `z = clamp(A q + w, l, u)` and `w += A q - z`, in
/// one pass over slices without allocating; returns the primal residual `max |A q - z|`.
fn z_and_dual_step(z: &mut [f64], w: &mut [f64], aq: &[f64], lower: &[f64], upper: &[f64]) -> f64 {
    /// Rows per chunk, each with its own running maximum: one maximum would be a chain of
    /// dependent operations that the loop waits on, and a fixed-size chunk lets the
    /// compiler keep the maxima in one register. A maximum is exact in any order.
    const LANES: usize = 8;
    let n = z.len();
    let (w, aq, lower, upper) = (&mut w[..n], &aq[..n], &lower[..n], &upper[..n]);
    let mut primal = [0.0f64; LANES];
    let row = |i: usize, z: &mut [f64], w: &mut [f64]| -> f64 {
        let v = aq[i] + w[i];
        // f64::clamp without its check that the bounds are ordered (JointRows makes them
        // so), as two selects rather than branches: which bound is hit changes from row to
        // row. (The same result as `if v < l { l } else if v > u { u } else { v }` for
        // l <= u, NaN included.)
        let above_lower = if v < lower[i] { lower[i] } else { v };
        let zi = if above_lower > upper[i] {
            upper[i]
        } else {
            above_lower
        };
        z[i] = zi;
        let r = aq[i] - zi;
        w[i] += r;
        r.abs()
    };
    let whole = n - n % LANES;
    for start in (0..whole).step_by(LANES) {
        for (lane, max) in primal.iter_mut().enumerate() {
            let r = row(start + lane, z, w);
            // A select, not f64::max: the same for a maximum that starts at 0 and so is
            // never NaN, and without f64::max's NaN handling in the loop.
            *max = if r > *max { r } else { *max };
        }
    }
    for i in whole..n {
        let r = row(i, z, w);
        primal[0] = if r > primal[0] { r } else { primal[0] };
    }
    primal.iter().fold(0.0, |m, &r| if r > m { r } else { m })
}

/// Whether the spline of every joint of `traj` has (nearly) zero velocity at both ends.
fn starts_and_ends_at_rest(traj: &Trajectory) -> Result<bool> {
    let samples = ControlSamples::from_trajectory(traj, 1.0 / traj.dt)?;
    let (Some(first), Some(last)) = (samples.qd.first(), samples.qd.last()) else {
        return Ok(false);
    };
    // 1e-3 of the limit: a stop a person would not see as a jump.
    Ok((0..DOF).all(|j| first[j].abs().max(last[j].abs()) <= 1e-3 * DQ_MAX[j]))
}

/// Largest |jerk| of each joint in `traj`'s spline at the 1 kHz ticks, rad/s^3 (not at
/// the frames alone, where rounding may pick the same interval twice).
fn peak_jerks(traj: &Trajectory) -> Result<[f64; DOF]> {
    let samples = ControlSamples::from_trajectory(traj, CONTROL_RATE_HZ)?;
    let mut peaks = [0.0f64; DOF];
    for tick in &samples.qddd {
        for (peak, jerk) in peaks.iter_mut().zip(tick) {
            *peak = peak.max(jerk.abs());
        }
    }
    Ok(peaks)
}

fn joint_rms_difference(a: &Trajectory, b: &Trajectory) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (fa, fb) in a.values.chunks(a.dim()).zip(b.values.chunks(b.dim())) {
        for j in 0..DOF {
            sum += ((fa[j] - fb[j]) as f64).powi(2);
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

/// Buffers of the ADMM's factors, kept from one joint's programme to the next: each
/// programme factors several matrices of `frames x frames`, and fresh buffers of that size
/// are fresh pages every time.
#[derive(Default)]
struct FactorWorkspace {
    /// Factors no programme holds now, to refactor.
    spare: Vec<Cholesky>,
    /// The matrix being factored.
    matrix: Vec<f64>,
}

/// Bounds of one joint.
struct JointBounds {
    lower: f64,
    upper: f64,
    velocity: f64,
    acceleration: f64,
    jerk: f64,
}

/// The constraint rows of one joint's programme that do not depend on its bounds: the
/// spline operator, and the Gram matrices `D^T D` of its blocks (from which each joint's
/// normal matrix is a weighted sum).
struct ProjectionOperator {
    spline: SplineOperator,
    /// Gram matrices of the velocity rows (knots and half-knots), the acceleration rows
    /// and the jerk rows.
    gram_velocity: DMatrix<f64>,
    gram_acceleration: DMatrix<f64>,
    gram_jerk: DMatrix<f64>,
    /// The velocity rows at the first and the last knot (the rest constraints).
    rest_rows: [DVector<f64>; 2],
}

impl ProjectionOperator {
    fn new(frames: usize, dt: f64) -> ProjectionOperator {
        let spline = SplineOperator::new(frames, dt);
        let dense = DMatrix::from_row_slice(spline.rows(), frames, &spline.dense());
        let [kv, _, ka, kj] = spline.offsets();
        let gram = |from: usize, to: usize| {
            let block = dense.rows(from, to - from);
            block.tr_mul(&block)
        };
        let rest_rows = [kv, kv + frames - 1].map(|r| dense.row(r).transpose());
        ProjectionOperator {
            gram_velocity: gram(kv, ka),
            gram_acceleration: gram(ka, kj),
            gram_jerk: gram(kj, spline.rows()),
            rest_rows,
            spline,
        }
    }

    /// The frames closest to `target` within `bounds`, by ADMM on
    /// `min 1/2 |q - target|^2  s.t.  l <= A q <= u` with every row of `A` scaled to its
    /// bound (so one tolerance fits all); returns them with the iterations used.
    fn project(
        &self,
        target: &[f64],
        bounds: &JointBounds,
        options: &ProjectionOptions,
        workspace: &mut FactorWorkspace,
    ) -> Result<(Vec<f64>, usize)> {
        let n = target.len();
        let rows = JointRows::new(&self.spline, bounds);
        let q_hat = DVector::from_column_slice(target);
        let ata = self.normal_matrix(&rows);
        // rho balances the objective (curvature 1) against constraints whose rows are
        // ~1e3 per radian; residual balancing below adapts it.
        let rho_start = 1.0 / ata.diagonal().max().max(f64::EPSILON);
        let mut rho = rho_start;
        // rho only ever doubles or halves, and residual balancing often flips it back, so
        // each Cholesky factor of I + rho A^T A is kept by its power of two (2^k rho_start
        // is exact, so the iterates are those of factoring anew).
        let mut power: i32 = 0;
        let mut factors: Vec<(i32, Cholesky)> = Vec::new();
        let FactorWorkspace { spare, matrix } = workspace;
        let mut factor = |rho: f64| {
            // Symmetric, so nalgebra's column-major storage is also row-major.
            matrix.clear();
            matrix.extend(ata.as_slice().iter().map(|v| v * rho));
            for i in 0..n {
                matrix[i * n + i] += 1.0;
            }
            let what = "the limit projection's normal matrix";
            match spare.pop() {
                Some(mut reused) => reused.refactor(matrix, n, what).map(|()| reused),
                None => Cholesky::factor(matrix, n, what),
            }
        };
        factors.push((power, factor(rho)?));
        let mut current = 0;
        let mut q = q_hat.clone();
        let mut aq = DVector::zeros(rows.len());
        rows.apply(&self.spline, &q, &mut aq);
        let mut z = aq.zip_zip_map(&rows.lower, &rows.upper, |v, l, u| v.clamp(l, u));
        let mut w = DVector::zeros(z.len());
        let mut at_y = DVector::zeros(n);
        let mut z_old = z.clone();
        // Scratch of the loop: z - w, and z - z_old.
        let mut difference = DVector::zeros(z.len());
        let mut iterations = 0;
        // The dual residual rho |A^T (z - z_old)|, which costs one transposed product.
        let dual = |z: &DVector<f64>,
                    z_old: &DVector<f64>,
                    rho: f64,
                    difference: &mut DVector<f64>,
                    at_y: &mut DVector<f64>| {
            z.sub_to(z_old, difference);
            rows.apply_transpose(&self.spline, difference, at_y);
            at_y.amax() * rho
        };
        for iteration in 0..options.iterations {
            iterations = iteration + 1;
            z.sub_to(&w, &mut difference);
            rows.apply_transpose(&self.spline, &difference, &mut at_y);
            q.copy_from(&q_hat);
            q.axpy(rho, &at_y, 1.0);
            factors[current].1.solve_in_place(q.as_mut_slice())?;
            rows.apply(&self.spline, &q, &mut aq);
            std::mem::swap(&mut z, &mut z_old);
            // z = clamp(A q + w), w += A q - z, and the primal residual |A q - z|, in one pass.
            let primal = z_and_dual_step(
                z.as_mut_slice(),
                w.as_mut_slice(),
                aq.as_slice(),
                rows.lower.as_slice(),
                rows.upper.as_slice(),
            );
            if primal <= options.tolerance
                && iteration > 0
                && dual(&z, &z_old, rho, &mut difference, &mut at_y) <= options.tolerance
            {
                break;
            }
            // Residual balancing (Boyd et al., sec. 3.4.1), every 50 iterations.
            if iteration % 50 == 49 {
                let dual = dual(&z, &z_old, rho, &mut difference, &mut at_y);
                let scale = if primal > 10.0 * dual {
                    2.0
                } else if dual > 10.0 * primal {
                    0.5
                } else {
                    1.0
                };
                // Bounded so that I + rho A^T A stays well conditioned.
                let scale = if (rho * scale / rho_start).log10().abs() > 6.0 {
                    1.0
                } else {
                    scale
                };
                if scale != 1.0 {
                    rho *= scale;
                    w /= scale;
                    power += if scale > 1.0 { 1 } else { -1 };
                    current = match factors.iter().position(|(p, _)| *p == power) {
                        Some(i) => i,
                        None => {
                            factors.push((power, factor(rho)?));
                            factors.len() - 1
                        }
                    };
                }
            }
        }
        workspace.spare.extend(factors.into_iter().map(|(_, f)| f));
        // The last z-step's violation is within the tolerance; a final clamp keeps the
        // hard joint range, 1 urad inside so that rounding to the f32 frames stays in.
        let inside = 1e-6;
        let q = q
            .iter()
            .map(|v| v.clamp(bounds.lower + inside, bounds.upper - inside))
            .collect();
        Ok((q, iterations))
    }

    /// `A^T A` of one joint's scaled rows, from the block Gram matrices.
    fn normal_matrix(&self, rows: &JointRows) -> DMatrix<f64> {
        let n = self.spline.samples();
        let [angle, velocity, acceleration, jerk] = rows.block_scales;
        let mut ata = DMatrix::identity(n, n) * angle.powi(2)
            + &self.gram_velocity * velocity.powi(2)
            + &self.gram_acceleration * acceleration.powi(2)
            + &self.gram_jerk * jerk.powi(2);
        // The two rest rows carry their own scale instead of the velocity block's.
        let extra = rows.rest_scale.powi(2) - velocity.powi(2);
        for row in &self.rest_rows {
            ata += row * row.transpose() * extra;
        }
        ata
    }
}

/// One joint's constraint rows `[angle (n); spline rows]`, each scaled to its bound, and
/// their lower and upper bounds (velocity 0 at the first and last frame).
struct JointRows {
    /// Scale of the angle, velocity, acceleration and jerk rows.
    block_scales: [f64; 4],
    /// Scale of the two rest rows (velocity at the first and last frame).
    rest_scale: f64,
    /// Scale of every spline row, in the operator's order.
    spline_scales: Vec<f64>,
    lower: DVector<f64>,
    upper: DVector<f64>,
}

impl JointRows {
    fn new(spline: &SplineOperator, b: &JointBounds) -> JointRows {
        let n = spline.samples();
        let rows = n + spline.rows();
        // Angles, scaled to the half range: (q - mid) / half in [-1, 1].
        let (mid, half) = (0.5 * (b.lower + b.upper), 0.5 * (b.upper - b.lower));
        let block_scales = [
            1.0 / half,
            1.0 / b.velocity,
            1.0 / b.acceleration,
            1.0 / b.jerk,
        ];
        let [kv, _, ka, kj] = spline.offsets();
        let mut spline_scales = vec![0.0; spline.rows()];
        spline_scales[kv..ka].fill(block_scales[1]);
        spline_scales[ka..kj].fill(block_scales[2]);
        spline_scales[kj..].fill(block_scales[3]);
        // Rest at both ends, scaled to what the limit check allows there (the arm rests
        // before and after, so the first and last 1 kHz tick see v / 1 ms as an
        // acceleration) rather than to the velocity bound.
        let rest_scale = block_scales[1] * b.velocity / (b.acceleration * CONTROL_DT);
        let mut lower = DVector::from_element(rows, -1.0);
        let mut upper = DVector::from_element(rows, 1.0);
        for i in 0..n {
            lower[i] = mid / half - 1.0;
            upper[i] = mid / half + 1.0;
        }
        for k in [kv, kv + n - 1] {
            spline_scales[k] = rest_scale;
            lower[n + k] = 0.0;
            upper[n + k] = 0.0;
        }
        JointRows {
            block_scales,
            rest_scale,
            spline_scales,
            lower,
            upper,
        }
    }

    fn len(&self) -> usize {
        self.lower.len()
    }

    /// `out = A q`.
    fn apply(&self, spline: &SplineOperator, q: &DVector<f64>, out: &mut DVector<f64>) {
        let n = q.len();
        let (angle, rest) = out.as_mut_slice().split_at_mut(n);
        for (o, v) in angle.iter_mut().zip(q.iter()) {
            *o = v * self.block_scales[0];
        }
        spline.apply(q.as_slice(), rest);
        for (o, s) in rest.iter_mut().zip(&self.spline_scales) {
            *o *= s;
        }
    }

    /// `out = A^T y`.
    fn apply_transpose(&self, spline: &SplineOperator, y: &DVector<f64>, out: &mut DVector<f64>) {
        let n = out.len();
        let (angle, rest) = y.as_slice().split_at(n);
        spline.apply_transpose_of(|r| rest[r] * self.spline_scales[r], out.as_mut_slice());
        for (o, v) in out.iter_mut().zip(angle) {
            *o += v * self.block_scales[0];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::channels::{Embodiment, ROBOT_DIM};

    const HOME: [f64; DOF] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];

    /// 60 frames at 20 ms with joint `joint` at `f(frame)` rad (others at HOME), hand closed.
    fn trajectory(joint: usize, f: impl Fn(usize) -> f64) -> Trajectory {
        let mut values = Vec::new();
        for frame in 0..60 {
            let mut q = HOME;
            q[joint] = f(frame);
            values.extend(q.iter().map(|v| *v as f32));
            values.extend_from_slice(&[1.0, 0.0, 0.4, 0.0, 0.3]);
        }
        Trajectory::new(Embodiment::Robot, 0.02, values).unwrap()
    }

    /// Rest, a smooth step of `height` rad over `frames` frames from frame 10, rest.
    fn step(joint: usize, height: f64, frames: f64) -> Trajectory {
        trajectory(joint, move |f| {
            let u = ((f as f64 - 10.0) / frames).clamp(0.0, 1.0);
            HOME[joint] + height * u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
        })
    }

    #[test]
    fn a_feasible_trajectory_is_returned_unchanged() {
        // 0.3 rad over 0.8 s (min-jerk: peak speed 0.70 rad/s, acceleration 2.7 rad/s^2).
        let slow = step(1, 0.3, 40.0);
        assert!(limits::check(&slow, Ball::Light).unwrap().ok());
        let p = project(&slow, Ball::Light, &ProjectionOptions::default()).unwrap();
        assert_eq!(p.rounds, 0);
        assert_eq!(p.trajectory.values, slow.values);
    }

    #[test]
    fn every_interval_has_its_own_jerk_row() {
        // The acceleration is continuous and linear on each interval, so interval k's jerk
        // is (a(k + 1) - a(k)) / dt. Rows taken at the knots picked interval 58 twice
        // (59 * 0.02 / 0.02 rounds down) and left interval 59 unconstrained.
        let (frames, dt) = (128, 0.02);
        let op = SplineOperator::new(frames, dt);
        let q: Vec<f64> = (0..frames)
            .map(|i| (0.37 * i as f64).sin() + 1e-3 * (i * i) as f64)
            .collect();
        let mut out = vec![0.0; op.rows()];
        op.apply(&q, &mut out);
        let [_, _, ka, kj] = op.offsets();
        let spline = crate::sim::spline::CubicSpline::natural(&q, dt);
        for k in 0..frames - 1 {
            let want = (out[ka + k + 1] - out[ka + k]) / dt;
            let jerk = out[kj + k];
            assert!(
                (jerk - want).abs() <= 1e-6 * want.abs().max(1.0),
                "interval {k}: {jerk} vs {want}"
            );
            let executed = spline.eval((k as f64 + 0.5) * dt)[3];
            assert!((jerk - executed).abs() <= 1e-6 * executed.abs().max(1.0));
        }
    }

    #[test]
    fn the_normal_matrix_is_a_t_a_of_the_scaled_rows() {
        // The weighted sum of block Gram matrices equals A^T A built column by column
        // from the scaled rows (the rest rows included), on a size no block divides.
        let (frames, dt) = (23, 0.02);
        let operator = ProjectionOperator::new(frames, dt);
        let bounds = JointBounds {
            lower: -2.0,
            upper: 1.5,
            velocity: 2.0,
            acceleration: 14.0,
            jerk: 6000.0,
        };
        let rows = JointRows::new(&operator.spline, &bounds);
        let mut a = DMatrix::zeros(rows.len(), frames);
        let mut column = DVector::zeros(rows.len());
        for i in 0..frames {
            let unit = DVector::from_fn(frames, |r, _| f64::from(u8::from(r == i)));
            rows.apply(&operator.spline, &unit, &mut column);
            a.set_column(i, &column);
        }
        let want = a.transpose() * &a;
        let got = operator.normal_matrix(&rows);
        let scale = want.amax();
        assert!((got - &want).amax() <= 1e-12 * scale);
        // And the transposed product agrees with the dense transpose.
        let y = DVector::from_fn(rows.len(), |r, _| (0.7 * r as f64).sin());
        let mut aty = DVector::zeros(frames);
        rows.apply_transpose(&operator.spline, &y, &mut aty);
        let dense = a.transpose() * y;
        assert!((aty - &dense).amax() <= 1e-9 * dense.amax().max(1.0));
    }

    #[test]
    fn a_too_fast_step_is_moved_inside_every_limit_with_its_frames_and_timing() {
        // 0.5 rad in 0.2 s on joint 4: min-jerk peak speed 4.7 rad/s (limit 2.175),
        // acceleration 48 rad/s^2 (limit 12.5).
        let fast = step(3, 0.5, 10.0);
        let before = limits::check(&fast, Ball::Light).unwrap();
        assert!(before.peak(LimitKind::Velocity) > 2.0, "{before}");
        let options = ProjectionOptions::default();
        let p = project(&fast, Ball::Light, &options).unwrap();
        assert!(p.report.ok(), "{}", p.report);
        assert_eq!(
            (p.trajectory.dt, p.trajectory.steps()),
            (fast.dt, fast.steps())
        );
        // Inside the margin on velocity and acceleration (the half-frame samples leave a
        // little room for the spline's peak between them).
        assert!(
            p.report.peak(LimitKind::Velocity) <= options.margin + 0.01,
            "{}",
            p.report
        );
        assert!(
            p.report.peak(LimitKind::Acceleration) <= options.margin + 1e-3,
            "{}",
            p.report
        );
        // Only joint 4's frames changed, the hand's channels not at all.
        for (a, b) in p
            .trajectory
            .values
            .chunks(ROBOT_DIM)
            .zip(fast.values.chunks(ROBOT_DIM))
        {
            for c in (0..ROBOT_DIM).filter(|&c| c != 3) {
                assert_eq!(a[c], b[c], "channel {c}");
            }
        }
        // It still goes from the start to near the end within the 50-frame window: the
        // projection bends the step, it does not cancel it.
        let end = p.trajectory.values[59 * ROBOT_DIM + 3] as f64;
        assert!((end - (HOME[3] + 0.5)).abs() < 0.05, "ends at {end}");
        assert!(p.change_rms > 0.0);
        // Projecting again changes nothing: the result is a fixed point.
        let again = project(&p.trajectory, Ball::Light, &options).unwrap();
        assert_eq!(again.rounds, 0);
    }

    #[test]
    fn a_trajectory_outside_the_joint_range_is_clamped_onto_it() {
        // Joint 4 held 0.05 rad above its upper limit (-0.0698 rad): the nearest feasible
        // trajectory holds it at the limit.
        let over = trajectory(3, |_| Q_MAX[3] + 0.05);
        let p = project(&over, Ball::Light, &ProjectionOptions::default()).unwrap();
        for frame in p.trajectory.values.chunks(ROBOT_DIM) {
            assert!((frame[3] as f64 - Q_MAX[3]).abs() < 1e-5, "{}", frame[3]);
        }
        assert!(p.report.ok(), "{}", p.report);
    }

    #[test]
    fn a_trajectory_that_starts_moving_is_brought_to_rest_at_both_ends() {
        // Joint 1 at a constant 0.5 rad/s throughout: legal inside, a velocity step at both
        // ends. The nearest trajectory that starts and ends at rest is feasible.
        let moving = trajectory(0, |f| 0.5 * 0.02 * f as f64);
        assert!(!limits::check(&moving, Ball::Light).unwrap().ok());
        let p = project(&moving, Ball::Light, &ProjectionOptions::default()).unwrap();
        assert!(p.report.ok(), "{}", p.report);
        let s = ControlSamples::from_trajectory(&p.trajectory, 1000.0).unwrap();
        assert!(s.qd[0][0].abs() < 1e-2 && s.qd[s.len() - 1][0].abs() < 1e-2);
    }
}
