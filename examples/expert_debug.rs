//! Plans and runs a few expert tosses and prints what happened (a development aid).
//!
//! cargo run --release --example expert_debug -- [N]
use clap::Parser;
use xembody::data::TaskParams;
use xembody::rng::Rng;
use xembody::sim::expert::plan;
use xembody::sim::{Ball, Episode, EpisodeOptions, Panda};

/// Plans and runs a few expert tosses and prints what happened.
#[derive(Parser)]
struct Args {
    /// Tosses to run.
    #[arg(default_value_t = 4)]
    tosses: u64,
}

fn main() -> std::process::ExitCode {
    xembody::cli::finish("expert_debug", run())
}

fn run() -> xembody::Result<()> {
    let Args { tosses: n } = Args::parse();
    let panda = Panda::shipped()?;
    let l = xembody::sim::expert::expert_line(panda)?;
    println!("toss line: use {:.3}, yaw {:.3} rad", l.design_use, l.yaw);
    for delta in [-0.05, 0.05] {
        let (slope, tilt) = offset_sensitivity(panda, Ball::Tennis, delta)?;
        println!("offset {delta}: path slope {slope:.4}, palm tilt {tilt:.4} rad");
    }
    for j in 0..n {
        let seed = std::env::var("XEMBODY_SEED")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        let mut rng = Rng::for_item(seed, j);
        let ball = match std::env::var("XEMBODY_BALL").as_deref() {
            Ok("tennis") => Ball::Tennis,
            Ok("light") => Ball::Light,
            _ => Ball::ALL[(j % 2) as usize],
        };
        let task = TaskParams::sample(&mut rng, ball);
        let p = match plan(panda, &task) {
            Ok(p) => p,
            Err(e) => {
                println!("{j}: plan failed: {e}");
                continue;
            }
        };
        println!(
            "{j}: {} v {:.3} lift {:.3} phase {:.3}: release t {:.3} at {:?} v {:?}; catch t {:.3} at {:?}",
            ball.name(), task.release_speed, task.release_lift, task.release_phase,
            p.release_time, p.release_point.as_slice(), p.release_velocity.as_slice(), p.catch_time, p.catch_point.as_slice()
        );
        println!("   planned catch offset {:.4} m", p.catch_offset);
        let (a, b) = (p.trajectory.frame(127), p.trajectory.frame(126));
        println!(
            "   end motion per frame {:.5}",
            (0..7).map(|k| (a[k] - b[k]).abs()).fold(0.0f32, f32::max)
        );
        use xembody::sim::perturbation as pert;
        let traj = match std::env::var("XEMBODY_PERTURB").as_deref() {
            Ok("offset") => pert::joint_offset(&p.trajectory, 0.05)?,
            Ok("ma") => pert::moving_average(&p.trajectory, 5)?,
            Ok("delay") => pert::delay(&p.trajectory, 4)?,
            _ => p.trajectory.clone(),
        };
        let out = Episode::run(&traj, ball, &EpisodeOptions::default())?;
        println!(
            "   success {} failure {:?} aborted {:?}\n   release {:?} apex {:?} flight {:.3} rise {:.3} catch {:?} err {:?} held {} touched table {} arm {}\n   {}",
            out.success, out.failure, out.aborted.as_ref().map(|v| v.to_string()), out.release_time, out.apex_above_release,
            out.longest_flight, out.rise_in_palm, out.catch_time, out.catch_position_error, out.held_at_end,
            out.touched_table_or_floor, out.touched_arm, out.limits
        );
        if std::env::var("XEMBODY_JOINTS").is_ok() {
            for f in (0..128).step_by(4) {
                let e = out.executed.frame(f);
                let c = traj.frame(f);
                let d: Vec<String> = (0..7).map(|k| format!("{:+.3}", e[k] - c[k])).collect();
                let cs: Vec<String> = (0..9).map(|k| format!("{:.3}", c[k])).collect();
                println!("   f {f} cmd {} err {}", cs.join(" "), d.join(" "));
            }
        }
        if j == 1 {
            let tool = xembody::sim::expert::cup_tool(panda, ball);
            for f in 40..80 {
                let fr = out.executed.frame(f);
                let q: [f64; 7] = std::array::from_fn(|k| fr[k] as f64);
                let cup = (panda.forward_kinematics(&q) * tool).translation.vector;
                let b = nalgebra::Vector3::new(fr[9] as f64, fr[10] as f64, fr[11] as f64);
                let d = b - cup;
                let planned = p.trajectory.frame(f);
                println!(
                    "   t {:.2} s1 {:.2} cup z {:.4} ball-cup [{:.4} {:.4} {:.4}] planned ball z {:.4}",
                    f as f64 * 0.02, fr[7], cup.z, d.x, d.y, d.z, planned[11]
                );
            }
        }
    }
    Ok(())
}

/// Slope and tilt of the toss line's cup path with every joint offset by `delta`.
#[allow(dead_code)]
pub fn offset_sensitivity(panda: &Panda, ball: Ball, delta: f64) -> xembody::Result<(f64, f64)> {
    let line = xembody::sim::expert::expert_line(panda)?;
    let tool = xembody::sim::expert::cup_tool(panda, ball);
    let q: [f64; 7] = std::array::from_fn(|j| line.anchor[j] + delta);
    let jac = panda.jacobian(&q, &tool);
    let d = nalgebra::SVector::<f64, 7>::from_column_slice(&line.direction);
    let v = jac * d;
    let n = (panda.forward_kinematics(&q) * tool).rotation * nalgebra::Vector3::z();
    Ok((v[0].hypot(v[1]) / v[2], n.z.acos()))
}
