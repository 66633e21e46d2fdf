//! Segment lengths of a synthetic adult's right arm and two fingers.
//!
//! Lengths are fractions of stature, from Drillis & Contini, "Body segment parameters",
//! Report 1166-03, New York University School of Engineering and Science, 1966 (as
//! tabulated in Winter, "Biomechanics and Motor Control of Human Movement", 4th ed., 2009,
//! Fig. 4.1): shoulder (acromion) height 0.818 H, upper arm 0.186 H, forearm 0.146 H,
//! hand (wrist to fingertip) 0.108 H. Within the hand: wrist to index / middle MCP about
//! 0.43 / 0.45 of hand length and proximal phalanges (MCP to PIP) about 0.21 / 0.24 of
//! hand length, index to middle MCP spacing about 2 cm on a 19 cm hand (proportions as in
//! Buryanov & Kotiuk, "Proportions of hand segments", Int. J. Morphol. 28(3), 2010).
//! Individual proportions vary by a few percent around these means.

use crate::rng::Rng;

/// Adult stature range sampled, m (about the 1st percentile of women to the 99th of men).
pub const STATURE_RANGE: (f64, f64) = (1.50, 1.95);

/// Relative standard deviation of each proportion around its Drillis & Contini mean.
const PROPORTION_SPREAD: f64 = 0.03;

/// One synthetic person's arm and finger segment lengths, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Subject {
    /// Standing height.
    pub stature: f64,
    /// Shoulder (acromion) height above the floor when standing.
    pub shoulder_height: f64,
    /// Shoulder to elbow.
    pub upper_arm: f64,
    /// Elbow to wrist.
    pub forearm: f64,
    /// Wrist to index-finger MCP joint.
    pub wrist_to_index_mcp: f64,
    /// Wrist to middle-finger MCP joint.
    pub wrist_to_middle_mcp: f64,
    /// Index MCP to PIP (proximal phalanx).
    pub index_proximal: f64,
    /// Middle MCP to PIP (proximal phalanx).
    pub middle_proximal: f64,
    /// Distance between the index and middle MCP joints across the hand.
    pub mcp_spacing: f64,
    /// Half the thickness of the palm: from the hand's bone axis to the palm surface.
    pub palm_half_thickness: f64,
}

impl Subject {
    /// Draws a person: stature uniform in [`STATURE_RANGE`], proportions around the means.
    pub fn sample(rng: &mut Rng) -> Self {
        let stature = rng.range(STATURE_RANGE.0, STATURE_RANGE.1);
        let mut prop = |mean: f64| mean * (1.0 + PROPORTION_SPREAD * rng.normal().clamp(-2.5, 2.5));
        let hand = prop(0.108) * stature;
        let shoulder_height = prop(0.818) * stature;
        let upper_arm = prop(0.186) * stature;
        let forearm = prop(0.146) * stature;
        let wrist_to_index_mcp = prop(0.43) * hand;
        let wrist_to_middle_mcp = prop(0.45) * hand;
        let index_proximal = prop(0.21) * hand;
        let middle_proximal = prop(0.24) * hand;
        let mcp_spacing = prop(0.105) * hand;
        let palm_half_thickness = prop(0.08) * hand;
        Self {
            stature,
            shoulder_height,
            upper_arm,
            forearm,
            wrist_to_index_mcp,
            wrist_to_middle_mcp,
            index_proximal,
            middle_proximal,
            mcp_spacing,
            palm_half_thickness,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_segments_are_in_adult_ranges() {
        let mut rng = Rng::new(1);
        for _ in 0..1000 {
            let s = Subject::sample(&mut rng);
            assert!((1.5..1.95).contains(&s.stature));
            // Upper arm 0.186 H: about 0.26 to 0.39 m over the range and spread.
            assert!((0.25..0.40).contains(&s.upper_arm), "{s:?}");
            assert!((0.19..0.31).contains(&s.forearm), "{s:?}");
            assert!((0.06..0.11).contains(&s.wrist_to_middle_mcp), "{s:?}");
            assert!((0.03..0.06).contains(&s.middle_proximal), "{s:?}");
            assert!(s.upper_arm > s.forearm);
        }
    }
}
