//! The ten arm and finger points the importer needs from a tracker, in one frame.

use glam::DVec3;

/// The joints of one arm that become the human channels, plus the other shoulder (for the
/// person's facing) and the DIP joints (for the PIP angles), all in one frame (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPoints {
    /// The throwing arm's shoulder.
    pub shoulder: DVec3,
    /// The other shoulder.
    pub other_shoulder: DVec3,
    pub elbow: DVec3,
    /// The wrist as the hand tracker sees it (the body tracker's where there is no hand
    /// tracker).
    pub wrist: DVec3,
    pub index_mcp: DVec3,
    pub index_pip: DVec3,
    pub index_dip: DVec3,
    pub middle_mcp: DVec3,
    pub middle_pip: DVec3,
    pub middle_dip: DVec3,
    /// The wrist as the body tracker sees it, where both trackers ran.
    pub body_wrist: Option<DVec3>,
    /// Points placed from the tracker's shape instead of their own depth (hidden ones).
    pub from_shape: usize,
}

/// Names of the [`ArmPoints`] fields, in [`ArmPoints::to_array`] order.
pub const ARM_POINT_NAMES: [&str; 10] = [
    "shoulder",
    "other shoulder",
    "elbow",
    "wrist",
    "index MCP",
    "index PIP",
    "index DIP",
    "middle MCP",
    "middle PIP",
    "middle DIP",
];

impl ArmPoints {
    /// The ten points in [`ARM_POINT_NAMES`] order.
    pub fn to_array(&self) -> [DVec3; 10] {
        [
            self.shoulder,
            self.other_shoulder,
            self.elbow,
            self.wrist,
            self.index_mcp,
            self.index_pip,
            self.index_dip,
            self.middle_mcp,
            self.middle_pip,
            self.middle_dip,
        ]
    }

    /// Points from the [`ARM_POINT_NAMES`] order.
    pub fn from_array(p: [DVec3; 10], body_wrist: Option<DVec3>, from_shape: usize) -> ArmPoints {
        ArmPoints {
            shoulder: p[0],
            other_shoulder: p[1],
            elbow: p[2],
            wrist: p[3],
            index_mcp: p[4],
            index_pip: p[5],
            index_dip: p[6],
            middle_mcp: p[7],
            middle_pip: p[8],
            middle_dip: p[9],
            body_wrist,
            from_shape,
        }
    }

    /// Every point mapped by `f` (a change of frame).
    pub fn map(&self, f: impl Fn(DVec3) -> DVec3) -> ArmPoints {
        ArmPoints::from_array(
            self.to_array().map(&f),
            self.body_wrist.map(&f),
            self.from_shape,
        )
    }

    /// How far the hand tracker's wrist is from the body tracker's, m (None without both).
    pub fn wrist_disagreement(&self) -> Option<f64> {
        self.body_wrist.map(|w| (w - self.wrist).length())
    }
}

impl super::resample::Lerp for ArmPoints {
    fn lerp_to(&self, other: &Self, s: f64) -> Self {
        let a = self.to_array();
        let b = other.to_array();
        let body_wrist = match (self.body_wrist, other.body_wrist) {
            (Some(x), Some(y)) => Some(x.lerp(y, s)),
            _ => None,
        };
        ArmPoints::from_array(
            std::array::from_fn(|i| a[i].lerp(b[i], s)),
            body_wrist,
            self.from_shape.max(other.from_shape),
        )
    }
}

/// The hand's frame at these points: origin at the wrist, x towards the MCPs' midpoint,
/// y from the index MCP towards the middle one (made orthogonal to x), z = x cross y.
/// None for a degenerate hand (MCPs on the wrist or on one line with it).
pub fn hand_frame(a: &ArmPoints) -> Option<(DVec3, glam::DMat3)> {
    let x = (0.5 * (a.index_mcp + a.middle_mcp) - a.wrist).try_normalize()?;
    let across = a.middle_mcp - a.index_mcp;
    let y = (across - across.dot(x) * x).try_normalize()?;
    Some((a.wrist, glam::DMat3::from_cols(x, y, x.cross(y))))
}
