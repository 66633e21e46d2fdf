//! The robot description for viewers: the shipped URDF rewritten with primitive shapes
//! that rviz2 and Foxglove draw.
//!
//! The shipped URDF (`assets/panda/panda.urdf`) has collision shapes only, some of them
//! `<capsule>`s, which rapier reads but standard URDF parsers (urdfdom, used by rviz2's
//! RobotModel; Foxglove's URDF loader) do not know. This module writes a URDF with the same
//! links, joints, origins, axes, limits and inertials, whose every shape is a `<box>`,
//! `<cylinder>` or `<sphere>` (a capsule becomes a cylinder and two spheres), each given
//! both as `<visual>` (with a colour) and `<collision>`. It references no mesh file, so a
//! viewer needs nothing beside the text. (A mesh in an input URDF is kept as it is, and
//! the viewer must then resolve its file name itself.)

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Translation3};
use rapier3d_urdf::urdf_rs;
use std::fmt::Write;

/// Colour (r g b a) of the arm's links.
const ARM_RGBA: &str = "0.92 0.92 0.92 1";
/// Colour of the hand.
const HAND_RGBA: &str = "0.2 0.2 0.22 1";

/// A shape a viewer draws, at a pose in its link's frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Primitive {
    /// Full extents x, y, z, m.
    Box([f64; 3]),
    /// Radius and length along z, m.
    Cylinder(f64, f64),
    /// Radius, m.
    Sphere(f64),
    /// A mesh file (kept from the input) and its scale.
    Mesh(String, [f64; 3]),
}

/// The primitives (with their poses in the link frame) that draw one URDF geometry.
pub fn primitives(
    origin: &Isometry3<f64>,
    g: &urdf_rs::Geometry,
) -> Vec<(Isometry3<f64>, Primitive)> {
    match g {
        urdf_rs::Geometry::Box { size } => vec![(*origin, Primitive::Box(size.0))],
        urdf_rs::Geometry::Cylinder { radius, length } => {
            vec![(*origin, Primitive::Cylinder(*radius, *length))]
        }
        urdf_rs::Geometry::Sphere { radius } => vec![(*origin, Primitive::Sphere(*radius))],
        // rapier's URDF capsule: a cylinder of `length` along z between two hemispheres.
        urdf_rs::Geometry::Capsule { radius, length } => vec![
            (*origin, Primitive::Cylinder(*radius, *length)),
            (
                origin * Translation3::new(0.0, 0.0, length / 2.0),
                Primitive::Sphere(*radius),
            ),
            (
                origin * Translation3::new(0.0, 0.0, -length / 2.0),
                Primitive::Sphere(*radius),
            ),
        ],
        urdf_rs::Geometry::Mesh { filename, scale } => vec![(
            *origin,
            Primitive::Mesh(filename.clone(), scale.as_ref().map_or([1.0; 3], |s| s.0)),
        )],
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// `<origin xyz=".." rpy=".."/>` of a pose (fixed-axis roll, pitch, yaw).
fn origin_tag(p: &Isometry3<f64>) -> String {
    let t = p.translation.vector;
    let (r, pi, y) = p.rotation.euler_angles();
    format!(
        "<origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>",
        t.x, t.y, t.z, r, pi, y
    )
}

/// `<origin .../>` with the URDF's own numbers, so joints and inertials keep them exactly.
fn urdf_origin_tag(p: &urdf_rs::Pose) -> String {
    format!(
        "<origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>",
        p.xyz[0], p.xyz[1], p.xyz[2], p.rpy[0], p.rpy[1], p.rpy[2]
    )
}

fn geometry_tag(p: &Primitive) -> String {
    match p {
        Primitive::Box(s) => format!(
            "<geometry><box size=\"{} {} {}\"/></geometry>",
            s[0], s[1], s[2]
        ),
        Primitive::Cylinder(r, l) => {
            format!("<geometry><cylinder radius=\"{r}\" length=\"{l}\"/></geometry>")
        }
        Primitive::Sphere(r) => format!("<geometry><sphere radius=\"{r}\"/></geometry>"),
        Primitive::Mesh(f, s) => format!(
            "<geometry><mesh filename=\"{}\" scale=\"{} {} {}\"/></geometry>",
            xml_escape(f),
            s[0],
            s[1],
            s[2]
        ),
    }
}

/// The viewer URDF of the shipped Panda + SoftHand (see the module notes).
pub fn shipped_display_urdf() -> Result<String> {
    display_urdf(super::panda::PANDA_URDF, "assets/panda/panda.urdf")
}

/// The viewer URDF of URDF `text` (see the module notes); `source` names it in errors.
pub fn display_urdf(text: &str, source: &str) -> Result<String> {
    let robot = urdf_rs::read_from_string(text)
        .map_err(|e| Error::Robot(format!("{source}: not a readable URDF: {e}")))?;
    let mut out = String::new();
    // Writing to a String cannot fail; the results are ignored below for that reason.
    let _ = writeln!(out, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(
        out,
        "<!-- Written by xembody from {}: primitive shapes only (capsules as a cylinder and two spheres), no mesh files. -->",
        xml_escape(source)
    );
    let _ = writeln!(out, "<robot name=\"{}\">", xml_escape(&robot.name));
    let _ = writeln!(
        out,
        "  <material name=\"xembody_arm\"><color rgba=\"{ARM_RGBA}\"/></material>"
    );
    let _ = writeln!(
        out,
        "  <material name=\"xembody_hand\"><color rgba=\"{HAND_RGBA}\"/></material>"
    );
    for link in &robot.links {
        let _ = writeln!(out, "  <link name=\"{}\">", xml_escape(&link.name));
        let i = &link.inertial;
        let _ = writeln!(
            out,
            "    <inertial>{}<mass value=\"{}\"/><inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/></inertial>",
            urdf_origin_tag(&i.origin),
            i.mass.value,
            i.inertia.ixx,
            i.inertia.ixy,
            i.inertia.ixz,
            i.inertia.iyy,
            i.inertia.iyz,
            i.inertia.izz
        );
        let material = if link.name.contains("hand") {
            "xembody_hand"
        } else {
            "xembody_arm"
        };
        let shapes: Vec<(Isometry3<f64>, Primitive)> = link
            .visual
            .iter()
            .map(|v| (&v.origin, &v.geometry))
            .chain(link.collision.iter().map(|c| (&c.origin, &c.geometry)))
            .flat_map(|(o, g)| primitives(&super::panda::urdf_pose(o), g))
            .collect();
        for (pose, shape) in &shapes {
            let _ = writeln!(
                out,
                "    <visual>{}{}<material name=\"{material}\"/></visual>",
                origin_tag(pose),
                geometry_tag(shape)
            );
        }
        for (pose, shape) in &shapes {
            let _ = writeln!(
                out,
                "    <collision>{}{}</collision>",
                origin_tag(pose),
                geometry_tag(shape)
            );
        }
        let _ = writeln!(out, "  </link>");
    }
    for j in &robot.joints {
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => "revolute",
            urdf_rs::JointType::Continuous => "continuous",
            urdf_rs::JointType::Prismatic => "prismatic",
            urdf_rs::JointType::Fixed => "fixed",
            urdf_rs::JointType::Floating => "floating",
            urdf_rs::JointType::Planar => "planar",
            urdf_rs::JointType::Spherical => {
                return Err(Error::Robot(format!(
                    "{source}: joint {} is spherical, which URDF viewers do not know",
                    j.name
                )))
            }
        };
        let _ = writeln!(
            out,
            "  <joint name=\"{}\" type=\"{kind}\">",
            xml_escape(&j.name)
        );
        let _ = writeln!(out, "    {}", urdf_origin_tag(&j.origin));
        let _ = writeln!(out, "    <parent link=\"{}\"/>", xml_escape(&j.parent.link));
        let _ = writeln!(out, "    <child link=\"{}\"/>", xml_escape(&j.child.link));
        if kind != "fixed" {
            let a = j.axis.xyz.0;
            let _ = writeln!(out, "    <axis xyz=\"{} {} {}\"/>", a[0], a[1], a[2]);
            let l = &j.limit;
            let _ = writeln!(
                out,
                "    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>",
                l.lower, l.upper, l.effort, l.velocity
            );
        }
        let _ = writeln!(out, "  </joint>");
    }
    let _ = writeln!(out, "</robot>");
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::kinematic_tree::KinematicTree;

    #[test]
    fn the_display_urdf_has_only_primitives_and_the_same_kinematics() {
        let text = shipped_display_urdf().unwrap();
        assert!(!text.contains("<capsule"));
        assert!(!text.contains("<mesh"));
        let robot = urdf_rs::read_from_string(&text).unwrap();
        for link in &robot.links {
            assert!(!link.visual.is_empty(), "{} has no visual", link.name);
            for v in &link.visual {
                assert!(matches!(
                    v.geometry,
                    urdf_rs::Geometry::Box { .. }
                        | urdf_rs::Geometry::Cylinder { .. }
                        | urdf_rs::Geometry::Sphere { .. }
                ));
            }
        }
        // Same joint transforms as the shipped file, bit for bit.
        let a = KinematicTree::shipped().unwrap();
        let b = KinematicTree::from_urdf_str(&text, "display").unwrap();
        assert_eq!(a.links(), b.links());
        for (x, y) in a.joints().iter().zip(b.joints()) {
            assert_eq!(
                (&x.name, &x.parent, &x.child),
                (&y.name, &y.parent, &y.child)
            );
            assert_eq!(x.motion, y.motion);
            assert_eq!(x.origin, y.origin, "{}", x.name);
        }
        // The model the simulator builds reads it too.
        let panda = crate::sim::Panda::from_urdf_str(&text, "display").unwrap();
        assert_eq!(panda.limits(), crate::sim::Panda::load().unwrap().limits());
    }
}
