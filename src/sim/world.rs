//! The rapier world: the Panda + hand as a fixed-base multibody on a table, a ball, and the
//! PD joint motors.

use super::fold_fixed::fold_fixed_links;
use super::hand::capture_center;
use super::panda::{Panda, DOF, GRAVITY, PALM_LINK};
use crate::error::{Error, Result};
use crate::task::Ball;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};
use std::path::Path;

/// Joint stiffness of the PD motors, Nm/rad (franka_ros joint impedance example gains).
pub const KP: [f64; DOF] = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0];
/// Joint damping of the PD motors, Nms/rad (franka_ros joint impedance example gains).
pub const KD: [f64; DOF] = [50.0, 50.0, 50.0, 20.0, 20.0, 20.0, 10.0];

/// Largest gap between the ball and a surface that counts as touching it, m (the
/// contact solver's slop is well below this).
pub const TOUCH_DISTANCE: f64 = 1e-3;

/// Constraint-solver iterations (rapier substeps) per 1 ms control tick in an episode.
///
/// One, where rapier's default is 4: the Panda's controller evaluates its torque law once
/// per millisecond, and `examples/solver_convergence.rs` measured 1 against 8 iterations
/// on 400 expert tosses, perturbed until a third fail, open loop and with the adaptive
/// catch: 399 of 400 outcomes the same (4 iterations: 400), release times equal, catch
/// times within 1 ms, catch positions within 5.5 mm (4 iterations: 3.3 mm), 2.5x faster
/// than 4 (docs/solver-convergence.md).
pub const SOLVER_ITERATIONS: usize = 1;

/// Distance from a joint's position limit, rad, beyond which rapier's limit constraint of
/// that joint is switched off for a step (plus the distance the motor's target velocity
/// covers in the step).
///
/// rapier builds a limit constraint for every limited axis on every step, and each costs
/// a solve with the multibody's mass matrix; but a joint inside its limits gets impulse
/// bounds [0, 0] from it (no impulse at all), and the motor clamps its target velocity to
/// the limits only within one step's travel of them. Away from the limits the constraint
/// therefore changes nothing, and the step is the same without it.
const LIMIT_GUARD: f64 = 0.02;

/// The links on fixed joints that the simulator folds into link 7 (see `fold_fixed`).
const FOLDED_LINKS: [&str; 2] = ["panda_link8", PALM_LINK];

/// Height of the floor below the table top (the robot base stands on the table at z = 0), m.
pub const FLOOR_DEPTH: f64 = 0.75;

/// nalgebra pose (f64) of a rapier pose (f32).
pub fn to_isometry(p: &Pose) -> Isometry3<f64> {
    let t = p.translation;
    let r = p.rotation;
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::new_normalize(Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}

/// rapier pose (f32) of a nalgebra pose (f64).
pub fn to_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.into_inner().coords; // (x, y, z, w)
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.x as f32, q.y as f32, q.z as f32, q.w as f32).normalize(),
    )
}

/// Angle of a revolute multibody joint, rad: its angular X coordinate (index 3 of 6).
fn revolute_angle(joint: &MultibodyJoint) -> f64 {
    joint.coords()[3] as f64
}

/// Everything simulated in one episode.
pub struct SimWorld {
    /// The rapier state (public so tests can look inside).
    pub world: PhysicsWorld,
    /// Multibody handle of each arm joint (panda_joint1..7).
    joints: [MultibodyJointHandle; DOF],
    /// Multibody link id of each arm joint's child link.
    link_ids: [usize; DOF],
    /// Each arm joint's position limits as rapier holds them (from the URDF), rad.
    joint_limits: [[Real; 2]; DOF],
    /// [`LIMIT_GUARD`] (a test sets it to infinity: the limits always on, rapier's way).
    limit_guard: f64,
    /// Rigid body of panda_link0..8 and the palm, in that order, and the link's pose in
    /// that body (the flange and the palm are folded into link 7's body).
    links: Vec<(RigidBodyHandle, Isometry3<f64>)>,
    /// Colliders of the robot other than the palm.
    arm_colliders: Vec<ColliderHandle>,
    /// The body the palm rides on (link 7's) and the palm frame's pose in it.
    palm_body: RigidBodyHandle,
    palm_offset: Isometry3<f64>,
    palm_collider: ColliderHandle,
    ball_body: RigidBodyHandle,
    ball_collider: ColliderHandle,
    table_collider: ColliderHandle,
    floor_collider: ColliderHandle,
    ball: Ball,
    grasp: Option<ImpulseJointHandle>,
}

/// What the ball touches in a step, apart from the palm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BallContacts {
    /// Touching the palm.
    pub palm: bool,
    /// Touching the table top or the floor.
    pub table_or_floor: bool,
    /// Touching another robot link.
    pub arm: bool,
}

impl SimWorld {
    /// A world with the arm at `q0` (at rest), the ball of type `ball` resting at the hand's
    /// cup point, and the control time step `dt` (s).
    pub fn new(panda: &Panda, ball: Ball, q0: &[f64; DOF], dt: f64) -> Result<SimWorld> {
        Self::with_solver_iterations(panda, ball, q0, dt, SOLVER_ITERATIONS)
    }

    /// [`SimWorld::new`] with `iterations` constraint-solver iterations (substeps) per step.
    pub fn with_solver_iterations(
        panda: &Panda,
        ball: Ball,
        q0: &[f64; DOF],
        dt: f64,
        iterations: usize,
    ) -> Result<SimWorld> {
        if iterations == 0 {
            return Err(Error::invalid(
                "solver iterations",
                "at least one constraint-solver iteration per step is needed",
            ));
        }
        if !panda.within_limits(q0) {
            return Err(Error::invalid(
                "initial configuration",
                format!("{q0:?} is outside the joint limits"),
            ));
        }
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -GRAVITY as f32);
        world.integration_parameters.dt = dt as f32;
        world.integration_parameters.num_solver_iterations = iterations;

        let options = UrdfLoaderOptions {
            make_roots_fixed: true,
            ..Default::default()
        };
        // The flange and the hand ride rigidly on link 7: one rapier link instead of
        // three (the same rigid assembly; 10.7 % fewer instructions per episode).
        let folded = fold_fixed_links(panda.urdf(), &FOLDED_LINKS)?;
        let urdf = &folded.robot;
        let robot = UrdfRobot::from_robot(urdf, options, Path::new("."));
        let link_names: Vec<String> = robot
            .links
            .iter()
            .map(|l| urdf.links[l.urdf_link_index].name.clone())
            .collect();
        let joint_names: Vec<String> = robot
            .joints
            .iter()
            .map(|j| urdf.joints[j.urdf_joint_index].name.clone())
            .collect();
        let handles = robot.insert_using_multibody_joints(
            &mut world.bodies,
            &mut world.colliders,
            &mut world.multibody_joints,
            // Adjacent capsules overlap by design; the arm's self-collision is not simulated.
            UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
        );
        let mut joints = Vec::with_capacity(DOF);
        for i in 0..DOF {
            let name = format!("panda_joint{}", i + 1);
            let k = joint_names
                .iter()
                .position(|n| *n == name)
                .ok_or_else(|| Error::Robot(format!("rapier model lacks joint {name}")))?;
            let h = handles.joints[k].joint.ok_or_else(|| {
                Error::Robot(format!(
                    "joint {name} was not inserted as a multibody joint"
                ))
            })?;
            joints.push(h);
        }
        let joints: [MultibodyJointHandle; DOF] = joints
            .try_into()
            .map_err(|_| Error::Robot("joint count".into()))?;
        let mut link_ids = [0usize; DOF];
        for (id, h) in link_ids.iter_mut().zip(&joints) {
            *id = world
                .multibody_joints
                .get(*h)
                .map(|(_, l)| l)
                .ok_or_else(|| Error::Robot("multibody joint handle without a multibody".into()))?;
        }
        // Each named frame: the body it rides on and its pose in that body.
        let body_of = |name: &str| -> Result<(usize, Isometry3<f64>)> {
            let (carrier, pose) = folded
                .frame_of(name)
                .ok_or_else(|| Error::Robot(format!("the URDF lacks link {name}")))?;
            let k = link_names
                .iter()
                .position(|n| n == carrier)
                .ok_or_else(|| Error::Robot(format!("rapier model lacks link {carrier}")))?;
            Ok((k, pose))
        };
        let mut links = Vec::new();
        let mut want: Vec<String> = (0..=8).map(|i| format!("panda_link{i}")).collect();
        want.push(PALM_LINK.to_string());
        for name in &want {
            let (k, pose) = body_of(name)?;
            links.push((handles.links[k].body, pose));
        }
        let (palm_carrier, palm_offset) = body_of(PALM_LINK)?;
        let palm_body = handles.links[palm_carrier].body;
        let palm_collider = folded
            .collision_from(&link_names[palm_carrier], PALM_LINK)
            .and_then(|c| handles.links[palm_carrier].colliders.get(c))
            .map(|c| c.handle)
            .ok_or_else(|| Error::Robot(format!("{PALM_LINK} has no collision shape")))?;
        let arm_colliders: Vec<ColliderHandle> = handles
            .links
            .iter()
            .flat_map(|l| l.colliders.iter().map(|c| c.handle))
            .filter(|h| *h != palm_collider)
            .collect();
        // The arm's self-collision is not simulated (DISABLE_SELF_CONTACTS above); with the
        // robot's colliders in one collision group that excludes itself, the broad phase
        // does not even pair them (rapier would pair the overlapping capsules at every step
        // and filter the pair in its narrow phase).
        let robot_group = InteractionGroups::new(
            Group::GROUP_1,
            Group::ALL.difference(Group::GROUP_1),
            InteractionTestMode::And,
        );
        for h in arm_colliders.iter().chain([&palm_collider]) {
            if let Some(c) = world.colliders.get_mut(*h) {
                c.set_collision_groups(robot_group);
            }
        }
        // The palm is soft: restitution 0 and the Min rule, so a ball does not bounce off it.
        if let Some(c) = world.colliders.get_mut(palm_collider) {
            c.set_restitution(0.0);
            c.set_restitution_combine_rule(CoefficientCombineRule::Min);
            c.set_friction(1.0);
        }

        // Table top (z <= 0, around the base) and floor.
        let (_, table_collider) = world.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(0.35, 0.0, -0.02)),
            ColliderBuilder::cuboid(0.75, 0.8, 0.02)
                .restitution(0.6)
                .friction(0.5),
        );
        let (_, floor_collider) = world.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(
                0.0,
                0.0,
                -FLOOR_DEPTH as f32 - 0.05,
            )),
            ColliderBuilder::cuboid(5.0, 5.0, 0.05)
                .restitution(0.5)
                .friction(0.6),
        );

        let (ball_body, ball_collider) = world.insert(
            RigidBodyBuilder::dynamic()
                .linear_damping(ball.air_damping() as f32)
                .angular_damping(0.05)
                .ccd_enabled(true),
            ColliderBuilder::ball(ball.radius() as f32)
                .mass(ball.mass() as f32)
                .restitution(ball.restitution() as f32)
                .friction(ball.friction() as f32),
        );

        // A commanded arm must never sleep: rapier puts a body to sleep after 0.5 s below a
        // small speed, and a sleeping multibody ignores its motor targets, so a toss that
        // starts after a long rest (or with a slow dip) was left standing still.
        for body in handles.links.iter().map(|l| l.body).chain([ball_body]) {
            if let Some(b) = world.bodies.get_mut(body) {
                *b.activation_mut() = RigidBodyActivation::cannot_sleep();
            }
        }

        let mut joint_limits = [[0.0; 2]; DOF];
        for (i, (limits, h)) in joint_limits.iter_mut().zip(&joints).enumerate() {
            let l = world
                .multibody_joints
                .get(*h)
                .and_then(|(mb, id)| mb.link(id))
                .and_then(|link| link.joint.data.limits(JointAxis::AngX))
                .ok_or_else(|| Error::Robot(format!("panda_joint{} has no limits", i + 1)))?;
            *limits = [l.min, l.max];
        }

        let mut sim = SimWorld {
            world,
            joints,
            link_ids,
            joint_limits,
            limit_guard: LIMIT_GUARD,
            links,
            arm_colliders,
            palm_body,
            palm_offset,
            palm_collider,
            ball_body,
            ball_collider,
            table_collider,
            floor_collider,
            ball,
            grasp: None,
        };
        sim.set_configuration(q0)?;
        for i in 0..DOF {
            sim.with_joint(i, |joint| {
                let data = &mut joint.data;
                data.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
                data.set_motor_max_force(JointAxis::AngX, panda.limits()[i].effort as f32);
            })?;
        }
        Ok(sim)
    }

    fn with_joint(&mut self, i: usize, f: impl FnOnce(&mut MultibodyJoint)) -> Result<()> {
        let link_id = self.link_ids[i];
        let link = self
            .multibody_mut()?
            .link_mut(link_id)
            .ok_or_else(|| Error::Sim(format!("panda_joint{} has no multibody link", i + 1)))?;
        f(&mut link.joint);
        Ok(())
    }

    fn multibody(&self) -> Result<&Multibody> {
        self.world
            .multibody_joints
            .get(self.joints[0])
            .map(|(mb, _)| mb)
            .ok_or_else(|| Error::Sim("the arm multibody vanished".into()))
    }

    fn multibody_mut(&mut self) -> Result<&mut Multibody> {
        self.world
            .multibody_joints
            .get_mut(self.joints[0])
            .map(|(mb, _)| mb)
            .ok_or_else(|| Error::Sim("the arm multibody vanished".into()))
    }

    /// Places the arm at `q` at rest and the (ungrasped) ball at the cup point.
    pub fn set_configuration(&mut self, q: &[f64; DOF]) -> Result<()> {
        let (current, _) = self.joint_state()?;
        let link_ids = self.link_ids;
        let mb = self.multibody_mut()?;
        let mut disp = vec![0.0; mb.ndofs()];
        for i in 0..DOF {
            let assembly = mb
                .link(link_ids[i])
                .map(|l| l.assembly_id())
                .ok_or_else(|| Error::Sim(format!("panda_joint{} has no multibody link", i + 1)))?;
            disp[assembly] = (q[i] - current[i]) as Real;
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        // Borrow the sets separately: the multibody lives in `multibody_joints`.
        let bodies = &mut self.world.bodies;
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints[0])
            .ok_or_else(|| Error::Sim("the arm multibody vanished".into()))?;
        mb.forward_kinematics(bodies, false);
        mb.update_rigid_bodies(bodies, true);
        let palm = self.palm_pose();
        let c = palm * nalgebra::Point3::from(capture_center(self.ball));
        let ball = &mut self.world.bodies[self.ball_body];
        ball.set_translation(Vector::new(c.x as f32, c.y as f32, c.z as f32), true);
        ball.set_linvel(Vector::ZERO, true);
        ball.set_angvel(Vector::ZERO, true);
        Ok(())
    }

    /// Joint angles (rad) and velocities (rad/s) of panda_joint1..7.
    pub fn joint_state(&self) -> Result<([f64; DOF], [f64; DOF])> {
        let mb = self.multibody()?;
        let mut q = [0.0; DOF];
        let mut qd = [0.0; DOF];
        for i in 0..DOF {
            let link = mb
                .link(self.link_ids[i])
                .ok_or_else(|| Error::Sim(format!("panda_joint{} has no multibody link", i + 1)))?;
            q[i] = revolute_angle(&link.joint);
            qd[i] = mb.joint_velocity(link)[0] as f64;
        }
        Ok((q, qd))
    }

    /// Sets each motor to a PD position target with a torque feedforward `tau_ff` (Nm):
    /// motor torque = kp (q_ref - q) + kd (qd_ref - qd) + tau_ff, clamped to the torque limit.
    ///
    /// rapier's ForceBased motor computes kp (target - q) + kd (vel - qd); the feedforward
    /// is folded into the target as q_ref + tau_ff / kp so that the clamp applies to the sum.
    /// Each joint's limit constraint is on for the step only near its limits (see
    /// [`LIMIT_GUARD`]).
    pub fn command(
        &mut self,
        q_ref: &[f64; DOF],
        qd_ref: &[f64; DOF],
        tau_ff: &[f64; DOF],
    ) -> Result<()> {
        let dt = self.world.integration_parameters.dt as f64;
        for i in 0..DOF {
            let target = q_ref[i] + tau_ff[i] / KP[i];
            let [lower, upper] = self.joint_limits[i];
            let guard = self.limit_guard + qd_ref[i].abs() * dt;
            self.with_joint(i, |joint| {
                let q = revolute_angle(joint);
                let data = &mut joint.data;
                if q - (lower as f64) < guard || (upper as f64) - q < guard {
                    data.set_limits(JointAxis::AngX, [lower, upper]);
                } else {
                    data.limit_axes.remove(JointAxesMask::ANG_X);
                }
                data.set_motor(
                    JointAxis::AngX,
                    target as Real,
                    qd_ref[i] as Real,
                    KP[i] as Real,
                    KD[i] as Real,
                );
            })?;
        }
        Ok(())
    }

    /// Advances the world by one time step.
    pub fn step(&mut self) {
        self.world.step();
    }

    /// Pose of the palm frame in the world (= panda_link0) frame.
    pub fn palm_pose(&self) -> Isometry3<f64> {
        to_isometry(self.world.bodies[self.palm_body].position()) * self.palm_offset
    }

    /// Pose of link `k` (0..=8 panda_link0..8, 9 the palm) in the world frame.
    pub fn link_pose(&self, k: usize) -> Option<Isometry3<f64>> {
        self.links
            .get(k)
            .map(|(h, pose)| to_isometry(self.world.bodies[*h].position()) * pose)
    }

    /// Ball centre position, m.
    pub fn ball_position(&self) -> Vector3<f64> {
        let t = self.world.bodies[self.ball_body].translation();
        Vector3::new(t.x as f64, t.y as f64, t.z as f64)
    }

    /// Ball velocity, m/s.
    pub fn ball_velocity(&self) -> Vector3<f64> {
        let v = self.world.bodies[self.ball_body].linvel();
        Vector3::new(v.x as f64, v.y as f64, v.z as f64)
    }

    /// Puts the (released) ball at `position` with `velocity` (m, m/s): a throw from
    /// outside the arm, for tests of the grasp rule. Fails while the ball is grasped.
    pub fn set_ball_state(
        &mut self,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
    ) -> Result<()> {
        if self.grasp.is_some() {
            return Err(Error::invalid(
                "set_ball_state",
                "the ball is grasped; release it first",
            ));
        }
        if !(position
            .iter()
            .chain(velocity.iter())
            .all(|v| v.is_finite()))
        {
            return Err(Error::invalid(
                "set_ball_state",
                format!("position {position:?} and velocity {velocity:?} must be finite"),
            ));
        }
        let body = &mut self.world.bodies[self.ball_body];
        body.set_translation(
            Vector::new(position.x as f32, position.y as f32, position.z as f32),
            true,
        );
        body.set_linvel(
            Vector::new(velocity.x as f32, velocity.y as f32, velocity.z as f32),
            true,
        );
        body.set_angvel(Vector::ZERO, true);
        Ok(())
    }

    /// Whether the ball is attached to the palm.
    pub fn grasped(&self) -> bool {
        self.grasp.is_some()
    }

    /// Attaches the ball to the palm where it is now (the fingers close around it).
    pub fn grasp(&mut self) {
        if self.grasp.is_some() {
            return;
        }
        // The ball's pose in the palm's body (link 7's), where the joint holds it.
        let palm = *self.world.bodies[self.palm_body].position();
        let ball = *self.world.bodies[self.ball_body].position();
        let rel = palm.inv_mul(&ball);
        let joint = FixedJointBuilder::new()
            .local_frame1(rel)
            .local_frame2(Pose::IDENTITY)
            .contacts_enabled(false);
        self.grasp = Some(
            self.world
                .insert_impulse_joint(self.palm_body, self.ball_body, joint),
        );
    }

    /// Lets go of the ball.
    pub fn release(&mut self) {
        if let Some(h) = self.grasp.take() {
            self.world.remove_impulse_joint(h);
        }
    }

    /// Exact distance between the ball and collider `other` now, m (None if it is gone or
    /// the shape pair is unsupported).
    fn gap_to(&self, other: ColliderHandle) -> Option<f64> {
        let ball = self.world.colliders.get(self.ball_collider)?;
        let other = self.world.colliders.get(other)?;
        rapier3d::parry::query::distance(
            ball.position(),
            ball.shape(),
            other.position(),
            other.shape(),
        )
        .ok()
        .map(|d| d.distance as f64)
    }

    /// What the ball touches now.
    pub fn ball_contacts(&self) -> BallContacts {
        let mut out = BallContacts::default();
        for pair in self
            .world
            .narrow_phase
            .contact_pairs_with(self.ball_collider)
        {
            let other = if pair.collider1 == self.ball_collider {
                pair.collider2
            } else {
                pair.collider1
            };
            // rapier's solver contacts include speculative ones several cm apart at toss
            // speeds (and its manifolds may be recycled from an earlier step); a person at
            // the bench counts only an actual touch, so measure the gap itself.
            let touching = self.gap_to(other).is_some_and(|g| g <= TOUCH_DISTANCE);
            if !touching {
                continue;
            }
            if other == self.palm_collider {
                out.palm = true;
            } else if other == self.table_collider || other == self.floor_collider {
                out.table_or_floor = true;
            } else if self.arm_colliders.contains(&other) {
                out.arm = true;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Joint angles and velocities, bit for bit.
    fn state_bits(sim: &SimWorld) -> Vec<u64> {
        let (q, qd) = sim.joint_state().expect("the arm has its joints");
        q.iter().chain(&qd).map(|v| v.to_bits()).collect()
    }

    #[test]
    fn the_robot_is_never_paired_with_itself_but_still_with_the_ball() {
        let panda = Panda::shipped().expect("the shipped model loads");
        let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        let mut sim = SimWorld::new(panda, Ball::Tennis, &q0, 1e-3).expect("world");
        sim.grasp();
        for _ in 0..5 {
            sim.step();
        }
        let robot: Vec<ColliderHandle> = sim
            .arm_colliders
            .iter()
            .copied()
            .chain([sim.palm_collider])
            .collect();
        let mut ball_pairs = 0;
        for pair in sim.world.narrow_phase.contact_pairs() {
            let (a, b) = (pair.collider1, pair.collider2);
            assert!(
                !(robot.contains(&a) && robot.contains(&b)),
                "robot colliders {a:?} and {b:?} were paired"
            );
            ball_pairs += usize::from(a == sim.ball_collider || b == sim.ball_collider);
        }
        // The ball sits in the palm, beside link 7's other shapes.
        assert!(ball_pairs >= 1, "the ball was paired with nothing");
        assert!(
            sim.ball_contacts().palm,
            "the ball in the palm does not touch it"
        );
    }

    #[test]
    fn limits_switched_off_away_from_them_leave_every_step_unchanged() {
        let panda = Panda::shipped().expect("the shipped model loads");
        // Joint 4 starts 0.1 rad inside its upper limit, is pushed through it for 0.3 s
        // (the limit constraint stops it), then pulled back well inside.
        let upper = panda.limits()[3].upper;
        let q0 = [0.0, -0.3, 0.0, upper - 0.1, 0.0, 1.6, 0.8];
        let dt = 1e-3;
        let mut gated = SimWorld::new(panda, Ball::Tennis, &q0, dt).expect("world");
        let mut always = SimWorld::new(panda, Ball::Tennis, &q0, dt).expect("world");
        always.limit_guard = f64::INFINITY;
        let (mut highest, mut switched_on, mut switched_off) = (f64::NEG_INFINITY, 0, 0);
        for k in 0..700 {
            // A target velocity into the limit too: the motor clamps it near the limit.
            let (mut q_ref, mut qd_ref) = (q0, [0.0; DOF]);
            (q_ref[3], qd_ref[3]) = if k < 300 {
                (upper + 0.03, 1.0)
            } else {
                (upper - 0.3, -1.0)
            };
            let g = panda.gravity_torques(&q_ref, None);
            for sim in [&mut gated, &mut always] {
                sim.command(&q_ref, &qd_ref, &g).expect("command");
                sim.step();
            }
            assert_eq!(state_bits(&gated), state_bits(&always), "step {k}");
            let on = gated
                .multibody()
                .ok()
                .and_then(|mb| mb.link(gated.link_ids[3]))
                .is_some_and(|l| l.joint.data.limits(JointAxis::AngX).is_some());
            if on {
                switched_on += 1;
            } else {
                switched_off += 1;
            }
            highest = highest.max(gated.joint_state().expect("state").0[3]);
        }
        // The run reached the limit and was held there; the gate was both on and off.
        assert!(
            highest > upper - 2e-3 && highest < upper + 5e-3,
            "{highest} vs {upper}"
        );
        assert!(
            switched_on > 100 && switched_off > 100,
            "{switched_on} / {switched_off}"
        );
    }
}
