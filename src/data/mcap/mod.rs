//! MCAP I/O: datasets as MCAP files (ROS 2 JointState + PointStamped for the robot, JSON
//! for the human), and reading joint states from real rosbag2 recordings.
//!
//! Write a dataset with [`write_dataset`], read it back bit-exactly with [`read_dataset`].
//! Read a recording's joint states with [`read_joint_states`] and map them onto the robot
//! channels with [`robot_joint_track`] (or both at once with [`read_robot_joints`]).
//! Every error names the file and, where there is one, the topic.

pub mod cdr;
pub mod dataset_io;
pub mod human_json;
pub mod joint_states;
pub mod ros_msgs;
pub mod source;
pub mod viz_msgs;

pub use dataset_io::{
    read_dataset, read_dataset_bytes, read_dataset_of, write_dataset, BALL_TOPIC, DATASET_RECORD,
    EPISODE_RECORD, FORMAT_VERSION, HUMAN_TOPIC, JOINT_TOPIC,
};
pub use joint_states::{
    read_joint_states, read_robot_joints, robot_joint_names, robot_joint_track, RobotJointTrack,
};
pub use ros_msgs::{JointStateMsg, PointStampedMsg, RosTime};
