//! Inverse dynamics of the arm and hand: the joint torques a motion needs.
//!
//! Each rigid part (links 1..8, the palm, an optional point payload) contributes its
//! Newton-Euler wrench, m (a_c + g e_z) and I w' + w x I w about its centre of mass;
//! [`Panda::inverse_dynamics`] sums them by the recursive Newton-Euler algorithm (Luh,
//! Walker and Paul, 1980), one forward kinematics per call (the limit check runs it at
//! every 1 kHz tick). The result is M(q) qdd + C(q, qd) qd + g(q), the torque libfranka's
//! torque limits apply to. The tests check it against the same wrenches projected through
//! each part's Jacobian (virtual work).

use super::panda::{Jacobian, Panda, DOF, GRAVITY};
use nalgebra::{Matrix3, Point3, SVector, Vector3};

/// A point mass carried by the hand: (kg, position in the palm frame, m).
pub type Payload = Option<(f64, Vector3<f64>)>;

/// What of a payload the Newton-Euler sums count.
#[derive(Clone, Copy)]
enum PayloadLoad {
    /// Its mass under gravity and the motion (the torque the arm must give).
    Inertial,
    /// Its weight alone (what the feedforward knows of it).
    WeightOnly,
}

/// One rigid part at one configuration: its Jacobian at the centre of mass, its mass and
/// its inertia about the centre of mass in world axes.
struct PartState {
    jacobian: Jacobian,
    mass: f64,
    inertia: Matrix3<f64>,
}

impl Panda {
    /// Every moving part (and the payload) at configuration `q`, in a fixed order.
    fn part_states(&self, q: &[f64; DOF], payload: Payload) -> Vec<PartState> {
        let frames = self.frames(q);
        let axes = self.axes(&frames);
        let mut out: Vec<PartState> = self
            .inertials
            .iter()
            .filter(|p| p.frame > 0)
            .map(|part| {
                let f = &frames[part.frame];
                let c = f * Point3::from(part.com);
                let r = f.rotation.to_rotation_matrix();
                PartState {
                    jacobian: Self::point_jacobian(&axes, part.frame.min(DOF), &c.coords),
                    mass: part.mass,
                    inertia: r.matrix() * part.inertia * r.matrix().transpose(),
                }
            })
            .collect();
        if let Some((mass, point)) = payload {
            let c = frames[9] * Point3::from(point);
            out.push(PartState {
                jacobian: Self::point_jacobian(&axes, DOF, &c.coords),
                mass,
                inertia: Matrix3::zeros(),
            });
        }
        out
    }

    /// Joint torques (Nm) that give the arm and hand (and `payload`) the acceleration
    /// `qdd` at joint angles `q` and speeds `qd` under gravity along -Z:
    /// M(q) qdd + C(q, qd) qd + g(q).
    ///
    /// Recursive Newton-Euler in world axes: one pass out along the chain for each link's
    /// angular velocity and acceleration and its joint origin's linear acceleration (the
    /// base accelerates upwards at g, which is gravity), one pass back summing the parts'
    /// wrenches about each joint origin; joint k's torque is its axis times that moment.
    pub fn inverse_dynamics(
        &self,
        q: &[f64; DOF],
        qd: &[f64; DOF],
        qdd: &[f64; DOF],
        payload: Payload,
    ) -> [f64; DOF] {
        self.newton_euler(q, qd, qdd, payload, PayloadLoad::Inertial)
    }

    /// The episode's computed-torque feedforward: M(q) qdd + g(q) of the arm and hand,
    /// plus the weight of `payload` but not its inertia (the controller is told a held
    /// ball's weight at the grasp, and nothing of its motion). The same torque as the Jacobian sums `gravity_torques(q, payload) +
    /// mass_matrix(q) qdd`, by the recursive algorithm at zero joint speed (an episode
    /// took 5 % fewer instructions than with those sums, by callgrind).
    pub fn feedforward_torques(
        &self,
        q: &[f64; DOF],
        qdd: &[f64; DOF],
        payload: Payload,
    ) -> [f64; DOF] {
        self.newton_euler(q, &[0.0; DOF], qdd, payload, PayloadLoad::WeightOnly)
    }

    /// Recursive Newton-Euler (see [`Self::inverse_dynamics`]); `load` says what of the
    /// payload counts.
    fn newton_euler(
        &self,
        q: &[f64; DOF],
        qd: &[f64; DOF],
        qdd: &[f64; DOF],
        payload: Payload,
        load: PayloadLoad,
    ) -> [f64; DOF] {
        let frames = self.frames(q);
        let axes = self.axes(&frames);
        // Outward: link k (1..=7) turns with joint k - 1 (0-based) about axis z through o.
        let mut omega = [Vector3::zeros(); DOF];
        let mut alpha = [Vector3::zeros(); DOF];
        let mut origin_acc = [Vector3::zeros(); DOF];
        let (mut w, mut dw) = (Vector3::zeros(), Vector3::zeros());
        let (mut acc, mut previous_origin) = (Vector3::new(0.0, 0.0, GRAVITY), Vector3::zeros());
        for i in 0..DOF {
            let (z, o) = &axes[i];
            let r = o - previous_origin;
            // The joint origin is fixed in the parent link.
            acc += dw.cross(&r) + w.cross(&w.cross(&r));
            let spin = z * qd[i];
            dw += z * qdd[i] + w.cross(&spin);
            w += spin;
            (omega[i], alpha[i], origin_acc[i]) = (w, dw, acc);
            previous_origin = *o;
        }
        // Each part's wrench about its link's joint origin: force m a_c, moment
        // I dw + w x I w + (c - o) x m a_c.
        let mut force = [Vector3::zeros(); DOF];
        let mut moment = [Vector3::zeros(); DOF];
        let mut add = |link: usize, mass: f64, c: Vector3<f64>, inertia: Option<Matrix3<f64>>| {
            let (w, dw, o) = (&omega[link], &alpha[link], &axes[link].1);
            let r = c - o;
            let f = mass * (origin_acc[link] + dw.cross(&r) + w.cross(&w.cross(&r)));
            force[link] += f;
            moment[link] += r.cross(&f);
            if let Some(inertia) = inertia {
                moment[link] += inertia * dw + w.cross(&(inertia * w));
            }
        };
        for part in self.inertials.iter().filter(|p| p.frame > 0) {
            let f = &frames[part.frame];
            let r = f.rotation.to_rotation_matrix();
            let inertia = r.matrix() * part.inertia * r.matrix().transpose();
            let c = (f * Point3::from(part.com)).coords;
            add(part.frame.min(DOF) - 1, part.mass, c, Some(inertia));
        }
        if let Some((mass, point)) = payload {
            let c = (frames[9] * Point3::from(point)).coords;
            match load {
                PayloadLoad::Inertial => add(DOF - 1, mass, c, None),
                PayloadLoad::WeightOnly => {
                    // The force that holds the mass up against gravity, at its point.
                    let f = Vector3::new(0.0, 0.0, mass * GRAVITY);
                    force[DOF - 1] += f;
                    moment[DOF - 1] += (c - axes[DOF - 1].1).cross(&f);
                }
            }
        }
        // Inward: the subtree's wrench moves from joint origin k + 1 to k.
        let mut out = [0.0; DOF];
        let (mut f_sub, mut n_sub) = (Vector3::zeros(), Vector3::zeros());
        for i in (0..DOF).rev() {
            if i + 1 < DOF {
                n_sub += (axes[i + 1].1 - axes[i].1).cross(&f_sub);
            }
            f_sub += force[i];
            n_sub += moment[i];
            out[i] = axes[i].0.dot(&n_sub);
        }
        out
    }

    /// Kinetic plus gravitational potential energy of the arm, hand and payload, J
    /// (potential measured from z = 0 of panda_link0).
    pub fn energy(&self, q: &[f64; DOF], qd: &[f64; DOF], payload: Payload) -> f64 {
        let qd_v = SVector::<f64, DOF>::from_column_slice(qd);
        let frames = self.frames(q);
        let mut potential = 0.0;
        for part in self.inertials.iter().filter(|p| p.frame > 0) {
            potential += part.mass * GRAVITY * (frames[part.frame] * Point3::from(part.com)).z;
        }
        if let Some((mass, point)) = payload {
            potential += mass * GRAVITY * (frames[9] * Point3::from(point)).z;
        }
        let kinetic: f64 = self
            .part_states(q, payload)
            .iter()
            .map(|p| {
                let v = p.jacobian.fixed_rows::<3>(0) * qd_v;
                let w = p.jacobian.fixed_rows::<3>(3) * qd_v;
                0.5 * p.mass * v.norm_squared() + 0.5 * w.dot(&(p.inertia * w))
            })
            .sum();
        kinetic + potential
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const Q: [f64; DOF] = [0.3, -0.4, 0.2, -2.0, 0.5, 1.6, 0.7];

    /// The frames of panda_link0..8 and the palm, and the joint axes, at one configuration.
    type Kinematics = (
        [nalgebra::Isometry3<f64>; 10],
        [(Vector3<f64>, Vector3<f64>); DOF],
    );

    /// The reference for `inverse_dynamics`: every part's Newton-Euler wrench projected
    /// through its Jacobian (virtual work), with dJ/dt qd a central difference of J along qd.
    fn jacobian_inverse_dynamics(
        panda: &Panda,
        q: &[f64; DOF],
        qd: &[f64; DOF],
        qdd: &[f64; DOF],
        payload: Payload,
    ) -> [f64; DOF] {
        let qd_v = SVector::<f64, DOF>::from_column_slice(qd);
        let qdd_v = SVector::<f64, DOF>::from_column_slice(qdd);
        // Step of the central difference, s: small against the motion's time scale (a joint
        // moves at most 2.6e-6 rad), large against f64 rounding of the poses.
        let h = 1e-6;
        let shifted = |sign: f64| -> [f64; DOF] {
            let mut p = *q;
            for (v, d) in p.iter_mut().zip(qd) {
                *v += sign * h * d;
            }
            p
        };
        // The parts' Jacobians at q and at q +- h qd, part by part (the arithmetic of
        // `part_states`).
        let at = |q: &[f64; DOF]| -> Kinematics {
            let frames = panda.frames(q);
            let axes = panda.axes(&frames);
            (frames, axes)
        };
        let (now, ahead, behind) = (at(q), at(&shifted(1.0)), at(&shifted(-1.0)));
        let jacobian_at = |(frames, axes): &Kinematics,
                           frame: usize,
                           joints_used: usize,
                           point: &Vector3<f64>| {
            let c = frames[frame] * Point3::from(*point);
            Panda::point_jacobian(axes, joints_used, &c.coords)
        };
        let mut tau = SVector::<f64, DOF>::zeros();
        let mut add = |j: Jacobian, a: Jacobian, b: Jacobian, mass: f64, inertia: Matrix3<f64>| {
            // (dJ/dt) qd along the motion q(t) with dq/dt = qd.
            let jdot_qd = (a - b) * qd_v / (2.0 * h);
            let acc = j * qdd_v + jdot_qd;
            let w = j.fixed_rows::<3>(3) * qd_v;
            let force = mass * (acc.fixed_rows::<3>(0) + Vector3::new(0.0, 0.0, GRAVITY));
            let moment = inertia * acc.fixed_rows::<3>(3) + w.cross(&(inertia * w));
            tau += j.fixed_rows::<3>(0).transpose() * force
                + j.fixed_rows::<3>(3).transpose() * moment;
        };
        for part in panda.inertials.iter().filter(|p| p.frame > 0) {
            let joints_used = part.frame.min(DOF);
            let r = now.0[part.frame].rotation.to_rotation_matrix();
            add(
                jacobian_at(&now, part.frame, joints_used, &part.com),
                jacobian_at(&ahead, part.frame, joints_used, &part.com),
                jacobian_at(&behind, part.frame, joints_used, &part.com),
                part.mass,
                r.matrix() * part.inertia * r.matrix().transpose(),
            );
        }
        if let Some((mass, point)) = payload {
            add(
                jacobian_at(&now, 9, DOF, &point),
                jacobian_at(&ahead, 9, DOF, &point),
                jacobian_at(&behind, 9, DOF, &point),
                mass,
                Matrix3::zeros(),
            );
        }
        let mut out = [0.0; DOF];
        out.copy_from_slice(tau.as_slice());
        out
    }

    #[test]
    fn the_recursion_matches_the_sum_over_part_jacobians() {
        // Moving states with velocity-product terms of the size of a toss, with and
        // without the payload.
        let panda = Panda::load().unwrap();
        let payload = Some((0.058, Vector3::new(0.0, 0.0, 0.0335)));
        for k in 0..20 {
            let f = k as f64;
            let q: [f64; DOF] = std::array::from_fn(|j| Q[j] + 0.3 * (0.7 * f + j as f64).sin());
            let qd: [f64; DOF] = std::array::from_fn(|j| 2.0 * (1.3 * f + 2.0 * j as f64).cos());
            let qdd: [f64; DOF] = std::array::from_fn(|j| 10.0 * (0.4 * f - j as f64).sin());
            for load in [None, payload] {
                let got = panda.inverse_dynamics(&q, &qd, &qdd, load);
                let want = jacobian_inverse_dynamics(&panda, &q, &qd, &qdd, load);
                for j in 0..DOF {
                    // The reference's central difference is exact to O(h^2) ~ 1e-12.
                    assert!(
                        (got[j] - want[j]).abs() <= 1e-8 * (1.0 + want[j].abs()),
                        "state {k}, joint {j}: {} vs {}",
                        got[j],
                        want[j]
                    );
                }
            }
        }
    }

    #[test]
    fn at_rest_it_is_mass_matrix_times_acceleration_plus_gravity() {
        let panda = Panda::load().unwrap();
        let qdd = [1.0, -2.0, 0.5, 3.0, -1.0, 2.0, 4.0];
        let payload = Some((0.058, Vector3::new(0.0, 0.0, 0.0335)));
        let tau = panda.inverse_dynamics(&Q, &[0.0; DOF], &qdd, payload);
        let m = panda.mass_matrix(&Q);
        let g = panda.gravity_torques(&Q, payload);
        // mass_matrix has no payload: add its point-mass term by hand.
        let mut expected = m * SVector::<f64, DOF>::from_column_slice(&qdd);
        let parts = panda.part_states(&Q, payload);
        let p = parts.last().unwrap();
        let jv = p.jacobian.fixed_rows::<3>(0);
        expected += p.mass * jv.transpose() * (jv * SVector::<f64, DOF>::from_column_slice(&qdd));
        for j in 0..DOF {
            assert!(
                (tau[j] - expected[j] - g[j]).abs() < 1e-6 * (1.0 + tau[j].abs()),
                "joint {j}: {} vs {}",
                tau[j],
                expected[j] + g[j]
            );
        }
    }

    #[test]
    fn the_feedforward_is_mass_matrix_times_acceleration_plus_gravity_with_the_payload_weight() {
        // What the episode computed before by the Jacobian sums, at several states.
        let panda = Panda::load().unwrap();
        let payload = Some((0.058, Vector3::new(0.0, 0.0, 0.0335)));
        for (k, (q, qdd)) in [
            (Q, [1.0, -2.0, 0.5, 3.0, -1.0, 2.0, 4.0]),
            ([0.0; DOF], [0.0; DOF]),
            (
                [-1.2, 0.9, -0.4, -1.1, 1.9, 3.0, -2.1],
                [-9.0, 12.0, -4.0, 7.0, 15.0, -20.0, 18.0],
            ),
        ]
        .into_iter()
        .enumerate()
        {
            for load in [None, payload] {
                let got = panda.feedforward_torques(&q, &qdd, load);
                let inertial = panda.mass_matrix(&q) * SVector::<f64, DOF>::from_column_slice(&qdd);
                let g = panda.gravity_torques(&q, load);
                for j in 0..DOF {
                    let want = g[j] + inertial[j];
                    assert!(
                        (got[j] - want).abs() <= 1e-10 * (1.0 + want.abs()),
                        "state {k}, payload {load:?}, joint {j}: {} vs {want}",
                        got[j]
                    );
                }
            }
        }
    }

    #[test]
    fn power_of_the_torques_is_the_rate_of_change_of_energy() {
        // Along q(t) = Q + a sin(w t): qd . tau = dE/dt (no friction, no other forces).
        let panda = Panda::load().unwrap();
        let amp = [0.4, 0.3, -0.5, 0.4, 0.6, -0.5, 0.8];
        let omega = [3.0, 2.0, 4.0, 2.5, 5.0, 3.5, 6.0];
        let state = |t: f64| {
            let mut q = Q;
            let mut qd = [0.0; DOF];
            let mut qdd = [0.0; DOF];
            for j in 0..DOF {
                let (s, c) = (omega[j] * t).sin_cos();
                q[j] += amp[j] * s;
                qd[j] = amp[j] * omega[j] * c;
                qdd[j] = -amp[j] * omega[j] * omega[j] * s;
            }
            (q, qd, qdd)
        };
        let payload = Some((0.058, Vector3::new(0.0, 0.0, 0.0335)));
        for &t in &[0.1, 0.37, 0.8] {
            let (q, qd, qdd) = state(t);
            let tau = panda.inverse_dynamics(&q, &qd, &qdd, payload);
            let power: f64 = tau.iter().zip(&qd).map(|(a, b)| a * b).sum();
            let dt = 1e-5;
            let e = |t: f64| {
                let (q, qd, _) = state(t);
                panda.energy(&q, &qd, payload)
            };
            let de = (e(t + dt) - e(t - dt)) / (2.0 * dt);
            // The velocity-product terms matter here: without them the balance fails.
            assert!(
                (power - de).abs() < 1e-4 * (1.0 + de.abs()),
                "t = {t}: power {power} W, dE/dt {de} W"
            );
        }
    }
}
