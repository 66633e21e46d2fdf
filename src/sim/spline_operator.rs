//! The derivatives of a natural cubic spline as a linear map of its samples, applied and
//! transposed in O(n).
//!
//! [`CubicSpline`](super::spline::CubicSpline) is linear in its samples `q`: its second
//! derivatives `M` at the knots solve the tridiagonal system
//! `M[i-1] + 4 M[i] + M[i+1] = 6/h^2 (q[i+1] - 2 q[i] + q[i-1])` with `M[0] = M[n-1] = 0`,
//! and on each interval the velocity, acceleration and jerk are short sums of `q` and
//! `M`. So the map from the samples to "velocity at every knot and half-knot,
//! acceleration at every knot, jerk on every interval" is a dense matrix (every sample
//! moves every `M`), but applying it, or its transpose, costs one tridiagonal solve and a
//! banded sum. The limit projection applies both thousands of times per joint.

/// The map `q -> [v(knots) (n); v(half-knots) (n - 1); a(knots) (n); jerk(intervals) (n - 1)]`
/// of the natural cubic spline through `n` samples spaced `h` apart.
#[derive(Clone, Debug)]
pub struct SplineOperator {
    n: usize,
    h: f64,
    /// The Thomas algorithm's forward factors `c[i] = 1 / (4 - c[i-1])` of the interior
    /// tridiagonal matrix (1, 4, 1), which does not depend on the samples.
    thomas: Vec<f64>,
}

impl SplineOperator {
    /// The operator for `n` >= 3 samples spaced `h` > 0 s apart.
    pub fn new(n: usize, h: f64) -> SplineOperator {
        let interior = n.saturating_sub(2);
        let mut thomas = Vec::with_capacity(interior);
        for i in 0..interior {
            let previous = if i > 0 { thomas[i - 1] } else { 0.0 };
            thomas.push(1.0 / (4.0 - previous));
        }
        SplineOperator { n, h, thomas }
    }

    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// Number of output rows: `4 n - 2`.
    pub fn rows(&self) -> usize {
        4 * self.n - 2
    }

    /// Offsets of the blocks in the output: knot velocity, half-knot velocity,
    /// acceleration, jerk.
    pub fn offsets(&self) -> [usize; 4] {
        let n = self.n;
        [0, n, 2 * n - 1, 3 * n - 1]
    }

    /// Solves `T x = b` in place for the interior matrix `T` = tridiag(1, 4, 1)
    /// (symmetric, so it is its own transpose).
    fn solve_interior(&self, b: &mut [f64]) {
        let k = b.len();
        if k == 0 {
            return;
        }
        let c = &self.thomas;
        b[0] *= c[0];
        for i in 1..k {
            b[i] = (b[i] - b[i - 1]) * c[i];
        }
        for i in (0..k - 1).rev() {
            b[i] -= c[i] * b[i + 1];
        }
    }

    /// Second derivatives at the knots of the spline through `q`.
    fn second_derivatives(&self, q: &[f64]) -> Vec<f64> {
        let (n, h) = (self.n, self.h);
        let mut m = vec![0.0; n];
        if n > 2 {
            let s = 6.0 / (h * h);
            for i in 1..n - 1 {
                m[i] = s * (q[i + 1] - 2.0 * q[i] + q[i - 1]);
            }
            self.solve_interior(&mut m[1..n - 1]);
        }
        m
    }

    /// `out = A q` (`out` has [`Self::rows`] entries).
    pub fn apply(&self, q: &[f64], out: &mut [f64]) {
        let (n, h) = (self.n, self.h);
        let m = self.second_derivatives(q);
        let [kv, mv, ka, kj] = self.offsets();
        for i in 0..n - 1 {
            let slope = (q[i + 1] - q[i]) / h;
            out[kv + i] = slope - h * (2.0 * m[i] + m[i + 1]) / 6.0;
            out[mv + i] = slope - h * (m[i + 1] - m[i]) / 24.0;
            out[kj + i] = (m[i + 1] - m[i]) / h;
        }
        out[kv + n - 1] = (q[n - 1] - q[n - 2]) / h + h * (m[n - 2] + 2.0 * m[n - 1]) / 6.0;
        out[ka..ka + n].copy_from_slice(&m);
    }

    /// `out = A^T y` (`y` has [`Self::rows`] entries, `out` has `n`).
    pub fn apply_transpose(&self, y: &[f64], out: &mut [f64]) {
        self.apply_transpose_of(|r| y[r], out);
    }

    /// `out = A^T y` for the `y` whose row `r` is `y(r)` (the limit projection scales
    /// each row to its bound on the way in, without a scaled copy).
    #[inline]
    pub fn apply_transpose_of(&self, y: impl Fn(usize) -> f64, out: &mut [f64]) {
        let (n, h) = (self.n, self.h);
        let [kv, mv, ka, kj] = self.offsets();
        let out = &mut out[..n];
        // The adjoint of each row formula of `apply`, into the samples and into M. Interval
        // i adds into entries i and i + 1 of both; entry i + 1's partial sums are carried
        // to the next interval in registers rather than stored and loaded back (each add
        // would wait on the store before it). Every entry receives the same terms in the
        // same order as when accumulated in place from zero (`scattered_transpose` in the
        // tests), so the same bits.
        let mut gm = vec![0.0; n];
        let (mut out_next, mut gm_next) = (0.0, 0.0);
        for i in 0..n - 1 {
            let (knot, mid, jerk) = (y(kv + i), y(mv + i), y(kj + i));
            let slope = (knot + mid) / h;
            let (mut o, mut g) = (out_next, gm_next);
            let (mut o1, mut g1) = (0.0, 0.0);
            o1 += slope;
            o -= slope;
            g -= h * knot / 3.0;
            g1 -= h * knot / 6.0;
            g1 -= h * mid / 24.0;
            g += h * mid / 24.0;
            g1 += jerk / h;
            g -= jerk / h;
            (out[i], gm[i]) = (o, g);
            (out_next, gm_next) = (o1, g1);
        }
        (out[n - 1], gm[n - 1]) = (out_next, gm_next);
        let last = y(kv + n - 1);
        out[n - 1] += last / h;
        out[n - 2] -= last / h;
        gm[n - 2] += h * last / 6.0;
        gm[n - 1] += h * last / 3.0;
        for (k, g) in gm.iter_mut().enumerate() {
            *g += y(ka + k);
        }
        // M = T^-1 (6/h^2 D2 q) on the interior (M[0] and M[n-1] are fixed at 0), so the
        // samples receive 6/h^2 D2^T T^-1 gm.
        if n > 2 {
            let w = &mut gm[1..n - 1];
            self.solve_interior(w);
            let s = 6.0 / (h * h);
            // w[j] adds into out[j], out[j + 1] and out[j + 2]; the partial sums of the
            // next two are carried in registers, as above.
            let (mut here, mut next) = (out[0], out[1]);
            for (j, wj) in w.iter().enumerate() {
                here += s * wj;
                out[j] = here;
                next -= 2.0 * s * wj;
                (here, next) = (next, out[j + 2] + s * wj);
            }
            (out[n - 2], out[n - 1]) = (here, next);
        }
    }

    /// The operator as a dense `[rows, n]` matrix, row-major (column i is `A e_i`).
    pub fn dense(&self) -> Vec<f64> {
        let (n, rows) = (self.n, self.rows());
        let mut out = vec![0.0; rows * n];
        let mut unit = vec![0.0; n];
        let mut column = vec![0.0; rows];
        for i in 0..n {
            unit[i] = 1.0;
            self.apply(&unit, &mut column);
            unit[i] = 0.0;
            for (r, v) in column.iter().enumerate() {
                out[r * n + i] = *v;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::spline::CubicSpline;

    fn samples(n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (0.37 * i as f64).sin() + 1e-3 * (i * i) as f64)
            .collect()
    }

    #[test]
    fn matches_the_spline_it_describes() {
        // 13 samples (not a tidy size), evaluated by CubicSpline at the same points; the
        // jerk at interval midpoints so that rounding cannot pick the interval before.
        let (n, h) = (13, 0.02);
        let q = samples(n);
        let op = SplineOperator::new(n, h);
        let mut out = vec![0.0; op.rows()];
        op.apply(&q, &mut out);
        let spline = CubicSpline::natural(&q, h);
        let [kv, mv, ka, kj] = op.offsets();
        for k in 0..n {
            let [_, v, a, _] = spline.eval(k as f64 * h);
            let scale = v.abs().max(1.0);
            assert!((out[kv + k] - v).abs() < 1e-9 * scale, "v at knot {k}");
            assert!(
                (out[ka + k] - a).abs() < 1e-7 * a.abs().max(1.0),
                "a at {k}"
            );
            if k + 1 < n {
                let [_, v, _, j] = spline.eval((k as f64 + 0.5) * h);
                assert!(
                    (out[mv + k] - v).abs() < 1e-9 * v.abs().max(1.0),
                    "v mid {k}"
                );
                assert!(
                    (out[kj + k] - j).abs() < 1e-6 * j.abs().max(1.0),
                    "jerk {k}"
                );
            }
        }
    }

    /// The adjoint accumulated in place, row by row, from zero: the order of operations
    /// `apply_transpose` keeps.
    fn scattered_transpose(op: &SplineOperator, y: &[f64]) -> Vec<f64> {
        let (n, h) = (op.n, op.h);
        let [kv, mv, ka, kj] = op.offsets();
        let (mut out, mut gm) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n - 1 {
            let slope = (y[kv + i] + y[mv + i]) / h;
            out[i + 1] += slope;
            out[i] -= slope;
            gm[i] -= h * y[kv + i] / 3.0;
            gm[i + 1] -= h * y[kv + i] / 6.0;
            gm[i + 1] -= h * y[mv + i] / 24.0;
            gm[i] += h * y[mv + i] / 24.0;
            gm[i + 1] += y[kj + i] / h;
            gm[i] -= y[kj + i] / h;
        }
        let last = y[kv + n - 1];
        out[n - 1] += last / h;
        out[n - 2] -= last / h;
        gm[n - 2] += h * last / 6.0;
        gm[n - 1] += h * last / 3.0;
        for (g, a) in gm.iter_mut().zip(&y[ka..ka + n]) {
            *g += a;
        }
        let w = &mut gm[1..n - 1];
        op.solve_interior(w);
        let s = 6.0 / (h * h);
        for (j, wj) in w.iter().enumerate() {
            out[j] += s * wj;
            out[j + 1] -= 2.0 * s * wj;
            out[j + 2] += s * wj;
        }
        out
    }

    #[test]
    fn the_carried_transpose_gives_the_bits_of_the_scattered_one() {
        // Sizes at the edges of the carries (3, 4) and the projection's 128; inputs of
        // mixed sign and scale, so that a reordered sum would round differently.
        for n in [3, 4, 5, 17, 128] {
            let op = SplineOperator::new(n, 0.02);
            let y: Vec<f64> = (0..op.rows())
                .map(|r| (1.3 * r as f64).cos() * 10f64.powi((r % 5) as i32 - 2))
                .collect();
            let mut got = vec![f64::NAN; n];
            op.apply_transpose(&y, &mut got);
            let want = scattered_transpose(&op, &y);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "n {n}");
        }
    }

    #[test]
    fn transpose_is_the_adjoint() {
        // <A q, y> = <q, A^T y> for arbitrary q and y.
        let (n, h) = (17, 0.02);
        let op = SplineOperator::new(n, h);
        let q = samples(n);
        let y: Vec<f64> = (0..op.rows()).map(|r| (1.3 * r as f64).cos()).collect();
        let mut aq = vec![0.0; op.rows()];
        op.apply(&q, &mut aq);
        let mut aty = vec![0.0; n];
        op.apply_transpose(&y, &mut aty);
        let left: f64 = aq.iter().zip(&y).map(|(a, b)| a * b).sum();
        let right: f64 = q.iter().zip(&aty).map(|(a, b)| a * b).sum();
        assert!(
            (left - right).abs() < 1e-9 * left.abs().max(1.0),
            "{left} vs {right}"
        );
        // And column by column against the dense matrix.
        let dense = op.dense();
        for (i, v) in aty.iter().enumerate() {
            let want: f64 = (0..op.rows()).map(|r| dense[r * n + i] * y[r]).sum();
            assert!((v - want).abs() < 1e-9 * want.abs().max(1.0), "column {i}");
        }
    }
}
