//! A URDF's links and joints as a tree: which link is the root, each joint's parent and
//! child, and the transform a joint makes at a given joint value.
//!
//! This is what a TF publisher needs: one transform per joint, parent link to child link,
//! `origin * motion(q)` where the motion is a rotation about the joint's axis (revolute,
//! continuous), a translation along it (prismatic) or nothing (fixed). The tree is checked
//! when it is read: every joint names known links, every link but one (the root) is the
//! child of exactly one joint, and every link is reachable from the root.

use super::panda::urdf_pose;
use crate::error::{Error, Result};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rapier3d_urdf::urdf_rs;

/// How a joint moves its child link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointMotion {
    /// No motion (URDF `fixed`).
    Fixed,
    /// Rotation by the joint value (rad) about the axis (URDF `revolute`, `continuous`).
    Revolute(Unit<Vector3<f64>>),
    /// Translation by the joint value (m) along the axis (URDF `prismatic`).
    Prismatic(Unit<Vector3<f64>>),
}

/// One joint of the tree.
#[derive(Clone, Debug)]
pub struct TreeJoint {
    /// The joint's name in the URDF.
    pub name: String,
    /// Parent link.
    pub parent: String,
    /// Child link.
    pub child: String,
    /// Parent link frame -> joint frame at joint value 0.
    pub origin: Isometry3<f64>,
    /// How the joint moves.
    pub motion: JointMotion,
}

impl TreeJoint {
    /// Parent link frame -> child link frame at joint value `q` (ignored for fixed joints).
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        match self.motion {
            JointMotion::Fixed => self.origin,
            JointMotion::Revolute(axis) => self.origin * UnitQuaternion::from_axis_angle(&axis, q),
            JointMotion::Prismatic(axis) => self.origin * Translation3::from(axis.into_inner() * q),
        }
    }

    /// Whether the joint moves (not fixed).
    pub fn is_moving(&self) -> bool {
        !matches!(self.motion, JointMotion::Fixed)
    }
}

/// The links and joints of a URDF, checked to form a tree.
#[derive(Clone, Debug)]
pub struct KinematicTree {
    root: String,
    links: Vec<String>,
    joints: Vec<TreeJoint>,
}

impl KinematicTree {
    /// Reads the tree from URDF text; `source` names it in errors.
    pub fn from_urdf_str(text: &str, source: &str) -> Result<Self> {
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| Error::Robot(format!("{source}: not a readable URDF: {e}")))?;
        let links: Vec<String> = robot.links.iter().map(|l| l.name.clone()).collect();
        let mut joints = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            let axis = || {
                let a = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                Unit::try_new(a, 1e-9).ok_or_else(|| {
                    Error::Robot(format!("{source}: joint {} has a zero axis", j.name))
                })
            };
            let motion = match j.joint_type {
                urdf_rs::JointType::Fixed => JointMotion::Fixed,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointMotion::Revolute(axis()?)
                }
                urdf_rs::JointType::Prismatic => JointMotion::Prismatic(axis()?),
                ref other => {
                    return Err(Error::Robot(format!(
                        "{source}: joint {} has type {other:?}; only fixed, revolute, continuous and prismatic joints are supported",
                        j.name
                    )))
                }
            };
            joints.push(TreeJoint {
                name: j.name.clone(),
                parent: j.parent.link.clone(),
                child: j.child.link.clone(),
                origin: urdf_pose(&j.origin),
                motion,
            });
        }
        Self::new(links, joints, source)
    }

    /// A tree from its parts, checked (see the module notes); `source` names it in errors.
    pub fn new(links: Vec<String>, joints: Vec<TreeJoint>, source: &str) -> Result<Self> {
        let index = |name: &str, what: &str, joint: &str| {
            links.iter().position(|l| l == name).ok_or_else(|| {
                Error::Robot(format!(
                    "{source}: joint {joint} names {what} link {name}, which is not a link"
                ))
            })
        };
        let mut parent_of: Vec<Option<usize>> = vec![None; links.len()];
        for (ji, j) in joints.iter().enumerate() {
            index(&j.parent, "parent", &j.name)?;
            let c = index(&j.child, "child", &j.name)?;
            if let Some(other) = parent_of[c] {
                return Err(Error::Robot(format!(
                    "{source}: link {} is the child of two joints ({} and {})",
                    j.child, joints[other].name, j.name
                )));
            }
            parent_of[c] = Some(ji);
        }
        let roots: Vec<&String> = links
            .iter()
            .zip(&parent_of)
            .filter(|(_, p)| p.is_none())
            .map(|(l, _)| l)
            .collect();
        let root = match roots.as_slice() {
            [one] => (*one).clone(),
            [] => return Err(Error::Robot(format!("{source}: no root link (a cycle)"))),
            many => {
                return Err(Error::Robot(format!(
                    "{source}: {} root links ({}); a robot has one",
                    many.len(),
                    many.iter()
                        .map(|s| s.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )))
            }
        };
        // Every link must reach the root through its parents (no cycle off the root).
        for (li, link) in links.iter().enumerate() {
            let mut at = li;
            let mut steps = 0;
            while let Some(ji) = parent_of[at] {
                at = links
                    .iter()
                    .position(|l| *l == joints[ji].parent)
                    .unwrap_or(at);
                steps += 1;
                if steps > links.len() {
                    return Err(Error::Robot(format!(
                        "{source}: link {link} is on a cycle of joints"
                    )));
                }
            }
        }
        Ok(Self {
            root,
            links,
            joints,
        })
    }

    /// The tree for the shipped Panda model.
    pub fn shipped() -> Result<Self> {
        Self::from_urdf_str(super::panda::PANDA_URDF, "assets/panda/panda.urdf")
    }

    /// The root link (the one no joint moves).
    pub fn root(&self) -> &str {
        &self.root
    }

    /// Every link, in the URDF's order.
    pub fn links(&self) -> &[String] {
        &self.links
    }

    /// Every joint, in the URDF's order.
    pub fn joints(&self) -> &[TreeJoint] {
        &self.joints
    }

    /// The joint whose child is `link` (None for the root or an unknown link).
    pub fn parent_joint(&self, link: &str) -> Option<&TreeJoint> {
        self.joints.iter().find(|j| j.child == link)
    }

    /// Pose of `link` in the root frame, with the moving joints' values given by `value`
    /// (by joint name; a moving joint it has no value for is an error).
    pub fn link_pose(
        &self,
        link: &str,
        value: &dyn Fn(&str) -> Option<f64>,
    ) -> Result<Isometry3<f64>> {
        if !self.links.iter().any(|l| l == link) {
            return Err(Error::Robot(format!("no link {link} in the tree")));
        }
        let mut pose = Isometry3::identity();
        let mut at = link;
        while let Some(j) = self.parent_joint(at) {
            let q = if j.is_moving() {
                value(&j.name).ok_or_else(|| {
                    Error::Robot(format!("no value for joint {} (moving {link})", j.name))
                })?
            } else {
                0.0
            };
            pose = j.transform(q) * pose;
            at = &j.parent;
        }
        Ok(pose)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Panda;

    #[test]
    fn the_shipped_tree_matches_the_panda_model() {
        let tree = KinematicTree::shipped().unwrap();
        assert_eq!(tree.root(), "panda_link0");
        assert_eq!(tree.links().len(), 10);
        let panda = Panda::load().unwrap();
        let q = [0.3, -0.7, 0.2, -2.1, 0.4, 1.3, -0.5];
        let frames = panda.frames(&q);
        let value = |name: &str| {
            name.strip_prefix("panda_joint")
                .and_then(|i| i.parse::<usize>().ok())
                .and_then(|i| q.get(i.wrapping_sub(1)).copied())
        };
        for (i, name) in (0..=8)
            .map(|i| format!("panda_link{i}"))
            .chain(["softhand_palm".to_string()])
            .enumerate()
        {
            let pose = tree.link_pose(&name, &value).unwrap();
            let d = pose.inverse() * frames[i];
            assert!(d.translation.vector.norm() < 1e-12, "{name}");
            assert!(d.rotation.angle() < 1e-12, "{name}");
        }
    }

    #[test]
    fn a_link_with_two_parents_or_two_roots_is_refused() {
        let j = |name: &str, parent: &str, child: &str| TreeJoint {
            name: name.into(),
            parent: parent.into(),
            child: child.into(),
            origin: Isometry3::identity(),
            motion: JointMotion::Fixed,
        };
        let links: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let err = KinematicTree::new(
            links.clone(),
            vec![j("j1", "a", "b"), j("j2", "c", "b")],
            "t.urdf",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("child of two joints"), "{err}");
        let err = KinematicTree::new(links.clone(), vec![j("j1", "a", "b")], "t.urdf")
            .unwrap_err()
            .to_string();
        assert!(err.contains("2 root links"), "{err}");
        let err = KinematicTree::new(links, vec![j("j1", "a", "zz")], "t.urdf")
            .unwrap_err()
            .to_string();
        assert!(err.contains("zz"), "{err}");
    }
}
