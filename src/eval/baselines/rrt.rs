//! Dynamic RRT*: a sampling-based joint-space planner through the hold, release and catch
//! configurations of the task read off a human demonstration, time-parameterised within
//! the Panda's limits to a 128-frame trajectory with the synergy schedule.
//!
//! Key points: the demo's ball positions at hold, release and catch ([`demo_task`]), taken
//! as displacements from the held ball in metres (the task is defined in metres for both
//! bodies) and added to the robot's hold point [`HOLD_POINT`]; each becomes a cup-point
//! pose with the palm up (fingers along +y, the robot's own convention) and a
//! configuration by damped-least-squares IK.
//!
//! What it can and cannot do. RRT* plans geometric paths, not a throw: a path has no
//! velocity. The release velocity is therefore handled by a fixed stroke primitive, not by
//! the planner: a straight joint-space line from a dip configuration (straight below the
//! release point) through the release configuration, along which a quintic time law
//! reaches the demo's upward release speed at the release configuration (reduced if a
//! joint would exceed its speed limit) while decelerating at g + 2.5 m/s^2 (so the ball
//! separates), then brakes to rest along the same line. RRT* (with rewiring) plans the
//! transfers hold -> dip and brake -> catch, with collision checks against the table, the
//! robot's base column and optional sphere obstacles; each transfer runs rest to rest with
//! a minimum-jerk time law over the path's arc length, as fast as the available time
//! allows and no faster than the joint speed and acceleration limits allow. The palm
//! then waits at the catch configuration, placed [`CATCH_DROP`] below the demo's catch
//! point: a palm that stopped under the rising ball would keep it inside the hand's
//! capture region (the Panda cannot pull away faster than about g), so the planner gets
//! the palm out from under the ball by moving down to wait for it, and the hand closes as
//! the ball is due there. The ball then lands on a palm at rest (a hard catch, not one
//! moving with the ball as the expert's), and timing errors of the demo read-off
//! (release speed, catch time) are not corrected. RRT* paths are not shortcut, so they are as jagged as
//! the sampling leaves them.

use super::demo_task::{demo_task, DemoTask};
use super::retarget::dls_track;
use crate::data::channels::{DT, ROBOT_DIM, STEPS};
use crate::data::{Embodiment, Trajectory};
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::sim::expert::{cup_tool, HOLD_POINT, HOLD_SEED, PALM_YAW};
use crate::sim::hand::{S_CLOSE, S_OPEN};
use crate::sim::limits::{DDQ_MAX, DQ_MAX};
use crate::sim::panda::{DOF, GRAVITY};
use crate::sim::{Ball, Panda};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A joint configuration, rad.
pub type Config = [f64; DOF];

/// Settings of the RRT* search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RrtConfig {
    /// Samples drawn per planned segment.
    pub iterations: usize,
    /// Largest extension of the tree per sample, rad (joint-space Euclidean).
    pub step: f64,
    /// Radius within which a new node looks for a cheaper parent and rewires, rad.
    pub neighbour_radius: f64,
    /// Probability of sampling the goal instead of a uniform configuration.
    pub goal_bias: f64,
    /// Spacing of the collision checks along an edge, rad.
    pub edge_resolution: f64,
}

impl Default for RrtConfig {
    fn default() -> Self {
        Self {
            iterations: 600,
            step: 0.35,
            neighbour_radius: 0.8,
            goal_bias: 0.1,
            edge_resolution: 0.05,
        }
    }
}

/// The geometry collision checks are made against (simple shapes around the link chain).
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionModel {
    /// Radius of the capsules around the segments joining link frame origins, m.
    pub link_radius: f64,
    /// Least height of any capsule above the table top (z = 0), m.
    pub table_clearance: f64,
    /// Radius of the base column (about the z axis, up to [`Self::base_height`]) that the
    /// forearm, wrist and hand must stay out of, m.
    pub base_radius: f64,
    /// Height of the base column, m.
    pub base_height: f64,
    /// Extra sphere obstacles (centre, radius), m.
    pub spheres: Vec<(Vector3<f64>, f64)>,
}

impl Default for CollisionModel {
    fn default() -> Self {
        Self {
            link_radius: 0.06,
            table_clearance: 0.02,
            base_radius: 0.12,
            base_height: 0.35,
            spheres: Vec::new(),
        }
    }
}

fn segment_point_distance(a: &Vector3<f64>, b: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let u = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * u - p).norm()
}

impl CollisionModel {
    /// Whether configuration `q` is within the joint limits and touches nothing.
    pub fn config_free(&self, panda: &Panda, q: &Config) -> bool {
        if !panda.within_limits(q) {
            return false;
        }
        let frames = panda.frames(q);
        let origins: Vec<Vector3<f64>> = frames.iter().map(|f| f.translation.vector).collect();
        // Segments from panda_link2's origin on (link0-1 stand on the table by design).
        for i in 2..origins.len() - 1 {
            let (a, b) = (&origins[i], &origins[i + 1]);
            if a.z.min(b.z) - self.link_radius < self.table_clearance {
                return false;
            }
            for (c, r) in &self.spheres {
                if segment_point_distance(a, b, c) < self.link_radius + r {
                    return false;
                }
            }
        }
        // Wrist, flange and palm (frames 6..=9) outside the base column.
        origins[6..].iter().all(|p| {
            p.z > self.base_height
                || (p.x * p.x + p.y * p.y).sqrt() > self.base_radius + self.link_radius
        })
    }

    /// Whether the straight joint-space edge a -> b is free, checked every `resolution` rad.
    pub fn edge_free(&self, panda: &Panda, a: &Config, b: &Config, resolution: f64) -> bool {
        let d = distance(a, b);
        let n = (d / resolution).ceil().max(1.0) as usize;
        (1..=n).all(|k| self.config_free(panda, &lerp(a, b, k as f64 / n as f64)))
    }
}

/// Joint-space Euclidean distance, rad.
pub fn distance(a: &Config, b: &Config) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn lerp(a: &Config, b: &Config, u: f64) -> Config {
    std::array::from_fn(|j| a[j] + (b[j] - a[j]) * u)
}

struct Node {
    q: Config,
    parent: usize,
    cost: f64,
}

/// Plans a collision-free joint-space path from `start` to `goal` with RRT* (nearest
/// extension, best parent within the neighbour radius, rewiring of the neighbours);
/// returns the waypoints, `start` first and `goal` last.
pub fn rrt_star(
    panda: &Panda,
    collision: &CollisionModel,
    start: &Config,
    goal: &Config,
    config: &RrtConfig,
    rng: &mut Rng,
) -> Result<Vec<Config>> {
    for (what, q) in [("start", start), ("goal", goal)] {
        if !collision.config_free(panda, q) {
            return Err(Error::Robot(format!(
                "RRT*: {what} configuration {q:?} is in collision or outside the joint limits"
            )));
        }
    }
    let limits = panda.limits();
    let mut nodes = vec![Node {
        q: *start,
        parent: 0,
        cost: 0.0,
    }];
    let mut best_goal: Option<(usize, f64)> = None;
    let consider_goal = |nodes: &Vec<Node>, i: usize, best: &mut Option<(usize, f64)>| {
        let d = distance(&nodes[i].q, goal);
        if d <= config.step
            && best.is_none_or(|(_, c)| nodes[i].cost + d < c)
            && collision.edge_free(panda, &nodes[i].q, goal, config.edge_resolution)
        {
            *best = Some((i, nodes[i].cost + d));
        }
    };
    consider_goal(&nodes, 0, &mut best_goal);
    for _ in 0..config.iterations {
        let sample: Config = if rng.uniform() < config.goal_bias {
            *goal
        } else {
            std::array::from_fn(|j| rng.range(limits[j].lower, limits[j].upper))
        };
        let nearest = (0..nodes.len())
            .min_by(|&a, &b| {
                distance(&nodes[a].q, &sample).total_cmp(&distance(&nodes[b].q, &sample))
            })
            .unwrap_or(0);
        let d = distance(&nodes[nearest].q, &sample);
        if d < 1e-9 {
            continue;
        }
        let new = lerp(&nodes[nearest].q, &sample, (config.step / d).min(1.0));
        if !collision.config_free(panda, &new) {
            continue;
        }
        let neighbours: Vec<usize> = (0..nodes.len())
            .filter(|&i| distance(&nodes[i].q, &new) <= config.neighbour_radius)
            .collect();
        // Cheapest collision-free parent among the neighbours (the nearest node included).
        let mut parent = None;
        let mut candidates = neighbours.clone();
        if !candidates.contains(&nearest) {
            candidates.push(nearest);
        }
        candidates.sort_by(|&a, &b| {
            (nodes[a].cost + distance(&nodes[a].q, &new))
                .total_cmp(&(nodes[b].cost + distance(&nodes[b].q, &new)))
        });
        for &c in &candidates {
            if collision.edge_free(panda, &nodes[c].q, &new, config.edge_resolution) {
                parent = Some(c);
                break;
            }
        }
        let Some(parent) = parent else { continue };
        let cost = nodes[parent].cost + distance(&nodes[parent].q, &new);
        nodes.push(Node {
            q: new,
            parent,
            cost,
        });
        let id = nodes.len() - 1;
        // Rewire: neighbours reached more cheaply through the new node.
        for &i in &neighbours {
            let through = cost + distance(&new, &nodes[i].q);
            if through + 1e-12 < nodes[i].cost
                && collision.edge_free(panda, &new, &nodes[i].q, config.edge_resolution)
            {
                let delta = nodes[i].cost - through;
                nodes[i].parent = id;
                // Descendants get cheaper by the same amount.
                let mut stack = vec![i];
                while let Some(k) = stack.pop() {
                    nodes[k].cost -= delta;
                    stack.extend((1..nodes.len()).filter(|&m| nodes[m].parent == k && m != k));
                }
            }
        }
        consider_goal(&nodes, id, &mut best_goal);
        if let Some((g, _)) = best_goal {
            // A rewire may have made the recorded best cheaper; refresh it.
            best_goal = Some((g, nodes[g].cost + distance(&nodes[g].q, goal)));
        }
    }
    let (mut i, _) = best_goal.ok_or_else(|| {
        Error::Robot(format!(
            "RRT*: no path to the goal in {} iterations ({} nodes)",
            config.iterations,
            nodes.len()
        ))
    })?;
    let mut path = vec![*goal];
    loop {
        path.push(nodes[i].q);
        if i == 0 {
            break;
        }
        i = nodes[i].parent;
    }
    path.reverse();
    Ok(path)
}

/// Total joint-space length of a waypoint path, rad.
pub fn path_length(path: &[Config]) -> f64 {
    path.windows(2).map(|w| distance(&w[0], &w[1])).sum()
}

/// The configuration at arc length `s` along a waypoint path (clamped to its ends).
fn along(path: &[Config], s: f64) -> Config {
    let mut left = s.max(0.0);
    for w in path.windows(2) {
        let d = distance(&w[0], &w[1]);
        if left <= d && d > 0.0 {
            return lerp(&w[0], &w[1], left / d);
        }
        left -= d;
    }
    *path.last().unwrap_or(&[0.0; DOF])
}

/// Scalar quintic matching position, velocity and acceleration at both ends over `[0, T]`.
#[derive(Clone, Copy, Debug)]
struct Quintic1 {
    c: [f64; 6],
    duration: f64,
}

impl Quintic1 {
    fn new(duration: f64, (p0, v0, a0): (f64, f64, f64), (p1, v1, a1): (f64, f64, f64)) -> Self {
        let t = duration;
        let (t2, t3, t4, t5) = (t * t, t.powi(3), t.powi(4), t.powi(5));
        let h = p1 - p0;
        Self {
            c: [
                p0,
                v0,
                0.5 * a0,
                (20.0 * h - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3),
                (-30.0 * h + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2) / (2.0 * t4),
                (12.0 * h - 6.0 * (v1 + v0) * t - (a0 - a1) * t2) / (2.0 * t5),
            ],
            duration,
        }
    }

    fn at(&self, t: f64) -> f64 {
        let u = t.clamp(0.0, self.duration);
        let c = &self.c;
        c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))))
    }
}

/// Shortest rest-to-rest minimum-jerk duration along a waypoint path within each joint's
/// speed and acceleration limits: the profile's peak path speed is 1.875 L/T and peak path
/// acceleration 5.774 L/T^2, and joint j moves |dq_j/ds| times as fast as the path
/// parameter on each piece (the corners' extra acceleration is not counted).
fn min_transfer_time(path: &[Config]) -> f64 {
    let length = path_length(path);
    let mut t: f64 = 0.0;
    for w in path.windows(2) {
        let d = distance(&w[0], &w[1]);
        if d <= 0.0 {
            continue;
        }
        for j in 0..DOF {
            let slope = (w[1][j] - w[0][j]).abs() / d;
            t = t
                .max(1.875 * length * slope / DQ_MAX[j])
                .max((5.774 * length * slope / DDQ_MAX[j]).sqrt());
        }
    }
    t
}

/// How far below the demo's catch point the palm waits for the ball, m (more than the
/// capture radius, so the ball leaves the hand's capture region on the way up).
pub const CATCH_DROP: f64 = 0.07;
/// Largest distance of an IK solution's cup point from its key point, m.
pub const IK_TOLERANCE: f64 = 0.005;
/// Slowest release speed planned, m/s.
pub const MIN_RELEASE_SPEED: f64 = 0.9;
/// Fastest release speed planned, m/s.
pub const MAX_RELEASE_SPEED: f64 = 1.7;
/// Duration of the upward stroke that ends at the release, s.
pub const STROKE_TIME: f64 = 0.30;
/// Deceleration of the palm beyond g at release, m/s^2 (so the ball separates).
pub const RELEASE_EXTRA_DECEL: f64 = 2.5;

/// A planned RRT* toss with what went into it.
#[derive(Clone, Debug)]
pub struct RrtPlan {
    /// The 128-frame robot trajectory (ball channels: the planned ball position).
    pub trajectory: Trajectory,
    /// The task read off the demonstration.
    pub task: DemoTask,
    /// Hold, dip, release, brake and catch configurations.
    pub key_configurations: [Config; 5],
    /// RRT* path hold -> dip.
    pub path_to_dip: Vec<Config>,
    /// RRT* path brake -> catch.
    pub path_to_catch: Vec<Config>,
    /// Upward cup-point speed at release the stroke achieves, m/s.
    pub release_speed: f64,
}

/// The Dynamic RRT* baseline.
#[derive(Clone, Debug, Default)]
pub struct RrtPlanner {
    /// Search settings.
    pub config: RrtConfig,
    /// Collision geometry.
    pub collision: CollisionModel,
}

impl RrtPlanner {
    /// Plans the toss of `ball` for the task of a human demonstration; `seed` drives the
    /// sampling.
    pub fn plan(&self, demo: &Trajectory, ball: Ball, seed: u64) -> Result<RrtPlan> {
        let panda = Panda::shipped()?;
        let task = demo_task(demo)?;
        let duration = (STEPS - 1) as f64 * DT;
        let hold = Vector3::from(HOLD_POINT);
        let to_robot = |p: &Vector3<f64>| hold + (p - task.hold_ball);
        let release_point = to_robot(&task.release_ball);
        let catch_point = to_robot(&task.catch_ball) - Vector3::new(0.0, 0.0, CATCH_DROP);
        // The read-off speed is noisy (a frame of error in the release is 0.2 m/s); keep it in
        // the band the Panda can toss at (about 1.1-1.6 m/s, see `TaskParams::sample`).
        let v = task
            .release_velocity
            .z
            .clamp(MIN_RELEASE_SPEED, MAX_RELEASE_SPEED);
        let dip_point = release_point - Vector3::new(0.0, 0.0, 0.55 * v * STROKE_TIME);
        let decel = GRAVITY + RELEASE_EXTRA_DECEL;
        let brake_length = v * v / (2.0 * decel);
        let brake_point = release_point + Vector3::new(0.0, 0.0, brake_length);

        let tool = cup_tool(panda, ball);
        let palm = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PALM_YAW);
        let solve = |what: &str, p: &Vector3<f64>, seed: &Config| -> Result<Config> {
            let target = Isometry3::from_parts(Translation3::from(*p), palm);
            let q = dls_track(panda, &target, &tool, seed, 400, 0.02, 1.0);
            let reached = (panda.forward_kinematics(&q) * tool).translation.vector;
            if (reached - p).norm() > IK_TOLERANCE {
                return Err(Error::Robot(format!(
                    "RRT*: {what} point [{:.3}, {:.3}, {:.3}] m not reached by IK (off by {:.3} m)",
                    p.x,
                    p.y,
                    p.z,
                    (reached - p).norm()
                )));
            }
            Ok(q)
        };
        let q_hold = solve("hold", &hold, &HOLD_SEED)?;
        let q_release = solve("release", &release_point, &q_hold)?;
        let q_dip = solve("dip", &dip_point, &q_release)?;
        let q_brake = solve("brake", &brake_point, &q_release)?;
        let q_catch = solve("catch", &catch_point, &q_release)?;

        let mut rng = Rng::new(seed);
        let path_to_dip = rrt_star(
            panda,
            &self.collision,
            &q_hold,
            &q_dip,
            &self.config,
            &mut rng,
        )?;
        let path_to_catch = rrt_star(
            panda,
            &self.collision,
            &q_brake,
            &q_catch,
            &self.config,
            &mut rng,
        )?;

        // Stroke along the joint line dip -> release, parameter s in [0, 1] at release.
        let stroke: Config = std::array::from_fn(|j| q_release[j] - q_dip[j]);
        let jac = panda.jacobian(&q_release, &tool);
        let cart_per_s =
            (jac.fixed_rows::<3>(0) * nalgebra::SVector::<f64, DOF>::from(stroke)).norm();
        if cart_per_s < 1e-6 {
            return Err(Error::Robot(
                "RRT*: degenerate stroke (dip equals release)".into(),
            ));
        }
        let joint_peak = stroke
            .iter()
            .zip(&DQ_MAX)
            .map(|(d, m)| d.abs() / m)
            .fold(0.0, f64::max);
        let sd_release = (v / cart_per_s).min(1.0 / joint_peak.max(1e-9));
        let sdd_release = -decel / cart_per_s;
        let release_speed = sd_release * cart_per_s;
        let t_r = task.release_time.clamp(STROKE_TIME + 0.1, duration - 0.5);
        let stroke_law =
            Quintic1::new(STROKE_TIME, (0.0, 0.0, 0.0), (1.0, sd_release, sdd_release));
        let brake_s = brake_length / cart_per_s;
        let brake_time = 2.0 * brake_s / sd_release;
        let brake_law = Quintic1::new(
            brake_time,
            (1.0, sd_release, sdd_release),
            (1.0 + brake_s, 0.0, 0.0),
        );
        let beyond: Config = std::array::from_fn(|j| q_release[j] + stroke[j] * brake_s);

        // Transfers: hold -> dip ending at the stroke start, brake -> catch ending just
        // before the catch (later if the limits need more time).
        let len1 = path_length(&path_to_dip);
        let stroke_start = t_r - STROKE_TIME;
        let t1 = (stroke_start - 0.1).max(min_transfer_time(&path_to_dip).min(stroke_start));
        let first_law = Quintic1::new(t1.max(1e-3), (0.0, 0.0, 0.0), (len1, 0.0, 0.0));
        let first_start = stroke_start - t1;
        let len2 = path_length(&path_to_catch);
        let second_start = t_r + brake_time;
        // The ball reaches the lowered catch point a little after the demo's catch.
        let vz_catch = task.release_velocity.z - GRAVITY * (task.catch_time - task.release_time);
        let extra =
            (vz_catch + (vz_catch * vz_catch + 2.0 * GRAVITY * CATCH_DROP).sqrt()) / GRAVITY;
        let t_c = (task.catch_time + extra).max(second_start + 0.05);
        let t2 = (t_c - 0.04 - second_start).max(min_transfer_time(&path_to_catch));
        let second_law = Quintic1::new(t2.max(1e-3), (0.0, 0.0, 0.0), (len2, 0.0, 0.0));

        // Synergy 1: through S_OPEN 0.02 s before release, through S_CLOSE 0.04 s before
        // the catch (0.06 s linear ramps).
        let ramp = 0.06;
        let open_start = t_r - 0.02 - (1.0 - S_OPEN) * ramp;
        let close_start = t_c - 0.04 - S_CLOSE * ramp;
        let s1_at = |t: f64| {
            1.0 - ((t - open_start) / ramp).clamp(0.0, 1.0)
                + ((t - close_start) / ramp).clamp(0.0, 1.0)
        };

        let mut values = Vec::with_capacity(STEPS * ROBOT_DIM);
        for i in 0..STEPS {
            let t = i as f64 * DT;
            let q = if t < first_start {
                q_hold
            } else if t < stroke_start {
                along(&path_to_dip, first_law.at(t - first_start))
            } else if t < t_r {
                lerp(&q_dip, &q_release, stroke_law.at(t - stroke_start))
            } else if t < second_start {
                lerp(&q_dip, &q_release, brake_law.at(t - t_r))
            } else {
                along(&path_to_catch, second_law.at(t - second_start))
            };
            // The brake ends on the joint line slightly off the IK brake configuration; the
            // catch transfer starts from the IK one, so blend the difference out over it.
            let q = if t >= second_start {
                let w = 1.0 - ((t - second_start) / t2.max(1e-3)).clamp(0.0, 1.0);
                std::array::from_fn(|j| q[j] + (beyond[j] - q_brake[j]) * w)
            } else {
                q
            };
            let ball_pos = if t >= task.release_time && t < task.catch_time {
                let tau = t - task.release_time;
                release_point + task.release_velocity * tau
                    - Vector3::new(0.0, 0.0, 0.5 * GRAVITY * tau * tau)
            } else {
                (panda.forward_kinematics(&q) * tool).translation.vector
            };
            values.extend(q.iter().map(|&x| x as f32));
            values.push(s1_at(t) as f32);
            values.push(0.0);
            values.extend([ball_pos.x as f32, ball_pos.y as f32, ball_pos.z as f32]);
        }
        Ok(RrtPlan {
            trajectory: Trajectory::new(Embodiment::Robot, DT, values)?,
            task,
            key_configurations: [q_hold, q_dip, q_release, q_brake, q_catch],
            path_to_dip,
            path_to_catch,
            release_speed,
        })
    }
}
