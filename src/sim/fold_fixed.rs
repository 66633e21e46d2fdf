//! Folding the links that hang on fixed joints into their parent, for the simulator.
//!
//! A link on a fixed joint moves rigidly with its parent, so the two are one rigid body:
//! the same motion, the same contacts. rapier's multibody still treats each URDF link as
//! a link of its own and pays for it every step (a mass-matrix contribution, a forward-
//! kinematics transform, a Jacobian and a solver body per link). Folded, the Panda's
//! flange and the hand become part of `panda_link7`: 8 multibody links instead of 10.
//!
//! What folding keeps: the total mass, the centre of mass and the inertia tensor of the
//! assembly (parallel-axis theorem), and every collision shape at its place, now
//! expressed in the parent's frame. Each folded link's pose in the link it now rides on
//! is returned, so its frame (the palm's, the flange's) can still be asked for.

use super::panda::urdf_pose;
use crate::error::{Error, Result};
use nalgebra::{Isometry3, Matrix3, Vector3};
use rapier3d_urdf::urdf_rs;

/// A robot whose fixed-joint leaves were folded into their parents.
#[derive(Clone, Debug)]
pub struct Folded {
    /// The robot without the folded links and their joints.
    pub robot: urdf_rs::Robot,
    /// Each folded link: its name, the link it now rides on, and its pose in that link.
    pub folded: Vec<FoldedLink>,
    /// For each link of `robot`, the original link of each of its collision shapes.
    pub collision_owners: Vec<Vec<String>>,
}

/// Where a folded link went.
#[derive(Clone, Debug)]
pub struct FoldedLink {
    pub name: String,
    pub into: String,
    pub pose: Isometry3<f64>,
}

impl Folded {
    /// The link `name` rides on and its pose there (the identity for a link of `robot`);
    /// None when the robot never had that link.
    pub fn frame_of(&self, name: &str) -> Option<(&str, Isometry3<f64>)> {
        if let Some(f) = self.folded.iter().find(|f| f.name == name) {
            return Some((f.into.as_str(), f.pose));
        }
        self.robot
            .links
            .iter()
            .find(|l| l.name == name)
            .map(|l| (l.name.as_str(), Isometry3::identity()))
    }

    /// Index of the collision shape of `robot` link `link` that came from link `owner`
    /// (its first one), if any.
    pub fn collision_from(&self, link: &str, owner: &str) -> Option<usize> {
        let k = self.robot.links.iter().position(|l| l.name == link)?;
        self.collision_owners[k].iter().position(|o| o == owner)
    }
}

/// Folds the links named in `links` into their parents, each of which must hang on a
/// fixed joint; a link with children of its own is folded after them (so a chain of
/// fixed links ends in the first moving one).
pub fn fold_fixed_links(robot: &urdf_rs::Robot, links: &[&str]) -> Result<Folded> {
    let mut robot = robot.clone();
    let mut collision_owners: Vec<Vec<String>> = robot
        .links
        .iter()
        .map(|l| vec![l.name.clone(); l.collision.len()])
        .collect();
    let mut folded: Vec<FoldedLink> = Vec::new();
    let mut todo: Vec<&str> = links.to_vec();
    while !todo.is_empty() {
        // A leaf among those left: no joint has it as its parent.
        let pick = todo
            .iter()
            .position(|name| !robot.joints.iter().any(|j| j.parent.link == *name))
            .ok_or_else(|| {
                Error::Robot(format!(
                    "cannot fold {todo:?}: each still has a child link that is not folded"
                ))
            })?;
        let name = todo.remove(pick);
        let j = robot
            .joints
            .iter()
            .position(|j| j.child.link == name)
            .ok_or_else(|| Error::Robot(format!("cannot fold {name}: no joint holds it")))?;
        let joint = robot.joints.remove(j);
        if !matches!(joint.joint_type, urdf_rs::JointType::Fixed) {
            return Err(Error::Robot(format!(
                "cannot fold {name}: its joint {} is {:?}, not fixed",
                joint.name, joint.joint_type
            )));
        }
        let child_at = robot
            .links
            .iter()
            .position(|l| l.name == name)
            .ok_or_else(|| Error::Robot(format!("cannot fold {name}: no such link")))?;
        let child = robot.links.remove(child_at);
        let child_owners = collision_owners.remove(child_at);
        let parent_at = robot
            .links
            .iter()
            .position(|l| l.name == joint.parent.link)
            .ok_or_else(|| {
                Error::Robot(format!(
                    "cannot fold {name}: its parent {} is not a link",
                    joint.parent.link
                ))
            })?;
        let in_parent = urdf_pose(&joint.origin);
        let parent = &mut robot.links[parent_at];
        parent.inertial = combined(&parent.inertial, &child.inertial, &in_parent);
        for c in child.collision {
            let origin = to_urdf_pose(&(in_parent * urdf_pose(&c.origin)));
            parent.collision.push(urdf_rs::Collision { origin, ..c });
        }
        collision_owners[parent_at].extend(child_owners);
        // Links folded into the child earlier now ride on the parent.
        for f in folded.iter_mut().filter(|f| f.into == name) {
            f.into = parent.name.clone();
            f.pose = in_parent * f.pose;
        }
        folded.push(FoldedLink {
            name: name.to_string(),
            into: parent.name.clone(),
            pose: in_parent,
        });
    }
    Ok(Folded {
        robot,
        folded,
        collision_owners,
    })
}

/// The URDF pose (xyz, fixed-axis rpy) of `p`.
fn to_urdf_pose(p: &Isometry3<f64>) -> urdf_rs::Pose {
    let (roll, pitch, yaw) = p.rotation.euler_angles();
    let t = p.translation.vector;
    urdf_rs::Pose {
        xyz: urdf_rs::Vec3([t.x, t.y, t.z]),
        rpy: urdf_rs::Vec3([roll, pitch, yaw]),
    }
}

/// Centre of mass (parent frame) and inertia tensor about it (parent axes) of `i`, whose
/// link sits at `pose` in the parent.
fn in_parent_frame(i: &urdf_rs::Inertial, pose: &Isometry3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let origin = pose * urdf_pose(&i.origin);
    let t = &i.inertia;
    let local = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    let r = origin.rotation.to_rotation_matrix();
    (origin.translation.vector, r * local * r.transpose())
}

/// The inertial of `parent` and `child` (at `child_pose` in the parent) as one body, in
/// the parent's frame: masses add, the centre of mass is their weighted mean, and each
/// tensor moves to the common centre by the parallel-axis theorem.
fn combined(
    parent: &urdf_rs::Inertial,
    child: &urdf_rs::Inertial,
    child_pose: &Isometry3<f64>,
) -> urdf_rs::Inertial {
    let parts = [
        (
            parent.mass.value,
            in_parent_frame(parent, &Isometry3::identity()),
        ),
        (child.mass.value, in_parent_frame(child, child_pose)),
    ];
    let mass: f64 = parts.iter().map(|p| p.0).sum();
    let centre = if mass > 0.0 {
        parts.iter().map(|(m, (c, _))| c * *m).sum::<Vector3<f64>>() / mass
    } else {
        Vector3::zeros()
    };
    let mut inertia = Matrix3::zeros();
    for (m, (c, tensor)) in &parts {
        let d = c - centre;
        inertia += tensor + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
    }
    urdf_rs::Inertial {
        origin: urdf_rs::Pose {
            xyz: urdf_rs::Vec3([centre.x, centre.y, centre.z]),
            rpy: urdf_rs::Vec3([0.0, 0.0, 0.0]),
        },
        mass: urdf_rs::Mass { value: mass },
        inertia: urdf_rs::Inertia {
            ixx: inertia[(0, 0)],
            ixy: inertia[(0, 1)],
            ixz: inertia[(0, 2)],
            iyy: inertia[(1, 1)],
            iyz: inertia[(1, 2)],
            izz: inertia[(2, 2)],
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::kinematic_tree::KinematicTree;
    use crate::sim::panda::{Panda, PALM_LINK};

    fn shipped() -> urdf_rs::Robot {
        urdf_rs::read_from_string(Panda::shipped().unwrap().urdf_text()).unwrap()
    }

    /// The joint values `q` of panda_joint1..7, as `KinematicTree::link_pose` asks for them.
    fn joint_values(q: &[f64]) -> impl Fn(&str) -> Option<f64> + '_ {
        move |name: &str| {
            let i: usize = name.strip_prefix("panda_joint")?.parse().ok()?;
            q.get(i.checked_sub(1)?).copied()
        }
    }

    /// Mass, centre of mass and inertia about the world origin of every link of `robot`
    /// at joint angles `q`, summed (the assembly's inertia, which folding must keep).
    fn assembly(robot: &urdf_rs::Robot, q: &[f64]) -> (f64, Vector3<f64>, Matrix3<f64>) {
        let text = urdf_rs::write_to_string(robot).unwrap();
        let tree = KinematicTree::from_urdf_str(&text, "test").unwrap();
        let values = joint_values(q);
        let (mut mass, mut first, mut second) = (0.0, Vector3::zeros(), Matrix3::zeros());
        for link in &robot.links {
            let pose = tree.link_pose(&link.name, &values).unwrap();
            let (c, tensor) = in_parent_frame(&link.inertial, &pose);
            let m = link.inertial.mass.value;
            mass += m;
            first += c * m;
            // About the world origin: the tensor plus m (|c|^2 E - c c^T).
            second += tensor + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * m;
        }
        (mass, first / mass, second)
    }

    #[test]
    fn folding_the_hand_keeps_the_assembly_inertia_and_every_frame() {
        let robot = shipped();
        let folded = fold_fixed_links(&robot, &[PALM_LINK, "panda_link8"]).unwrap();
        assert_eq!(folded.robot.links.len(), robot.links.len() - 2);
        assert_eq!(folded.robot.joints.len(), robot.joints.len() - 2);
        // The flange and the palm ride on link 7, whatever order they were named in.
        for name in ["panda_link8", PALM_LINK] {
            assert_eq!(folded.frame_of(name).unwrap().0, "panda_link7");
        }
        assert_eq!(folded.collision_from("panda_link7", PALM_LINK), Some(2));
        assert_eq!(folded.collision_from("panda_link7", "panda_link7"), Some(0));
        for q in [
            [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8],
            [1.1, 0.4, -0.7, -1.2, 0.9, 2.5, -1.9],
        ] {
            let (m0, c0, i0) = assembly(&robot, &q);
            let (m1, c1, i1) = assembly(&folded.robot, &q);
            assert!((m0 - m1).abs() < 1e-12, "mass {m0} vs {m1}");
            assert!((c0 - c1).norm() < 1e-12, "centre {c0} vs {c1}");
            assert!((i0 - i1).norm() < 1e-12, "inertia {i0} vs {i1}");
            // Each folded frame is where the original tree puts it.
            let tree = |r: &urdf_rs::Robot| {
                KinematicTree::from_urdf_str(&urdf_rs::write_to_string(r).unwrap(), "t").unwrap()
            };
            let values = joint_values(&q);
            for name in ["panda_link8", PALM_LINK] {
                let want = tree(&robot).link_pose(name, &values).unwrap();
                let (on, pose) = folded.frame_of(name).unwrap();
                let got = tree(&folded.robot).link_pose(on, &values).unwrap() * pose;
                assert!((want.to_homogeneous() - got.to_homogeneous()).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn folded_collision_shapes_keep_their_world_pose() {
        let robot = shipped();
        let folded = fold_fixed_links(&robot, &["panda_link8", PALM_LINK]).unwrap();
        let link7 = folded
            .robot
            .links
            .iter()
            .find(|l| l.name == "panda_link7")
            .unwrap();
        let palm = robot.links.iter().find(|l| l.name == PALM_LINK).unwrap();
        let (_, palm_in_7) = folded.frame_of(PALM_LINK).unwrap();
        let want = palm_in_7 * urdf_pose(&palm.collision[0].origin);
        let got = urdf_pose(&link7.collision[2].origin);
        assert!((want.to_homogeneous() - got.to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn a_moving_joint_or_a_missing_link_is_refused() {
        let robot = shipped();
        let err = fold_fixed_links(&robot, &["panda_link7"]).unwrap_err();
        assert!(err.to_string().contains("child link"), "{err}");
        let err = fold_fixed_links(&robot, &["panda_link8"]).unwrap_err();
        assert!(err.to_string().contains("child link"), "{err}");
        let err = fold_fixed_links(&robot, &[PALM_LINK, "panda_link8", "panda_link7"]).unwrap_err();
        assert!(err.to_string().contains("not fixed"), "{err}");
        let err = fold_fixed_links(&robot, &["no_such_link"]).unwrap_err();
        assert!(err.to_string().contains("no joint"), "{err}");
    }
}
