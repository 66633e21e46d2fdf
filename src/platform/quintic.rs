//! A quintic polynomial from a moving state to rest: the smooth blend the catch planner
//! adds to the arm's command.

/// `x(tau) = sum c_i tau^i` on `[0, duration]`, constant at its end value afterwards.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quintic {
    coefficients: [f64; 6],
    duration: f64,
}

impl Quintic {
    /// From position `x0`, velocity `v0` and acceleration `a0` to rest at `x1` after
    /// `duration` > 0 s (the unique quintic meeting those six conditions).
    pub fn to_rest(x0: f64, v0: f64, a0: f64, x1: f64, duration: f64) -> Quintic {
        let (t, h) = (duration, x1 - x0);
        let (t2, t3) = (t * t, t * t * t);
        Quintic {
            coefficients: [
                x0,
                v0,
                0.5 * a0,
                (20.0 * h - 12.0 * v0 * t - 3.0 * a0 * t2) / (2.0 * t3),
                (-30.0 * h + 16.0 * v0 * t + 3.0 * a0 * t2) / (2.0 * t3 * t),
                (12.0 * h - 6.0 * v0 * t - a0 * t2) / (2.0 * t3 * t2),
            ],
            duration,
        }
    }

    /// A constant `x`.
    pub fn hold(x: f64) -> Quintic {
        Quintic {
            coefficients: [x, 0.0, 0.0, 0.0, 0.0, 0.0],
            duration: 0.0,
        }
    }

    /// Position, velocity, acceleration and jerk at `tau` s from the start (the start
    /// state before 0, the end state after `duration`).
    pub fn eval(&self, tau: f64) -> [f64; 4] {
        let tau = tau.clamp(0.0, self.duration);
        let [c0, c1, c2, c3, c4, c5] = self.coefficients;
        let after_end = tau >= self.duration && self.duration > 0.0;
        let p = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))));
        if after_end {
            return [p, 0.0, 0.0, 0.0];
        }
        let v = c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5)));
        let a = 2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5));
        let j = 6.0 * c3 + tau * (24.0 * c4 + tau * 60.0 * c5);
        [p, v, a, j]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meets_its_six_conditions_and_its_derivatives_are_consistent() {
        let q = Quintic::to_rest(0.1, -0.4, 3.0, 0.25, 0.17);
        let [p, v, a, _] = q.eval(0.0);
        assert!((p - 0.1).abs() < 1e-15 && (v + 0.4).abs() < 1e-15 && (a - 3.0).abs() < 1e-15);
        // At the end (just before, where the polynomial still applies) and after it.
        let [p, v, a, _] = q.eval(0.17 - 1e-12);
        assert!(
            (p - 0.25).abs() < 1e-9 && v.abs() < 1e-8 && a.abs() < 1e-6,
            "{p} {v} {a}"
        );
        assert_eq!(q.eval(0.5), [q.eval(0.17)[0], 0.0, 0.0, 0.0]);
        // Central differences of each derivative against the next one.
        let h = 1e-6;
        for tau in [0.02, 0.08, 0.15] {
            let (lo, hi, mid) = (q.eval(tau - h), q.eval(tau + h), q.eval(tau));
            for d in 0..3 {
                let fd = (hi[d] - lo[d]) / (2.0 * h);
                assert!(
                    (fd - mid[d + 1]).abs() < 1e-4 * mid[d + 1].abs().max(1.0),
                    "d{d} at {tau}"
                );
            }
        }
        // Rest to rest it is the minimum-jerk profile: peak speed 1.875 h / T at T / 2.
        let m = Quintic::to_rest(0.0, 0.0, 0.0, 1.0, 2.0);
        assert!((m.eval(1.0)[1] - 1.875 / 2.0).abs() < 1e-12);
        assert_eq!(Quintic::hold(0.3).eval(1.0), [0.3, 0.0, 0.0, 0.0]);
    }
}
