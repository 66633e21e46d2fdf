//! The Panda arm with its hand as a kinematic and dynamic model read from the URDF.
//!
//! Forward kinematics, Jacobians, gravity torques and the joint-space mass matrix are
//! computed here in f64 from the URDF's joint origins and inertials, so they agree with
//! the rapier multibody built from the same file (see `world.rs`).

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Matrix3, SMatrix, Translation3, Unit, UnitQuaternion, Vector3};
use rapier3d_urdf::urdf_rs;
use std::path::Path;

pub use crate::task::panda_limits::DOF;

/// The shipped URDF (assets/panda/panda.urdf), compiled in so tests and examples find it.
pub const PANDA_URDF: &str = include_str!("../../assets/panda/panda.urdf");

/// Name of the hand's palm link in the URDF.
pub const PALM_LINK: &str = "softhand_palm";

/// A 6 x 7 geometric Jacobian: rows 0..3 linear velocity, rows 3..6 angular velocity.
pub type Jacobian = SMatrix<f64, 6, DOF>;

/// Position, velocity and torque limits of one joint, as read from the URDF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimit {
    /// Lowest angle, rad.
    pub lower: f64,
    /// Highest angle, rad.
    pub upper: f64,
    /// Largest speed, rad/s.
    pub velocity: f64,
    /// Largest torque, Nm.
    pub effort: f64,
}

/// Mass properties of one rigid part, in the frame of the link it belongs to.
#[derive(Clone, Copy, Debug)]
pub(super) struct Inertial {
    /// Index of the frame: 0..=7 panda_link0..7, 8 panda_link8, 9 the palm.
    pub(super) frame: usize,
    pub(super) mass: f64,
    /// Centre of mass in that frame.
    pub(super) com: Vector3<f64>,
    /// Inertia about the centre of mass, in that frame's axes.
    pub(super) inertia: Matrix3<f64>,
}

/// The arm + hand model: kinematic chain, limits and inertials from a URDF.
#[derive(Clone, Debug)]
pub struct Panda {
    urdf_text: String,
    /// The URDF, parsed (every episode's rapier world is built from it: parsing the text
    /// again per episode was 2 % of an evaluation).
    urdf: urdf_rs::Robot,
    /// Origin of joint i (panda_link{i} -> joint frame), i = 0..7.
    joint_origins: [Isometry3<f64>; DOF],
    /// Axis of joint i in its joint frame.
    joint_axes: [Unit<Vector3<f64>>; DOF],
    limits: [JointLimit; DOF],
    /// panda_link7 -> panda_link8 (the flange).
    flange: Isometry3<f64>,
    /// panda_link8 -> softhand_palm.
    hand_mount: Isometry3<f64>,
    pub(super) inertials: Vec<Inertial>,
}

pub(super) fn urdf_pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    // URDF rpy are fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
    let rot = UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]);
    Isometry3::from_parts(Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]), rot)
}

fn inertial_of(link: &urdf_rs::Link, frame: usize) -> Inertial {
    let i = &link.inertial.inertia;
    let inertia = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    let origin = urdf_pose(&link.inertial.origin);
    // Rotate the tensor into the link frame if the inertial origin is rotated.
    let r = origin.rotation.to_rotation_matrix();
    Inertial {
        frame,
        mass: link.inertial.mass.value,
        com: origin.translation.vector,
        inertia: r.matrix() * inertia * r.matrix().transpose(),
    }
}

impl Panda {
    /// The shipped Panda + SoftHand model (assets/panda/panda.urdf).
    pub fn load() -> Result<Panda> {
        Self::from_urdf_str(PANDA_URDF, "assets/panda/panda.urdf")
    }

    /// The shipped model, parsed once per process and shared (episodes and the expert
    /// use it so that each run does not re-read the URDF).
    pub fn shipped() -> Result<&'static Panda> {
        static SHIPPED: std::sync::OnceLock<Panda> = std::sync::OnceLock::new();
        if let Some(p) = SHIPPED.get() {
            return Ok(p);
        }
        let parsed = Self::load()?;
        Ok(SHIPPED.get_or_init(|| parsed))
    }

    /// A model read from a URDF file with links panda_link0..8, joints panda_joint1..7
    /// and a `softhand_palm` link fixed to panda_link8.
    pub fn load_urdf(path: impl AsRef<Path>) -> Result<Panda> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_urdf_str(&text, &path.display().to_string())
    }

    /// A model parsed from URDF text; `source` names it in error messages.
    pub fn from_urdf_str(text: &str, source: &str) -> Result<Panda> {
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| Error::Robot(format!("{source}: not a readable URDF: {e}")))?;
        let find_link = |name: &str| {
            robot
                .links
                .iter()
                .find(|l| l.name == name)
                .ok_or_else(|| Error::Robot(format!("{source}: missing link {name}")))
        };
        let find_joint_to = |child: &str| {
            robot
                .joints
                .iter()
                .find(|j| j.child.link == child)
                .ok_or_else(|| Error::Robot(format!("{source}: no joint has child link {child}")))
        };
        let mut joint_origins = [Isometry3::identity(); DOF];
        let mut joint_axes = [Vector3::z_axis(); DOF];
        let mut limits = [JointLimit {
            lower: 0.0,
            upper: 0.0,
            velocity: 0.0,
            effort: 0.0,
        }; DOF];
        let mut inertials = vec![inertial_of(find_link("panda_link0")?, 0)];
        for i in 0..DOF {
            let name = format!("panda_joint{}", i + 1);
            let j = robot
                .joints
                .iter()
                .find(|j| j.name == name)
                .ok_or_else(|| Error::Robot(format!("{source}: missing joint {name}")))?;
            let (parent, child) = (format!("panda_link{i}"), format!("panda_link{}", i + 1));
            if j.parent.link != parent || j.child.link != child {
                return Err(Error::Robot(format!(
                    "{source}: joint {name} connects {} -> {}, expected {parent} -> {child}",
                    j.parent.link, j.child.link
                )));
            }
            if !matches!(j.joint_type, urdf_rs::JointType::Revolute) {
                return Err(Error::Robot(format!(
                    "{source}: joint {name} is not revolute"
                )));
            }
            let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
            joint_axes[i] = Unit::try_new(axis, 1e-9)
                .ok_or_else(|| Error::Robot(format!("{source}: joint {name} has a zero axis")))?;
            joint_origins[i] = urdf_pose(&j.origin);
            let l = &j.limit;
            if !(l.lower < l.upper && l.velocity > 0.0 && l.effort > 0.0) {
                return Err(Error::Robot(format!(
                    "{source}: joint {name} has bad limits (lower {}, upper {}, velocity {}, effort {})",
                    l.lower, l.upper, l.velocity, l.effort
                )));
            }
            limits[i] = JointLimit {
                lower: l.lower,
                upper: l.upper,
                velocity: l.velocity,
                effort: l.effort,
            };
            inertials.push(inertial_of(find_link(&child)?, i + 1));
        }
        let flange_joint = find_joint_to("panda_link8")?;
        let hand_joint = find_joint_to(PALM_LINK)?;
        for (j, parent) in [(flange_joint, "panda_link7"), (hand_joint, "panda_link8")] {
            if j.parent.link != parent || !matches!(j.joint_type, urdf_rs::JointType::Fixed) {
                return Err(Error::Robot(format!(
                    "{source}: joint {} must be fixed with parent {parent}",
                    j.name
                )));
            }
        }
        inertials.push(inertial_of(find_link("panda_link8")?, 8));
        inertials.push(inertial_of(find_link(PALM_LINK)?, 9));
        let flange = urdf_pose(&flange_joint.origin);
        let hand_mount = urdf_pose(&hand_joint.origin);
        Ok(Panda {
            urdf_text: text.to_string(),
            urdf: robot,
            joint_origins,
            joint_axes,
            limits,
            flange,
            hand_mount,
            inertials,
        })
    }

    /// The URDF this model was read from, parsed (the rapier world is built from it).
    pub fn urdf(&self) -> &urdf_rs::Robot {
        &self.urdf
    }

    /// The URDF text this model was read from.
    pub fn urdf_text(&self) -> &str {
        &self.urdf_text
    }

    /// Joint limits from the URDF, joint 1 first.
    pub fn limits(&self) -> &[JointLimit; DOF] {
        &self.limits
    }

    /// panda_link8 -> softhand_palm, the fixed hand mount.
    pub fn hand_mount(&self) -> Isometry3<f64> {
        self.hand_mount
    }

    /// Total mass of the moving parts (links 1..8 and the hand), kg.
    pub fn moving_mass(&self) -> f64 {
        self.inertials
            .iter()
            .filter(|p| p.frame > 0)
            .map(|p| p.mass)
            .sum()
    }

    /// Poses in panda_link0 of panda_link0..panda_link8 and the palm (10 frames).
    pub fn frames(&self, q: &[f64; DOF]) -> [Isometry3<f64>; 10] {
        let mut out = [Isometry3::identity(); 10];
        let mut t = Isometry3::identity();
        for i in 0..DOF {
            let rot = UnitQuaternion::from_axis_angle(&self.joint_axes[i], q[i]);
            t = t * self.joint_origins[i] * rot;
            out[i + 1] = t;
        }
        out[8] = t * self.flange;
        out[9] = out[8] * self.hand_mount;
        out
    }

    /// Pose of panda_link8 (the flange) in the panda_link0 frame.
    pub fn forward_kinematics(&self, q: &[f64; DOF]) -> Isometry3<f64> {
        self.frames(q)[8]
    }

    /// Pose of the palm frame (softhand_palm) in the panda_link0 frame.
    pub fn palm_pose(&self, q: &[f64; DOF]) -> Isometry3<f64> {
        self.frames(q)[9]
    }

    /// Joint axes (world) and joint positions (world) for joints 1..7.
    pub(super) fn axes(
        &self,
        frames: &[Isometry3<f64>; 10],
    ) -> [(Vector3<f64>, Vector3<f64>); DOF] {
        let mut out = [(Vector3::zeros(), Vector3::zeros()); DOF];
        for (i, o) in out.iter_mut().enumerate() {
            // Joint i rotates frame i+1 about its axis; the axis passes through frame i+1's origin.
            let f = &frames[i + 1];
            *o = (
                f.rotation * self.joint_axes[i].into_inner(),
                f.translation.vector,
            );
        }
        out
    }

    /// Geometric Jacobian of a point rigidly attached to the chain after `joints_used`
    /// joints (points on link k use joints 1..=k), at world position `p`.
    pub(super) fn point_jacobian(
        axes: &[(Vector3<f64>, Vector3<f64>); DOF],
        joints_used: usize,
        p: &Vector3<f64>,
    ) -> Jacobian {
        let mut j = Jacobian::zeros();
        for (i, (z, o)) in axes.iter().enumerate().take(joints_used) {
            let lin = z.cross(&(p - o));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(z);
        }
        j
    }

    /// Geometric Jacobian (base frame) of the frame `tool` given relative to panda_link8.
    pub fn jacobian(&self, q: &[f64; DOF], tool: &Isometry3<f64>) -> Jacobian {
        let frames = self.frames(q);
        let p = (frames[8] * tool).translation.vector;
        Self::point_jacobian(&self.axes(&frames), DOF, &p)
    }

    /// Joint torques (Nm) that hold the arm, hand and an optional payload (mass in kg at a
    /// point given in the palm frame) against gravity (9.81 m/s^2 along -Z) at `q`.
    pub fn gravity_torques(
        &self,
        q: &[f64; DOF],
        payload: Option<(f64, Vector3<f64>)>,
    ) -> [f64; DOF] {
        let frames = self.frames(q);
        self.gravity_torques_at(&frames, &self.axes(&frames), payload)
    }

    fn gravity_torques_at(
        &self,
        frames: &[Isometry3<f64>; 10],
        axes: &[(Vector3<f64>, Vector3<f64>); DOF],
        payload: Option<(f64, Vector3<f64>)>,
    ) -> [f64; DOF] {
        let mut tau = [0.0; DOF];
        let mut add = |joints_used: usize, mass: f64, p: Vector3<f64>| {
            // Holding torque = J_v^T (m g up): the force the motors must balance.
            for (i, (z, o)) in axes.iter().enumerate().take(joints_used) {
                tau[i] += z.cross(&(p - o)).z * mass * GRAVITY;
            }
        };
        for part in self.inertials.iter().filter(|p| p.frame > 0) {
            add(
                part.frame.min(DOF),
                part.mass,
                (frames[part.frame] * nalgebra::Point3::from(part.com)).coords,
            );
        }
        if let Some((mass, point)) = payload {
            add(
                DOF,
                mass,
                (frames[9] * nalgebra::Point3::from(point)).coords,
            );
        }
        tau
    }

    /// Joint-space mass matrix M(q) (kg m^2) of the arm and hand.
    pub fn mass_matrix(&self, q: &[f64; DOF]) -> SMatrix<f64, DOF, DOF> {
        let frames = self.frames(q);
        self.mass_matrix_at(&frames, &self.axes(&frames))
    }

    fn mass_matrix_at(
        &self,
        frames: &[Isometry3<f64>; 10],
        axes: &[(Vector3<f64>, Vector3<f64>); DOF],
    ) -> SMatrix<f64, DOF, DOF> {
        let mut m = SMatrix::<f64, DOF, DOF>::zeros();
        for part in self.inertials.iter().filter(|p| p.frame > 0) {
            let f = &frames[part.frame];
            let c = f * nalgebra::Point3::from(part.com);
            let j = Self::point_jacobian(axes, part.frame.min(DOF), &c.coords);
            let jv = j.fixed_rows::<3>(0);
            let jw = j.fixed_rows::<3>(3);
            let r = f.rotation.to_rotation_matrix();
            let i_world = r.matrix() * part.inertia * r.matrix().transpose();
            m += part.mass * jv.transpose() * jv + jw.transpose() * i_world * jw;
        }
        m
    }

    /// Whether every angle of `q` lies within the joint limits.
    pub fn within_limits(&self, q: &[f64; DOF]) -> bool {
        q.iter()
            .zip(&self.limits)
            .all(|(v, l)| *v >= l.lower && *v <= l.upper)
    }

    /// Pose error (position; orientation as a rotation vector) from `current` to `target`.
    pub(crate) fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> [f64; 6] {
        let dp = target.translation.vector - current.translation.vector;
        let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
        [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
    }
}

pub use crate::task::panda_limits::GRAVITY;
