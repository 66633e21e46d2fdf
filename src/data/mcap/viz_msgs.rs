//! The ROS 2 messages of an episode replay beside JointState and PointStamped:
//! `tf2_msgs/msg/TFMessage`, `std_msgs/msg/String` and `visualization_msgs/msg/Marker`,
//! with their `ros2msg` schema texts (dependencies flattened as rosbag2 writes them) and
//! little-endian CDR encoders.
//!
//! Field lists are those of the ROS 2 Humble and Jazzy interfaces (the two have the same
//! Marker layout, texture and mesh-file fields included); the comment lines are ours.

use super::cdr::CdrWriter;
use super::ros_msgs::{with_dependencies, RosTime, HEADER_MSG, POINT_MSG, TIME_MSG};

/// Schema name of a TF message.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// Schema name of a string message.
pub const STRING: &str = "std_msgs/msg/String";
/// Schema name of a marker.
pub const MARKER: &str = "visualization_msgs/msg/Marker";

const TF_MESSAGE_MSG: &str = "# Transforms between coordinate frames.
geometry_msgs/TransformStamped[] transforms
";

const TRANSFORM_STAMPED_MSG: &str =
    "# The transform from frame header.frame_id to frame child_frame_id, at header.stamp.
std_msgs/Header header
string child_frame_id
Transform transform
";

const TRANSFORM_MSG: &str = "# A rigid transform: translation, then rotation.
Vector3 translation
Quaternion rotation
";

const VECTOR3_MSG: &str = "# A vector in free space.
float64 x
float64 y
float64 z
";

const QUATERNION_MSG: &str = "# A rotation as a unit quaternion.
float64 x 0
float64 y 0
float64 z 0
float64 w 1
";

const STRING_MSG: &str = "# A text.
string data
";

const MARKER_MSG: &str = "# A shape for a 3D view.
int32 ARROW=0
int32 CUBE=1
int32 SPHERE=2
int32 CYLINDER=3
int32 LINE_STRIP=4
int32 LINE_LIST=5
int32 CUBE_LIST=6
int32 SPHERE_LIST=7
int32 POINTS=8
int32 TEXT_VIEW_FACING=9
int32 MESH_RESOURCE=10
int32 TRIANGLE_LIST=11
int32 ARROW_STRIP=12

int32 ADD=0
int32 MODIFY=0
int32 DELETE=2
int32 DELETEALL=3

std_msgs/Header header
string ns
int32 id
int32 type
int32 action
geometry_msgs/Pose pose
geometry_msgs/Vector3 scale
std_msgs/ColorRGBA color
builtin_interfaces/Duration lifetime
bool frame_locked

geometry_msgs/Point[] points
std_msgs/ColorRGBA[] colors

string texture_resource
sensor_msgs/CompressedImage texture
UVCoordinate[] uv_coordinates

string text

string mesh_resource
MeshFile mesh_file
bool mesh_use_embedded_materials
";

const POSE_MSG: &str = "# Position and orientation.
Point position
Quaternion orientation
";

const COLOR_RGBA_MSG: &str = "# A colour, each component in [0, 1].
float32 r
float32 g
float32 b
float32 a
";

const DURATION_MSG: &str = "# A span of time.
int32 sec
uint32 nanosec
";

const COMPRESSED_IMAGE_MSG: &str = "# A compressed image.
std_msgs/Header header
string format
uint8[] data
";

const UV_COORDINATE_MSG: &str = "# A texture coordinate.
float32 u
float32 v
";

const MESH_FILE_MSG: &str = "# A mesh file sent in the message.
string filename
uint8[] data
";

/// The `ros2msg` schema text of `tf2_msgs/msg/TFMessage`, dependencies included.
pub fn tf_message_schema() -> String {
    with_dependencies(
        TF_MESSAGE_MSG,
        &[
            ("geometry_msgs/TransformStamped", TRANSFORM_STAMPED_MSG),
            ("std_msgs/Header", HEADER_MSG),
            ("builtin_interfaces/Time", TIME_MSG),
            ("geometry_msgs/Transform", TRANSFORM_MSG),
            ("geometry_msgs/Vector3", VECTOR3_MSG),
            ("geometry_msgs/Quaternion", QUATERNION_MSG),
        ],
    )
}

/// The `ros2msg` schema text of `std_msgs/msg/String`.
pub fn string_schema() -> String {
    STRING_MSG.to_string()
}

/// The `ros2msg` schema text of `visualization_msgs/msg/Marker`, dependencies included.
pub fn marker_schema() -> String {
    with_dependencies(
        MARKER_MSG,
        &[
            ("std_msgs/Header", HEADER_MSG),
            ("builtin_interfaces/Time", TIME_MSG),
            ("geometry_msgs/Pose", POSE_MSG),
            ("geometry_msgs/Point", POINT_MSG),
            ("geometry_msgs/Quaternion", QUATERNION_MSG),
            ("geometry_msgs/Vector3", VECTOR3_MSG),
            ("std_msgs/ColorRGBA", COLOR_RGBA_MSG),
            ("builtin_interfaces/Duration", DURATION_MSG),
            ("sensor_msgs/CompressedImage", COMPRESSED_IMAGE_MSG),
            ("visualization_msgs/UVCoordinate", UV_COORDINATE_MSG),
            ("visualization_msgs/MeshFile", MESH_FILE_MSG),
        ],
    )
}

/// One `geometry_msgs/msg/TransformStamped`: the pose of `child` in `parent` at `stamp`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformStampedMsg {
    /// `header.stamp`.
    pub stamp: RosTime,
    /// `header.frame_id`: the parent frame.
    pub parent: String,
    /// `child_frame_id`.
    pub child: String,
    /// Translation x, y, z, m.
    pub translation: [f64; 3],
    /// Rotation as a unit quaternion x, y, z, w.
    pub rotation: [f64; 4],
}

impl TransformStampedMsg {
    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.parent);
        w.string(&self.child);
        for v in self.translation.iter().chain(&self.rotation) {
            w.f64(*v);
        }
    }
}

/// A `tf2_msgs/msg/TFMessage` payload holding `transforms`.
pub fn encode_tf_message(transforms: &[TransformStampedMsg]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.u32(transforms.len() as u32);
    for t in transforms {
        t.write(&mut w);
    }
    w.finish()
}

/// A `std_msgs/msg/String` payload.
pub fn encode_string(data: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.string(data);
    w.finish()
}

/// Marker type SPHERE.
pub const MARKER_SPHERE: i32 = 2;
/// Marker action ADD (add or modify).
pub const MARKER_ADD: i32 = 0;

/// The fields of a `visualization_msgs/msg/Marker` that a shape uses; the point, colour,
/// texture and mesh fields are written empty.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerMsg {
    /// `header.stamp`.
    pub stamp: RosTime,
    /// `header.frame_id`.
    pub frame_id: String,
    /// Namespace.
    pub ns: String,
    /// Id within the namespace.
    pub id: i32,
    /// Shape (e.g. [`MARKER_SPHERE`]).
    pub kind: i32,
    /// Action (e.g. [`MARKER_ADD`]).
    pub action: i32,
    /// Position in the frame, m.
    pub position: [f64; 3],
    /// Orientation x, y, z, w.
    pub orientation: [f64; 4],
    /// Size along x, y, z, m (a sphere's diameters).
    pub scale: [f64; 3],
    /// Colour r, g, b, a in [0, 1].
    pub color: [f32; 4],
    /// Lifetime (0: until replaced).
    pub lifetime: RosTime,
    /// Re-transform into the frame at every time step.
    pub frame_locked: bool,
    /// Text (text markers only).
    pub text: String,
}

impl MarkerMsg {
    /// Encodes as a little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
        w.string(&self.ns);
        w.i32(self.id);
        w.i32(self.kind);
        w.i32(self.action);
        for v in self
            .position
            .iter()
            .chain(&self.orientation)
            .chain(&self.scale)
        {
            w.f64(*v);
        }
        for c in self.color {
            w.f32(c);
        }
        w.i32(self.lifetime.sec);
        w.u32(self.lifetime.nanosec);
        w.bool(self.frame_locked);
        w.u32(0); // points
        w.u32(0); // colors
        w.string(""); // texture_resource
                      // texture: header (stamp, frame_id), format, data
        w.i32(0);
        w.u32(0);
        w.string("");
        w.string("");
        w.u32(0);
        w.u32(0); // uv_coordinates
        w.string(&self.text);
        w.string(""); // mesh_resource
        w.string(""); // mesh_file.filename
        w.u32(0); // mesh_file.data
        w.bool(false); // mesh_use_embedded_materials
        w.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_name_every_dependency_once() {
        for (schema, deps) in [
            (tf_message_schema(), 6),
            (marker_schema(), 11),
            (string_schema(), 0),
        ] {
            assert_eq!(schema.matches("\nMSG: ").count(), deps, "{schema}");
        }
        assert!(marker_schema().contains("\nMSG: visualization_msgs/MeshFile\n"));
    }
}
