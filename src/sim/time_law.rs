//! A jerk-limited time law: acceleration piecewise linear in time, integrated exactly.
//!
//! The expert moves along its joint-space line with one such law, so position is
//! piecewise cubic and twice continuously differentiable. When every breakpoint falls on
//! a frame time and the law starts and ends at rest, the natural cubic spline through the
//! frames (how trajectories are interpolated to 1 kHz) reproduces the law exactly: the
//! limits checked at 1 kHz are the law's own, with no interpolation overshoot.

/// One piece: acceleration going linearly from `a0` to `a1` over `duration` seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Piece {
    /// Length of the piece, s.
    pub duration: f64,
    /// Acceleration at its start, m/s^2 (or rad/s^2).
    pub a0: f64,
    /// Acceleration at its end.
    pub a1: f64,
}

impl Piece {
    /// A piece from `a0` to `a1` over `duration` seconds.
    pub fn new(duration: f64, a0: f64, a1: f64) -> Piece {
        Piece { duration, a0, a1 }
    }
}

/// A law starting at rest at `start_position` at `start_time`, then the pieces in order;
/// before the start it rests there, after the end it rests where it ended (callers make
/// the pieces end at zero speed and acceleration).
#[derive(Clone, Debug, PartialEq)]
pub struct TimeLaw {
    start_time: f64,
    /// (start time, position, velocity, piece) of every piece.
    pieces: Vec<(f64, f64, f64, Piece)>,
    end: (f64, f64, f64),
}

impl TimeLaw {
    /// Integrates the pieces from rest.
    pub fn new(start_time: f64, start_position: f64, pieces: &[Piece]) -> TimeLaw {
        let (mut t, mut s, mut v) = (start_time, start_position, 0.0);
        let mut out = Vec::with_capacity(pieces.len());
        for p in pieces {
            out.push((t, s, v, *p));
            let [s1, v1, _, _] = Self::within(p, s, v, p.duration);
            (t, s, v) = (t + p.duration, s1, v1);
        }
        TimeLaw {
            start_time,
            pieces: out,
            end: (t, s, v),
        }
    }

    /// Position, velocity, acceleration and jerk `u` seconds into piece `p`.
    fn within(p: &Piece, s: f64, v: f64, u: f64) -> [f64; 4] {
        let jerk = if p.duration > 0.0 {
            (p.a1 - p.a0) / p.duration
        } else {
            0.0
        };
        [
            s + v * u + 0.5 * p.a0 * u * u + jerk * u * u * u / 6.0,
            v + p.a0 * u + 0.5 * jerk * u * u,
            p.a0 + jerk * u,
            jerk,
        ]
    }

    /// Position, velocity, acceleration and jerk at time `t`.
    pub fn eval(&self, t: f64) -> [f64; 4] {
        if t <= self.start_time || self.pieces.is_empty() {
            let s = self.pieces.first().map_or(self.end.1, |p| p.1);
            return [s, 0.0, 0.0, 0.0];
        }
        if t >= self.end.0 {
            return [
                self.end.1 + self.end.2 * (t - self.end.0),
                self.end.2,
                0.0,
                0.0,
            ];
        }
        // The last piece starting at or before t.
        let k = self.pieces.partition_point(|p| p.0 <= t).saturating_sub(1);
        let (t0, s, v, p) = &self.pieces[k];
        Self::within(p, *s, *v, t - t0)
    }

    /// Time the last piece ends, s.
    pub fn end_time(&self) -> f64 {
        self.end.0
    }

    /// Position and velocity at the end.
    pub fn end_state(&self) -> (f64, f64) {
        (self.end.1, self.end.2)
    }

    /// Start time of piece `k`, s.
    pub fn piece_start(&self, k: usize) -> Option<f64> {
        self.pieces.get(k).map(|p| p.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrates_a_trapezoid_exactly() {
        // 0 -> 2 over 1 s, hold 2 for 1 s, 2 -> 0 over 1 s: v = 1, 3, 4; s = 1/3, 7/3, 17/3.
        let law = TimeLaw::new(
            0.5,
            1.0,
            &[
                Piece::new(1.0, 0.0, 2.0),
                Piece::new(1.0, 2.0, 2.0),
                Piece::new(1.0, 2.0, 0.0),
            ],
        );
        let at = |t: f64| law.eval(t + 0.5);
        assert!((at(1.0)[1] - 1.0).abs() < 1e-12 && (at(1.0)[0] - (1.0 + 1.0 / 3.0)).abs() < 1e-12);
        assert!((at(2.0)[1] - 3.0).abs() < 1e-12 && (at(2.0)[0] - (1.0 + 7.0 / 3.0)).abs() < 1e-12);
        // Last ramp: s = 7/3 + 3 + 1 - 1/3 = 6, v = 4.
        assert!((at(3.0)[1] - 4.0).abs() < 1e-12 && (at(3.0)[0] - 7.0).abs() < 1e-12);
        assert_eq!(at(0.5)[3], 2.0);
        assert_eq!(at(2.5)[3], -2.0);
        assert_eq!(law.eval(0.0), [1.0, 0.0, 0.0, 0.0]);
        // Past the end it coasts at the final speed.
        assert!((at(4.0)[0] - 11.0).abs() < 1e-12);
    }
}
