//! The two-synergy hand (modelled on the qb SoftHand 2 Research): capture region and grasp.
//!
//! The SoftHand's 19 finger joints are driven by two synergies: s1 closes the hand
//! (0 open, 1 closed) and s2 shapes it (-1..1). Like the paper, only s1 matters for the
//! task here; s2 is carried in the data but has no mechanical effect. The fingers are not
//! simulated: what they do is summarised by a capture region (a sphere above the palm) and
//! a grasp, a fixed joint between palm and ball.
//!
//! Grasp rule (hysteresis on s1, with the fingers' travel time):
//! - when s1 rises through [`S_CLOSE`] the fingers start wrapping; if during the next
//!   [`CLOSING_TIME`] seconds (while s1 stays >= [`S_OPEN`]) the ball centre is inside the
//!   capture region, the ball is grasped at that instant, where it is;
//! - once the closing window has passed without a ball, the hand is closed and empty: it must
//!   open (s1 < [`S_OPEN`]) before it can grasp again (a fist does not catch);
//! - a grasp is released when s1 falls below [`S_OPEN`].
//!
//! The gap between the thresholds keeps small wiggles of s1 from grasping and releasing.

use super::ball::Ball;
use nalgebra::Vector3;

/// s1 above which the fingers close on the ball.
pub const S_CLOSE: f64 = 0.6;
/// s1 below which the hand opens and lets the ball go.
pub const S_OPEN: f64 = 0.4;
/// Time the fingers take to wrap after s1 crosses [`S_CLOSE`], s (the SoftHand closes in
/// a few tenths of a second).
pub const CLOSING_TIME: f64 = 0.25;
/// Radius of the capture region around the cup point, m.
pub const CAPTURE_RADIUS: f64 = 0.05;

/// The cup point, in the palm frame: where a ball of this size rests on the palm.
pub fn capture_center(ball: Ball) -> Vector3<f64> {
    Vector3::new(0.0, 0.0, ball.radius())
}

/// What the hand did at one control tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspEvent {
    /// Nothing changed.
    None,
    /// The fingers closed on the ball.
    Grasp,
    /// The fingers let the ball go.
    Release,
}

/// State of the fingers.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fingers {
    /// Open (or opening); ready to close.
    Open,
    /// Closing since the given time; can still grasp until `CLOSING_TIME` has passed.
    Closing(f64),
    /// Closed without a ball; must open before grasping again.
    ClosedEmpty,
    /// Holding the ball.
    Holding,
}

/// The grasp state machine of the hand (see the module notes for the rule).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspLatch {
    fingers: Fingers,
}

impl GraspLatch {
    /// A hand that starts holding the ball (`true`) or open.
    pub fn new(holding: bool) -> Self {
        Self {
            fingers: if holding {
                Fingers::Holding
            } else {
                Fingers::Open
            },
        }
    }

    /// Whether the ball is held.
    pub fn holding(&self) -> bool {
        self.fingers == Fingers::Holding
    }

    /// Advances to time `t` (s) with closure `s1` and whether the ball centre is in the
    /// capture region; returns what changed.
    pub fn update(&mut self, t: f64, s1: f64, ball_in_region: bool) -> GraspEvent {
        match self.fingers {
            Fingers::Holding => {
                if s1 < S_OPEN {
                    self.fingers = Fingers::Open;
                    return GraspEvent::Release;
                }
            }
            Fingers::Open => {
                if s1 >= S_CLOSE {
                    self.fingers = Fingers::Closing(t);
                    return self.update(t, s1, ball_in_region);
                }
            }
            Fingers::Closing(since) => {
                if s1 < S_OPEN {
                    self.fingers = Fingers::Open;
                } else if ball_in_region {
                    self.fingers = Fingers::Holding;
                    return GraspEvent::Grasp;
                } else if t - since > CLOSING_TIME {
                    self.fingers = Fingers::ClosedEmpty;
                }
            }
            Fingers::ClosedEmpty => {
                if s1 < S_OPEN {
                    self.fingers = Fingers::Open;
                }
            }
        }
        GraspEvent::None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hysteresis_between_open_and_close_thresholds() {
        let mut h = GraspLatch::new(true);
        // Inside the band nothing happens; below S_OPEN the ball is released.
        assert_eq!(h.update(0.0, 0.5, true), GraspEvent::None);
        assert!(h.holding());
        assert_eq!(h.update(0.1, S_OPEN - 1e-6, true), GraspEvent::Release);
        // Rising back into the band (below S_CLOSE) does not grasp even with the ball there.
        assert_eq!(h.update(0.2, 0.55, true), GraspEvent::None);
        assert!(!h.holding());
        // Crossing S_CLOSE with the ball in the region grasps.
        assert_eq!(h.update(0.3, S_CLOSE, true), GraspEvent::Grasp);
        // Falling into the band keeps the grasp.
        assert_eq!(h.update(0.4, 0.45, false), GraspEvent::None);
        assert!(h.holding());
    }

    #[test]
    fn closing_window_then_closed_empty_until_reopened() {
        let mut h = GraspLatch::new(false);
        assert_eq!(h.update(1.0, 0.9, false), GraspEvent::None);
        // Ball arrives within the closing time: grasp.
        let mut g = h;
        assert_eq!(
            g.update(1.0 + 0.8 * CLOSING_TIME, 1.0, true),
            GraspEvent::Grasp
        );
        // Ball arrives too late: the hand is a fist by then.
        assert_eq!(
            h.update(1.0 + 1.2 * CLOSING_TIME, 1.0, false),
            GraspEvent::None
        );
        assert_eq!(
            h.update(1.0 + 1.3 * CLOSING_TIME, 1.0, true),
            GraspEvent::None
        );
        assert!(!h.holding());
        // Opening below S_OPEN and closing again re-arms it.
        assert_eq!(h.update(2.0, 0.3, true), GraspEvent::None);
        assert_eq!(h.update(2.1, 0.7, true), GraspEvent::Grasp);
    }
}
