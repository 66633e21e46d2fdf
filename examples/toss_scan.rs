//! Scans cup positions for the toss line that uses the Panda's limits least.
//!
//! cargo run --release --example toss_scan
use xembody::sim::toss_line::TossLine;
use xembody::sim::{Ball, Panda};

fn main() -> std::process::ExitCode {
    xembody::cli::finish("toss_scan", run())
}

fn run() -> xembody::Result<()> {
    let panda = Panda::shipped()?;
    for x in [0.45, 0.55, 0.65, 0.75] {
        for y in [-0.2, 0.0, 0.2] {
            for z in [0.3, 0.45, 0.6] {
                let p = nalgebra::Vector3::new(x, y, z);
                match TossLine::search(panda, Ball::Tennis, &p) {
                    Ok(l) => println!(
                        "{x:.2} {y:.2} {z:.2}: use {:.3}, yaw {:.2}, {:.1} m/s^2, {:.2} m/s",
                        l.design_use,
                        l.yaw,
                        l.acceleration_capability(0.95),
                        l.speed_capability(0.95)
                    ),
                    Err(e) => println!("{x:.2} {y:.2} {z:.2}: {e}"),
                }
            }
        }
    }
    Ok(())
}
