//! `xembody expert-generate`: the scripted robot expert's acceptance rate and speed.

use super::Run;
use crate::error::Result;
use crate::sim::cartesian_limits::{flange_peaks, FlangePeaks, ROTATION_MAX, TRANSLATION_MAX};
use crate::sim::expert::{expert_line, generate};
use crate::sim::limits::check;
use crate::sim::{Ball, LimitKind, Panda};
use clap::Parser;

/// Arguments of `expert-generate`.
#[derive(Clone, Debug, Parser)]
#[command(
    about = "Generates robot expert trajectories (in memory) and reports the acceptance rate per ball, the generation speed, the toss line, the peak use of every joint limit and the flange's Cartesian peaks"
)]
pub struct ExpertGenerateArgs {
    /// Trajectories to generate.
    #[arg(default_value_t = 100)]
    pub count: usize,
    /// Seed of the tasks.
    #[arg(default_value_t = 1)]
    pub seed: u64,
}

impl Run for ExpertGenerateArgs {
    fn run(self) -> Result<()> {
        crate::limits::positive_at_most(
            "--count",
            self.count,
            crate::limits::MAX_GENERATED,
            "MAX_GENERATED",
        )?;
        let panda = Panda::shipped()?;
        let line = expert_line(panda)?;
        println!(
            "toss line (both balls): yaw {:.3} rad, anchor {:?}, direction {:?} rad/m, design use {:.3}, capability {:.1} m/s^2 / {:.2} m/s at 95 %",
            line.yaw,
            line.anchor,
            line.direction,
            line.design_use,
            line.acceleration_capability(0.95),
            line.speed_capability(0.95)
        );
        let (items, stats) = generate(self.count, &Ball::ALL, self.seed)?;
        println!("{} trajectories of 128 frames", items.len());
        println!("{}", stats.summary());
        // Peak use of each limit, per joint, over the accepted trajectories.
        let mut peak = [[0.0f64; 7]; 6];
        let mut passed = 0;
        let mut flange = FlangePeaks::default();
        for item in &items {
            flange = flange.max(&flange_peaks(panda, &item.trajectory)?);
            let report = check(&item.trajectory, item.task.ball)?;
            passed += usize::from(report.ok());
            for (k, row) in report.peak_ratio_per_joint.iter().enumerate() {
                for j in 0..7 {
                    peak[k][j] = peak[k][j].max(row[j]);
                }
            }
        }
        println!(
            "{passed} of {} pass the limit check unchanged; peak use per joint (1 = at the limit):",
            items.len()
        );
        for (k, kind) in LimitKind::ALL.iter().enumerate() {
            let cells: Vec<String> = peak[k].iter().map(|v| format!("{v:.3}")).collect();
            println!("  {:<13} {}", kind.name(), cells.join(" "));
        }
        let ratios = flange.ratios();
        println!("flange (libfranka's Cartesian limits), peak over the trajectories:");
        for (name, peaks, limits, ratio, unit) in [
            (
                "translation",
                flange.translation,
                TRANSLATION_MAX,
                ratios[0],
                "m",
            ),
            ("rotation", flange.rotation, ROTATION_MAX, ratios[1], "rad"),
        ] {
            println!(
                "  {name:<11} speed {:.2} {unit}/s ({:.2} of {}), acceleration {:.1} {unit}/s^2 ({:.2} of {}), jerk {:.0} {unit}/s^3 ({:.3} of {})",
                peaks[0], ratio[0], limits[0], peaks[1], ratio[1], limits[1], peaks[2], ratio[2], limits[2]
            );
        }
        Ok(())
    }
}
