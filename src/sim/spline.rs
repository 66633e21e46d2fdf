//! Natural cubic spline through uniformly spaced samples, to take a trajectory's frames
//! to the control rate (C2-continuous, unlike piecewise-linear interpolation).

/// A natural cubic spline (zero second derivative at both ends) through `y` sampled every `h` s.
#[derive(Clone, Debug)]
pub struct CubicSpline {
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
    h: f64,
}

impl CubicSpline {
    /// The spline through `y` (at least 2 samples) with spacing `h` > 0.
    pub fn natural(y: &[f64], h: f64) -> CubicSpline {
        let n = y.len();
        let mut m = vec![0.0; n];
        if n > 2 {
            // Tridiagonal system M[i-1] + 4 M[i] + M[i+1] = 6/h^2 (y[i+1] - 2 y[i] + y[i-1]),
            // M[0] = M[n-1] = 0, solved by the Thomas algorithm.
            let k = n - 2;
            let mut c = vec![0.0; k];
            let mut d = vec![0.0; k];
            for i in 0..k {
                let rhs = 6.0 / (h * h) * (y[i + 2] - 2.0 * y[i + 1] + y[i]);
                let denom = 4.0 - if i > 0 { c[i - 1] } else { 0.0 };
                c[i] = 1.0 / denom;
                d[i] = (rhs - if i > 0 { d[i - 1] } else { 0.0 }) / denom;
            }
            m[k] = d[k - 1];
            for i in (0..k - 1).rev() {
                m[i + 1] = d[i] - c[i] * m[i + 2];
            }
        }
        CubicSpline {
            y: y.to_vec(),
            m,
            h,
        }
    }

    /// Duration covered, s.
    pub fn duration(&self) -> f64 {
        (self.y.len() - 1) as f64 * self.h
    }

    /// Value, first, second and third derivative at time `t` (clamped to the span).
    pub fn eval(&self, t: f64) -> [f64; 4] {
        let n = self.y.len();
        if n < 2 {
            return [self.y.first().copied().unwrap_or(0.0), 0.0, 0.0, 0.0];
        }
        let t = t.clamp(0.0, self.duration());
        let i = ((t / self.h).floor() as usize).min(n - 2);
        let u = t - i as f64 * self.h;
        let h = self.h;
        let (y0, y1, m0, m1) = (self.y[i], self.y[i + 1], self.m[i], self.m[i + 1]);
        let b = (y1 - y0) / h - h * (2.0 * m0 + m1) / 6.0;
        let c = m0 / 2.0;
        let d = (m1 - m0) / (6.0 * h);
        [
            y0 + u * (b + u * (c + u * d)),
            b + u * (2.0 * c + 3.0 * d * u),
            2.0 * c + 6.0 * d * u,
            6.0 * d,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_knots_and_reproduces_a_line() {
        let y: Vec<f64> = (0..10).map(|i| ((i as f64) * 0.7).sin()).collect();
        let s = CubicSpline::natural(&y, 0.1);
        for (i, v) in y.iter().enumerate() {
            assert!((s.eval(i as f64 * 0.1)[0] - v).abs() < 1e-12);
        }
        // A straight line is its own natural spline: slope exact, curvature zero.
        let line: Vec<f64> = (0..6).map(|i| 2.0 + 3.0 * i as f64 * 0.5).collect();
        let s = CubicSpline::natural(&line, 0.5);
        let [p, v, a, j] = s.eval(1.3);
        assert!((p - (2.0 + 3.0 * 1.3)).abs() < 1e-12 && (v - 3.0).abs() < 1e-12);
        assert!(a.abs() < 1e-12 && j.abs() < 1e-12);
    }

    #[test]
    fn is_c2_at_knots() {
        let y = [0.0, 1.0, 0.0, 2.0, 1.0];
        let s = CubicSpline::natural(&y, 0.2);
        for k in 1..4 {
            let t = k as f64 * 0.2;
            let a = s.eval(t - 1e-9);
            let b = s.eval(t + 1e-9);
            assert!((a[1] - b[1]).abs() < 1e-6, "velocity jump at knot {k}");
            assert!((a[2] - b[2]).abs() < 1e-5, "acceleration jump at knot {k}");
        }
        assert!(s.eval(0.0)[2].abs() < 1e-12 && s.eval(0.8)[2].abs() < 1e-12);
    }
}
