//! The catch rule in the rapier world: a ball that passes within the catch radius of the
//! cup without touching the hand is not caught; the same hand catches a ball dropped into
//! the cup.

use nalgebra::{Point3, Vector3};
use xembody::data::TaskParams;
use xembody::rng::Rng;
use xembody::sim::expert::plan;
use xembody::sim::hand::{capture_center, within_grasp, GraspEvent, GraspLatch, CATCH_RADIUS};
use xembody::sim::panda::GRAVITY;
use xembody::sim::world::SimWorld;
use xembody::sim::{Ball, Panda, DOF};

/// What happened while the hand, holding the expert's start posture, was closing on a
/// ball thrown at t = 0 from `start_from_cup` (world axes, from the cup centre) with
/// `velocity`, until it had passed the cup (at most 0.2 s).
struct Pass {
    grasped: bool,
    touched_palm: bool,
    touched_arm: bool,
    closest_to_cup: f64,
}

fn throw(ball: Ball, start_from_cup: Vector3<f64>, velocity: Vector3<f64>) -> Pass {
    let panda = Panda::shipped().unwrap();
    let task = TaskParams::sample(&mut Rng::for_item(3, 0), ball);
    let first = plan(panda, &task).unwrap().trajectory.frame(0).to_vec();
    let q: [f64; DOF] = std::array::from_fn(|j| first[j] as f64);
    let mut sim = SimWorld::new(panda, ball, &q, 1e-3).unwrap();
    sim.release();
    let cup = capture_center(ball);
    let cup_world = sim.palm_pose() * Point3::from(cup);
    sim.set_ball_state(&(cup_world.coords + start_from_cup), &velocity)
        .unwrap();
    // The fingers started closing 50 ms before the throw: they can grasp from 50 ms to
    // 250 ms after it, which spans the whole pass over the palm.
    let mut latch = GraspLatch::new(false);
    latch.update(-0.05, 1.0, false);
    let tau = panda.gravity_torques(&q, None);
    let mut pass = Pass {
        grasped: false,
        touched_palm: false,
        touched_arm: false,
        closest_to_cup: f64::INFINITY,
    };
    for k in 0..200 {
        let t = k as f64 * 1e-3;
        let in_palm_frame = sim.palm_pose().inverse() * Point3::from(sim.ball_position());
        let from_cup = (in_palm_frame.coords - cup).norm();
        // The pass is over once the ball, having come within the catch radius, is 5 mm
        // beyond it again: past the cup the ball goes on into the hand's far side.
        if pass.closest_to_cup < CATCH_RADIUS && from_cup > CATCH_RADIUS + 0.005 {
            break;
        }
        let contacts = sim.ball_contacts();
        pass.touched_palm |= contacts.palm;
        pass.touched_arm |= contacts.arm;
        pass.closest_to_cup = pass.closest_to_cup.min(from_cup);
        if let GraspEvent::Grasp = latch.update(t, 1.0, within_grasp(contacts.palm, from_cup)) {
            pass.grasped = true;
            break;
        }
        sim.command(&q, &[0.0; DOF], &tau).unwrap();
        sim.step();
    }
    pass
}

#[test]
fn a_ball_passing_two_centimetres_above_the_cup_without_contact_is_not_caught() {
    for ball in Ball::ALL {
        // Sideways at 2 m/s from the side away from the arm (the arm comes from the base
        // at y = 0, the cup is at y = 0.2 m), its apex 2 cm above the cup centre at
        // t = 0.1 s: over the palm it stays within a few millimetres of that height.
        let (speed, t_apex, rise) = (2.0, 0.1, 0.02);
        let vz = GRAVITY * t_apex;
        let start = Vector3::new(0.0, speed * t_apex, rise - vz * vz / (2.0 * GRAVITY));
        let pass = throw(ball, start, Vector3::new(0.0, -speed, vz));
        assert!(!pass.touched_arm, "{ball:?}: the pass hit the arm");
        assert!(
            pass.closest_to_cup < CATCH_RADIUS && pass.closest_to_cup > 0.015,
            "{ball:?}: closest {} m",
            pass.closest_to_cup
        );
        assert!(!pass.touched_palm, "{ball:?}: the pass touched the palm");
        assert!(!pass.grasped, "{ball:?}: caught without contact");
        // The same closing hand catches the ball dropped into the cup from 3 cm.
        let drop = throw(ball, Vector3::new(0.0, 0.0, 0.03), Vector3::zeros());
        assert!(
            drop.touched_palm && drop.grasped,
            "{ball:?}: drop not caught"
        );
    }
}
