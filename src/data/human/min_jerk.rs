//! Minimum-jerk movement segments (Flash & Hogan, "The coordination of arm movements: an
//! experimentally confirmed mathematical model", J. Neurosci. 5(7), 1985).
//!
//! Among all paths between two states (position, velocity, acceleration) in a given time,
//! the one minimising integrated squared jerk is a quintic polynomial in time; for
//! rest-to-rest reaches it is the classic `10 s^3 - 15 s^4 + 6 s^5` profile. Non-zero end
//! velocities let the same form describe a throw (release at speed) and a catch (moving
//! with the ball).

use glam::DVec3;

/// Position, velocity and acceleration of a point at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State3 {
    /// Position, m.
    pub pos: DVec3,
    /// Velocity, m/s.
    pub vel: DVec3,
    /// Acceleration, m/s^2.
    pub acc: DVec3,
}

impl State3 {
    /// At rest at `pos`.
    pub fn rest(pos: DVec3) -> Self {
        Self {
            pos,
            vel: DVec3::ZERO,
            acc: DVec3::ZERO,
        }
    }
}

/// The minimum-jerk path between two states over `[t0, t1]`.
#[derive(Clone, Copy, Debug)]
pub struct MinJerk3 {
    t0: f64,
    duration: f64,
    /// Coefficients of the quintic in normalised time s in [0, 1], lowest order first.
    c: [DVec3; 6],
}

impl MinJerk3 {
    /// The quintic from `start` at `t0` to `end` at `t1` (`t1 > t0`).
    pub fn new(t0: f64, t1: f64, start: State3, end: State3) -> Self {
        let d = t1 - t0;
        // In normalised time s = (t - t0) / d, derivatives scale by d and d^2.
        let c0 = start.pos;
        let c1 = start.vel * d;
        let c2 = start.acc * (d * d / 2.0);
        let h = end.pos - c0 - c1 - c2;
        let vh = end.vel * d - c1 - 2.0 * c2;
        let ah = end.acc * (d * d) - 2.0 * c2;
        // Solves c3 + c4 + c5 = h, 3c3 + 4c4 + 5c5 = vh, 6c3 + 12c4 + 20c5 = ah.
        let c3 = 10.0 * h - 4.0 * vh + 0.5 * ah;
        let c4 = -15.0 * h + 7.0 * vh - ah;
        let c5 = 6.0 * h - 3.0 * vh + 0.5 * ah;
        Self {
            t0,
            duration: d,
            c: [c0, c1, c2, c3, c4, c5],
        }
    }

    /// Position, velocity and acceleration at time `t` (clamped to the segment).
    pub fn at(&self, t: f64) -> State3 {
        let s = ((t - self.t0) / self.duration).clamp(0.0, 1.0);
        let c = &self.c;
        let pos = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))));
        let dpos = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])));
        let ddpos = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]));
        State3 {
            pos,
            vel: dpos / self.duration,
            acc: ddpos / (self.duration * self.duration),
        }
    }
}

/// Rest-to-rest minimum-jerk blend from 0 to 1 over `[t0, t1]`: 0 before, 1 after.
pub fn blend(t: f64, t0: f64, t1: f64) -> f64 {
    let s = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_meets_both_boundary_states() {
        let a = State3 {
            pos: DVec3::new(0.1, -0.2, 1.0),
            vel: DVec3::new(0.0, 0.3, 2.0),
            acc: DVec3::new(0.0, 0.0, -20.0),
        };
        let b = State3 {
            pos: DVec3::new(0.2, 0.0, 0.9),
            vel: DVec3::new(0.0, 0.1, -0.5),
            acc: DVec3::ZERO,
        };
        let m = MinJerk3::new(0.7, 1.1, a, b);
        for (s, want) in [(m.at(0.7), a), (m.at(1.1), b)] {
            assert!((s.pos - want.pos).length() < 1e-12);
            assert!((s.vel - want.vel).length() < 1e-10);
            assert!((s.acc - want.acc).length() < 1e-8);
        }
        // Velocity is the derivative of position (central difference).
        let h = 1e-6;
        let fd = (m.at(0.9 + h).pos - m.at(0.9 - h).pos) / (2.0 * h);
        assert!((fd - m.at(0.9).vel).length() < 1e-6);
    }

    #[test]
    fn rest_to_rest_is_the_flash_hogan_profile() {
        let m = MinJerk3::new(0.0, 2.0, State3::rest(DVec3::ZERO), State3::rest(DVec3::X));
        for t in [0.3, 1.0, 1.7] {
            let s: f64 = t / 2.0;
            let want = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            assert!((m.at(t).pos.x - want).abs() < 1e-12);
            assert!((blend(t, 0.0, 2.0) - want).abs() < 1e-12);
        }
        // Peak speed of a minimum-jerk reach is 1.875 x the mean speed, at mid-time.
        assert!((m.at(1.0).vel.x - 1.875 * 0.5).abs() < 1e-12);
    }
}
