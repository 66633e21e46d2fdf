//! Panda kinematics: URDF forward kinematics against the modified-DH table, against the
//! rapier multibody, inverse kinematics, and a PD-held pose under gravity.

use nalgebra::{Isometry3, Matrix4, Vector3};
use xembody::sim::limits::{Q_MAX, Q_MIN};
use xembody::sim::world::SimWorld;
use xembody::sim::{Ball, Panda, DOF};

/// Franka's modified-DH table (a, d, alpha), joints 1..7 then the flange.
const DH: [(f64, f64, f64); 8] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.316, std::f64::consts::FRAC_PI_2),
    (0.0825, 0.0, std::f64::consts::FRAC_PI_2),
    (-0.0825, 0.384, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.0, std::f64::consts::FRAC_PI_2),
    (0.088, 0.0, std::f64::consts::FRAC_PI_2),
    (0.0, 0.107, 0.0),
];

/// Craig's link transform RotX(alpha) TransX(a) RotZ(theta) TransZ(d), written out.
fn craig(a: f64, d: f64, alpha: f64, theta: f64) -> Matrix4<f64> {
    let (ct, st, ca, sa) = (theta.cos(), theta.sin(), alpha.cos(), alpha.sin());
    Matrix4::new(
        ct,
        -st,
        0.0,
        a, //
        st * ca,
        ct * ca,
        -sa,
        -d * sa, //
        st * sa,
        ct * sa,
        ca,
        d * ca, //
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn dh_fk(q: &[f64; DOF]) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    for (i, (a, d, alpha)) in DH.iter().enumerate() {
        let theta = if i < DOF { q[i] } else { 0.0 };
        t *= craig(*a, *d, *alpha, theta);
    }
    t
}

fn configs() -> Vec<[f64; DOF]> {
    vec![
        [0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0],
        [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
        [0.3, 0.4, -0.5, -1.2, 0.7, 2.0, -1.0],
        [-1.5, 1.2, 2.0, -2.8, -2.0, 3.5, 2.5],
        [2.5, -1.7, -2.5, -0.5, 2.8, 0.1, -2.8],
    ]
}

#[test]
fn urdf_forward_kinematics_matches_modified_dh() {
    let panda = Panda::load().unwrap();
    for q in configs() {
        let expected = dh_fk(&q);
        let got = panda.forward_kinematics(&q).to_homogeneous();
        let err = (expected - got).abs().max();
        assert!(
            err < 1e-12,
            "q = {q:?}: |DH - URDF| = {err:e}\n{expected}\n{got}"
        );
    }
    // A closed form: at q = 0 (joint 4 at its bound -0.0698 set to 0 here only for the check)
    // the flange sits at x = a4 + a5 + a7 = 0.088, z = d1 + d3 + d5 - d_flange = 0.926.
    let zero = panda.forward_kinematics(&[0.0; DOF]);
    assert!((zero.translation.vector - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12);
}

#[test]
fn shipped_urdf_limits_are_the_datasheet_ones() {
    let panda = Panda::load().unwrap();
    for (i, l) in panda.limits().iter().enumerate() {
        assert_eq!((l.lower, l.upper), (Q_MIN[i], Q_MAX[i]), "joint {}", i + 1);
    }
    assert_eq!(panda.limits()[3].upper, -0.0698);
    // Gaz et al. link masses (1.. 7) sum to 16.06 kg; plus 0.1 kg adapter and 0.5 kg hand.
    assert!(
        (panda.moving_mass() - (16.062132 + 0.6)).abs() < 1e-9,
        "{}",
        panda.moving_mass()
    );
}

#[test]
fn forward_kinematics_equals_rapier_link_poses_after_stepping() {
    let panda = Panda::load().unwrap();
    for q in &configs()[1..] {
        let mut sim = SimWorld::new(&panda, Ball::Tennis, q, 1e-3).unwrap();
        // Hold the pose with the motors and step a little.
        let tau = panda.gravity_torques(q, None);
        sim.command(q, &[0.0; DOF], &tau).unwrap();
        for _ in 0..20 {
            sim.step();
        }
        let (q_sim, _) = sim.joint_state().unwrap();
        let frames = panda.frames(&q_sim);
        for (k, frame) in frames.iter().enumerate() {
            let rapier = sim.link_pose(k).unwrap();
            let dp = (rapier.translation.vector - frame.translation.vector).norm();
            let dr = rapier.rotation.angle_to(&frame.rotation);
            assert!(
                dp < 2e-5 && dr < 1e-4,
                "link {k} at q = {q_sim:?}: {dp:e} m, {dr:e} rad"
            );
        }
        let flange = sim.link_pose(8).unwrap();
        let fk: Isometry3<f64> = panda.forward_kinematics(&q_sim);
        assert!((flange.translation.vector - fk.translation.vector).norm() < 2e-5);
    }
}

#[test]
fn pd_with_gravity_feedforward_holds_a_pose() {
    let panda = Panda::load().unwrap();
    let q = [0.2, 0.3, -0.2, -1.8, 0.1, 2.0, 0.5];
    let mut sim = SimWorld::new(&panda, Ball::Light, &q, 1e-3).unwrap();
    let tau = panda.gravity_torques(&q, None);
    for _ in 0..1000 {
        sim.command(&q, &[0.0; DOF], &tau).unwrap();
        sim.step();
    }
    let (q_sim, qd) = sim.joint_state().unwrap();
    for i in 0..DOF {
        assert!(
            (q_sim[i] - q[i]).abs() < 5e-3,
            "joint {} drifted to {} from {}",
            i + 1,
            q_sim[i],
            q[i]
        );
        assert!(
            qd[i].abs() < 1e-2,
            "joint {} still moving at {} rad/s",
            i + 1,
            qd[i]
        );
    }
    // Without the feedforward the PD alone sags by about tau_g / kp at the shoulder.
    let mut sag = SimWorld::new(&panda, Ball::Light, &q, 1e-3).unwrap();
    for _ in 0..1000 {
        sag.command(&q, &[0.0; DOF], &[0.0; DOF]).unwrap();
        sag.step();
    }
    let (q_sag, _) = sag.joint_state().unwrap();
    let expected = -tau[1] / 600.0;
    assert!(
        ((q_sag[1] - q[1]) - expected).abs() < 0.3 * expected.abs() + 2e-3,
        "sag {} vs {}",
        q_sag[1] - q[1],
        expected
    );
}

#[test]
fn inverse_kinematics_recovers_poses_within_limits() {
    let panda = Panda::load().unwrap();
    let seed = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.0];
    for q in &configs()[1..4] {
        let target = panda.forward_kinematics(q);
        let sol = panda.inverse_kinematics(&target, &seed).unwrap();
        assert!(panda.within_limits(&sol));
        let got = panda.forward_kinematics(&sol);
        assert!((got.translation.vector - target.translation.vector).norm() < 1e-4);
        assert!(got.rotation.angle_to(&target.rotation) < 1e-3);
    }
    // Out of reach (2 m away): a clear error, not a wrong answer.
    let far = Isometry3::translation(2.0, 0.0, 0.5);
    let err = panda
        .inverse_kinematics(&far, &seed)
        .unwrap_err()
        .to_string();
    assert!(err.contains("did not converge"), "{err}");
}

#[test]
fn jacobian_matches_finite_differences() {
    let panda = Panda::load().unwrap();
    let q = [0.3, 0.4, -0.5, -1.2, 0.7, 2.0, -1.0];
    let tool = panda.hand_mount();
    let j = panda.jacobian(&q, &tool);
    let h = 1e-6;
    for i in 0..DOF {
        let mut qp = q;
        qp[i] += h;
        let mut qm = q;
        qm[i] -= h;
        let pp = (panda.forward_kinematics(&qp) * tool).translation.vector;
        let pm = (panda.forward_kinematics(&qm) * tool).translation.vector;
        let fd = (pp - pm) / (2.0 * h);
        assert!(
            (fd - j.fixed_view::<3, 1>(0, i)).norm() < 1e-6,
            "column {i}"
        );
    }
}
