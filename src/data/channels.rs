//! Channel layouts of the two embodiments: the one table of channel names.
//!
//! MCAP I/O, normalisation and plots all index channels through these tables.

/// Steps per trajectory (paper: T = 128).
pub const STEPS: usize = 128;

/// Seconds between frames, shared by the human and robot datasets: 128 frames span
/// 2.54 s (first to last), enough for hold, toss, flight (~0.3-0.5 s) and catch.
pub const DT: f64 = 0.02;

/// Robot frame: 7 Panda joint angles (rad), 2 hand synergies, ball position (m).
pub const ROBOT_CHANNELS: [&str; 12] = [
    "panda_joint1",
    "panda_joint2",
    "panda_joint3",
    "panda_joint4",
    "panda_joint5",
    "panda_joint6",
    "panda_joint7",
    "synergy_1",
    "synergy_2",
    "ball_x",
    "ball_y",
    "ball_z",
];

/// Human frame: xyz of 7 keypoints (m), their 7 angles (rad), ball position (m).
pub const HUMAN_CHANNELS: [&str; 31] = [
    "shoulder_x",
    "shoulder_y",
    "shoulder_z",
    "elbow_x",
    "elbow_y",
    "elbow_z",
    "wrist_x",
    "wrist_y",
    "wrist_z",
    "index_mcp_x",
    "index_mcp_y",
    "index_mcp_z",
    "middle_mcp_x",
    "middle_mcp_y",
    "middle_mcp_z",
    "index_pip_x",
    "index_pip_y",
    "index_pip_z",
    "middle_pip_x",
    "middle_pip_y",
    "middle_pip_z",
    "shoulder_angle",
    "elbow_angle",
    "wrist_angle",
    "index_mcp_angle",
    "middle_mcp_angle",
    "index_pip_angle",
    "middle_pip_angle",
    "ball_x",
    "ball_y",
    "ball_z",
];

/// Number of robot channels.
pub const ROBOT_DIM: usize = ROBOT_CHANNELS.len();
/// Number of human channels.
pub const HUMAN_DIM: usize = HUMAN_CHANNELS.len();

/// Index of the first arm joint in a robot frame.
pub const ROBOT_JOINTS: std::ops::Range<usize> = 0..7;
/// Index of the synergies in a robot frame.
pub const ROBOT_SYNERGIES: std::ops::Range<usize> = 7..9;
/// Index of the ball position in a robot frame.
pub const ROBOT_BALL: std::ops::Range<usize> = 9..12;

/// The 7 human keypoints, in channel order (each has xyz at `3 * i`).
pub const HUMAN_KEYPOINTS: [&str; 7] = [
    "shoulder",
    "elbow",
    "wrist",
    "index_mcp",
    "middle_mcp",
    "index_pip",
    "middle_pip",
];
/// Index range of the keypoint positions in a human frame.
pub const HUMAN_POSITIONS: std::ops::Range<usize> = 0..21;
/// Index range of the angles in a human frame.
pub const HUMAN_ANGLES: std::ops::Range<usize> = 21..28;
/// Index range of the ball position in a human frame.
pub const HUMAN_BALL: std::ops::Range<usize> = 28..31;

/// Which body a trajectory belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Embodiment {
    /// 31-channel human demonstration.
    Human,
    /// 12-channel Panda + hand trajectory.
    Robot,
}

impl Embodiment {
    /// The channel names of this embodiment.
    pub fn channels(self) -> &'static [&'static str] {
        match self {
            Embodiment::Human => &HUMAN_CHANNELS,
            Embodiment::Robot => &ROBOT_CHANNELS,
        }
    }

    /// Number of channels per frame.
    pub fn dim(self) -> usize {
        self.channels().len()
    }

    /// Index of a channel by name.
    pub fn channel_index(self, name: &str) -> Option<usize> {
        self.channels().iter().position(|c| *c == name)
    }

    /// Lower-case name, as used in files and messages.
    pub fn name(self) -> &'static str {
        match self {
            Embodiment::Human => "human",
            Embodiment::Robot => "robot",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_paper_sizes_and_unique_names() {
        assert_eq!(ROBOT_DIM, 12);
        assert_eq!(HUMAN_DIM, 31);
        for e in [Embodiment::Human, Embodiment::Robot] {
            let mut names: Vec<_> = e.channels().to_vec();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), e.dim(), "{e:?} has duplicate channel names");
        }
        assert_eq!(Embodiment::Robot.channel_index("ball_z"), Some(11));
        assert_eq!(HUMAN_CHANNELS[HUMAN_BALL.start], "ball_x");
        assert_eq!(HUMAN_CHANNELS[HUMAN_ANGLES.start], "shoulder_angle");
    }
}
