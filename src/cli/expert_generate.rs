//! `xembody expert-generate`: the scripted robot expert's acceptance rate and speed.

use super::Run;
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::pipeline::expert_shard::{
    expert_dataset, generate_expert_shard, merge_expert_shards, EXPERT_FILE,
};
use crate::pipeline::shard::ShardSpec;
use crate::sim::cartesian_limits::{flange_peaks, FlangePeaks, ROTATION_MAX, TRANSLATION_MAX};
use crate::sim::expert::{expert_line, generate};
use crate::sim::limits::check;
use crate::sim::{Ball, LimitKind, Panda};
use clap::Parser;
use std::path::PathBuf;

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
    /// Also write the trajectories to OUT/expert.mcap.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Make only shard INDEX/COUNT (0-based) of the expert's attempts, in
    /// --out/shard-INDEX-of-COUNT; `--merge` then writes --out/expert.mcap.
    #[arg(long, requires = "out", conflicts_with = "merge")]
    pub shard: Option<ShardSpec>,
    /// Combine the shard folders in --out into the expert.mcap an unsharded run writes,
    /// and report on the merged trajectories.
    #[arg(long, requires = "out")]
    pub merge: bool,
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
        let out = self.out.clone().unwrap_or_default();
        let items: Vec<(Trajectory, Ball)> = if self.merge {
            let set = merge_expert_shards(&out)?;
            println!(
                "merged {} trajectories from the shards into {}",
                set.len(),
                out.join(EXPERT_FILE).display()
            );
            let balls = set
                .info()
                .iter()
                .map(|i| {
                    i.task.map(|t| t.ball).ok_or_else(|| {
                        Error::format(out.join(EXPERT_FILE), "an expert item without its task")
                    })
                })
                .collect::<Result<Vec<Ball>>>()?;
            set.trajectories().iter().cloned().zip(balls).collect()
        } else if let Some(shard) = self.shard {
            let m = generate_expert_shard(self.count, self.seed, shard, &out)?;
            println!(
                "shard {}/{}: expert attempts {:?} ({} accepted) in {}",
                shard.index,
                shard.count,
                m.attempts,
                m.accepted,
                shard.folder(&out).display()
            );
            return Ok(());
        } else {
            let (items, stats) = generate(self.count, &Ball::ALL, self.seed)?;
            println!("{} trajectories of 128 frames", items.len());
            println!("{}", stats.summary());
            if let Some(out) = &self.out {
                let path = out.join(EXPERT_FILE);
                crate::data::mcap::write_dataset(&path, &expert_dataset(&items, self.seed)?)?;
                println!("wrote {}", path.display());
            }
            items
                .into_iter()
                .map(|i| (i.trajectory, i.task.ball))
                .collect()
        };
        limit_report(panda, &items)
    }
}

/// The peak use of every joint limit and the flange's Cartesian peaks over `items`.
fn limit_report(panda: &Panda, items: &[(Trajectory, Ball)]) -> Result<()> {
    // Peak use of each limit, per joint, over the accepted trajectories.
    let mut peak = [[0.0f64; 7]; 6];
    let mut passed = 0;
    let mut flange = FlangePeaks::default();
    for (trajectory, ball) in items {
        flange = flange.max(&flange_peaks(panda, trajectory)?);
        let report = check(trajectory, *ball)?;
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
