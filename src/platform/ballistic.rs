//! A ball's free flight under gravity with linear air damping, in closed form.
//!
//! The simulated ball feels gravity and a linear damping `c` ([`Ball::air_damping`]), so
//! `dv/dt = g - c v`, which integrates exactly:
//!
//! - `v(t) = v0 e^(-c t) + g phi(t)`, with `phi(t) = (1 - e^(-c t)) / c`;
//! - `p(t) = p0 + v0 phi(t) + g (t - phi(t)) / c`.
//!
//! The flight is linear in the state `(p, v)`, so the tracker's prediction is exact and
//! its transition matrix is the same formula.

use crate::task::panda_limits::GRAVITY;
use crate::task::Ball;
use nalgebra::{Matrix3, Matrix6, Point3, Vector3, Vector6};

/// Free flight with gravity along -z of the robot base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ballistic {
    /// Gravitational acceleration, m/s^2 (along -z).
    pub gravity: f64,
    /// Linear damping rate, 1/s (0: no drag).
    pub damping: f64,
}

impl Ballistic {
    /// The flight of `ball` in the simulation (the same gravity and damping).
    pub fn for_ball(ball: Ball) -> Ballistic {
        Ballistic {
            gravity: GRAVITY,
            damping: ball.air_damping(),
        }
    }

    fn gravity_vector(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.gravity)
    }

    /// `phi(t) = (1 - e^(-c t)) / c` and `(t - phi(t)) / c`, with their limits `t` and
    /// `t^2 / 2` as `c -> 0` (series below c t = 1e-4, where the division loses digits).
    fn weights(&self, t: f64) -> (f64, f64) {
        let ct = self.damping * t;
        if ct.abs() < 1e-4 {
            let phi = t * (1.0 - ct / 2.0 + ct * ct / 6.0);
            let psi = t * t * (0.5 - ct / 6.0 + ct * ct / 24.0);
            (phi, psi)
        } else {
            let phi = -(-ct).exp_m1() / self.damping;
            (phi, (t - phi) / self.damping)
        }
    }

    /// Position and velocity `t` s after `(p, v)`.
    pub fn propagate(
        &self,
        p: Point3<f64>,
        v: Vector3<f64>,
        t: f64,
    ) -> (Point3<f64>, Vector3<f64>) {
        let (phi, psi) = self.weights(t);
        let g = self.gravity_vector();
        (
            p + v * phi + g * psi,
            v * (-self.damping * t).exp() + g * phi,
        )
    }

    /// `(F, b)` with `x(t) = F x(0) + b` for the state `x = (p, v)`.
    pub fn transition(&self, t: f64) -> (Matrix6<f64>, Vector6<f64>) {
        let (phi, psi) = self.weights(t);
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Matrix3::identity() * phi));
        f.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * (-self.damping * t).exp()));
        let g = self.gravity_vector();
        let mut b = Vector6::zeros();
        b.fixed_rows_mut::<3>(0).copy_from(&(g * psi));
        b.fixed_rows_mut::<3>(3).copy_from(&(g * phi));
        (f, b)
    }

    /// The first time `t > 0` at which the ball's centre, from `(p, v)`, comes down
    /// through height `z` (None if it never does: it is below and not rising to it, or
    /// it rises without coming back within 10 s).
    pub fn time_to_height(&self, p: Point3<f64>, v: Vector3<f64>, z: f64) -> Option<f64> {
        // The undamped solution of the quadratic starts Newton on the damped one; height
        // is concave in t, so the descending root is where dz/dt < 0.
        let (z0, vz, g) = (p.z, v.z, self.gravity);
        let disc = vz * vz + 2.0 * g * (z0 - z);
        if disc < 0.0 {
            return None;
        }
        let mut t = (vz + disc.sqrt()) / g;
        if t <= 0.0 {
            return None;
        }
        for _ in 0..20 {
            let (pt, vt) = self.propagate(p, v, t);
            if vt.z >= 0.0 {
                return None;
            }
            let step = (pt.z - z) / vt.z;
            t -= step;
            if step.abs() < 1e-12 {
                break;
            }
        }
        (t > 0.0 && t < 10.0).then_some(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_fine_integration_of_the_damped_flight() {
        // Semi-implicit Euler at 1 us with v <- v / (1 + c dt), as the simulator damps.
        let flight = Ballistic {
            gravity: 9.81,
            damping: 0.3,
        };
        let (p0, v0) = (Point3::new(0.7, -0.1, 0.45), Vector3::new(0.2, 0.1, 1.3));
        let (mut p, mut v, dt) = (p0, v0, 1e-6);
        for _ in 0..350_000 {
            v = (v + flight.gravity_vector() * dt) / (1.0 + flight.damping * dt);
            p += v * dt;
        }
        let (pe, ve) = flight.propagate(p0, v0, 0.35);
        assert!((pe - p).norm() < 2e-6, "{pe} vs {p}");
        assert!((ve - v).norm() < 2e-5, "{ve} vs {v}");
    }

    #[test]
    fn without_damping_it_is_the_parabola() {
        let flight = Ballistic {
            gravity: 9.81,
            damping: 0.0,
        };
        let (p, v) = flight.propagate(Point3::origin(), Vector3::new(1.0, 0.0, 2.0), 0.3);
        assert!((p - Point3::new(0.3, 0.0, 0.6 - 0.5 * 9.81 * 0.09)).norm() < 1e-12);
        assert!((v - Vector3::new(1.0, 0.0, 2.0 - 9.81 * 0.3)).norm() < 1e-12);
        // Through its own start height again at 2 vz / g.
        let t = flight
            .time_to_height(Point3::origin(), Vector3::new(1.0, 0.0, 2.0), 0.0)
            .unwrap();
        assert!((t - 4.0 / 9.81).abs() < 1e-9);
    }

    #[test]
    fn transition_matrix_agrees_with_propagate() {
        let flight = Ballistic::for_ball(Ball::Light);
        let (p, v) = (Point3::new(0.6, 0.05, 0.5), Vector3::new(-0.1, 0.2, 1.1));
        let (f, b) = flight.transition(0.07);
        let x = Vector6::new(p.x, p.y, p.z, v.x, v.y, v.z);
        let y = f * x + b;
        let (pe, ve) = flight.propagate(p, v, 0.07);
        assert!((y.fixed_rows::<3>(0) - pe.coords).norm() < 1e-14);
        assert!((y.fixed_rows::<3>(3) - ve).norm() < 1e-14);
        // The descending crossing: at that time the height is z and falling.
        let t = flight.time_to_height(p, v, 0.42).unwrap();
        let (pt, vt) = flight.propagate(p, v, t);
        assert!((pt.z - 0.42).abs() < 1e-10 && vt.z < 0.0);
        // A ball below the height and falling never reaches it.
        assert_eq!(flight.time_to_height(p, -v, 0.9), None);
    }
}
