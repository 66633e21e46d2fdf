//! The two-synergy hand (modelled on the qb SoftHand 2 Research): release and catch by
//! contact.
//!
//! The SoftHand's 19 finger joints are driven by two synergies: s1 closes the hand
//! (0 open, 1 closed) and s2 shapes it (-1..1). Like the paper, only s1 matters for the
//! task here; s2 is carried in the data but has no mechanical effect. The fingers are not
//! simulated as bodies: the palm is a collider (soft: no bounce, friction 1), and a closed
//! grasp is a fixed joint between palm and ball.
//!
//! Release: when s1 falls below [`S_OPEN`] the grasp joint is removed; the ball then lies
//! on the palm and leaves it only by physics (the palm decelerating faster than g).
//!
//! Catch (a grasp forms only where a person would see the fingers close on the ball):
//! - when s1 rises through [`S_CLOSE`] the fingers start to close; they need
//!   [`CLOSING_TIME`] to close fully, and reach a ball lying on the palm after
//!   [`FINGER_REACH_TIME`];
//! - the grasp forms at the first tick in [`FINGER_REACH_TIME`, `CLOSING_TIME`] after the
//!   start of closing at which the ball touches the palm and its centre is within
//!   [`CATCH_RADIUS`] of the cup centre; a ball that passes near the cup without touching
//!   it, or lands after the fingers have closed, is not caught;
//! - once the closing time has passed without a ball, the hand is a fist: it must open
//!   (s1 < [`S_OPEN`]) before it can catch again;
//! - a grasp is released when s1 falls below [`S_OPEN`].
//!
//! The gap between the thresholds keeps small wiggles of s1 from grasping and releasing.

use crate::task::Ball;
use nalgebra::Vector3;

/// s1 above which the fingers close on the ball.
pub const S_CLOSE: f64 = 0.6;
/// s1 below which the hand opens and lets the ball go.
pub const S_OPEN: f64 = 0.4;
/// Time the fingers take to close fully after s1 crosses [`S_CLOSE`], s. The qb SoftHand
/// family closes in a few tenths of a second (qbrobotics does not publish a closing time
/// we could cite; 0.3 s is a round value in that range, and slower than the grasp of the
/// previous model, which closed on a ball anywhere within 5 cm at once).
pub const CLOSING_TIME: f64 = 0.3;
/// Time after the start of closing at which the fingertips reach a ball lying on the palm,
/// s (a third of the closing stroke: the ball fills the rest).
pub const FINGER_REACH_TIME: f64 = 0.1;
/// Largest distance of the ball centre from the cup centre at which closing fingers
/// enclose it, m.
pub const CATCH_RADIUS: f64 = 0.03;

/// Whether the ball is where the fingers can close on it: touching the palm, with its
/// centre `from_cup` m from the cup centre within [`CATCH_RADIUS`]. Nearness alone is not
/// enough: a ball passing the cup without touching the hand is not caught.
pub fn within_grasp(touching_palm: bool, from_cup: f64) -> bool {
    touching_palm && from_cup < CATCH_RADIUS
}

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

    /// Advances to time `t` (s) with closure `s1` and whether the ball can be enclosed now
    /// (it touches the palm with its centre within [`CATCH_RADIUS`] of the cup centre);
    /// returns what changed.
    pub fn update(&mut self, t: f64, s1: f64, ball_in_palm: bool) -> GraspEvent {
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
                    return self.update(t, s1, ball_in_palm);
                }
            }
            Fingers::Closing(since) => {
                let closing_for = t - since;
                if s1 < S_OPEN {
                    self.fingers = Fingers::Open;
                } else if closing_for > CLOSING_TIME {
                    self.fingers = Fingers::ClosedEmpty;
                } else if ball_in_palm && closing_for >= FINGER_REACH_TIME {
                    self.fingers = Fingers::Holding;
                    return GraspEvent::Grasp;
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
        // Rising back into the band (below S_CLOSE) does not start closing.
        assert_eq!(h.update(0.2, 0.55, true), GraspEvent::None);
        assert_eq!(
            h.update(0.2 + FINGER_REACH_TIME, 0.55, true),
            GraspEvent::None
        );
        assert!(!h.holding());
        // Crossing S_CLOSE starts closing; the fingers reach the ball after the reach time.
        assert_eq!(h.update(0.5, S_CLOSE, true), GraspEvent::None);
        assert_eq!(
            h.update(0.5 + 0.9 * FINGER_REACH_TIME, 0.8, true),
            GraspEvent::None
        );
        assert_eq!(
            h.update(0.5 + 1.01 * FINGER_REACH_TIME, 0.8, true),
            GraspEvent::Grasp
        );
        // Falling into the band keeps the grasp.
        assert_eq!(h.update(0.8, 0.45, false), GraspEvent::None);
        assert!(h.holding());
    }

    #[test]
    fn a_ball_not_in_the_palm_is_not_grasped_and_a_fist_needs_reopening() {
        let mut h = GraspLatch::new(false);
        assert_eq!(h.update(1.0, 0.9, false), GraspEvent::None);
        // The ball lands mid-closing: grasped.
        let mut g = h;
        assert_eq!(
            g.update(1.0 + 0.5 * CLOSING_TIME, 1.0, true),
            GraspEvent::Grasp
        );
        // Never in the palm while closing: the hand becomes a fist.
        assert_eq!(
            h.update(1.0 + 0.5 * CLOSING_TIME, 1.0, false),
            GraspEvent::None
        );
        assert_eq!(
            h.update(1.0 + 1.1 * CLOSING_TIME, 1.0, false),
            GraspEvent::None
        );
        // A ball landing on the fist is not caught.
        assert_eq!(
            h.update(1.0 + 1.2 * CLOSING_TIME, 1.0, true),
            GraspEvent::None
        );
        assert!(!h.holding());
        // Opening below S_OPEN and closing again re-arms it.
        assert_eq!(h.update(2.0, 0.3, true), GraspEvent::None);
        assert_eq!(h.update(2.1, 0.7, true), GraspEvent::None);
        assert_eq!(
            h.update(2.1 + 1.01 * FINGER_REACH_TIME, 0.7, true),
            GraspEvent::Grasp
        );
    }
}
