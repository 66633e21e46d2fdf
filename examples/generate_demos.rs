//! Generates human demonstrations with a trained behavior transformer and writes them as
//! an MCAP dataset; with `--to-robot`, runs the no-expert path (CycleVAE robot->human
//! prefix, transformer continuation, human->robot) and writes robot trajectories instead.
//!
//! cargo run --release --example generate_demos -- --checkpoint runs/behavior/checkpoint.safetensors \
//!     --out data/generated_human.mcap [--count 1000] [--prefixes data/human.mcap]
//! cargo run --release --example generate_demos -- --checkpoint runs/behavior/checkpoint.safetensors \
//!     --to-robot --cyclevae runs/cyclevae/checkpoint.safetensors --robot data/robot.mcap \
//!     --out data/generated_robot.mcap

use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;
use xembody::checkpoint::Checkpoint;
use xembody::cli::Args;
use xembody::data::human::{generate, HumanOptions};
use xembody::data::mcap::{read_dataset, write_dataset};
use xembody::data::{Dataset, Embodiment, ItemInfo, Trajectory, STEPS};
use xembody::model::{
    drift_report, robot_contexts, synthesize_batch, BehaviorTransformer, CycleVae, EmbodimentMap,
    Sampling, SynthesisOptions, DEFAULT_CONTEXT_POOL,
};
use xembody::{Device, Error, Result};

const FLAGS: &[(&str, &str)] = &[
    ("checkpoint", "behavior transformer checkpoint (default runs/behavior/checkpoint.safetensors)"),
    ("out", "output MCAP (default data/generated_human.mcap, or data/generated_robot.mcap with --to-robot)"),
    ("count", "demonstrations to generate (default 1000)"),
    ("prefixes", "human MCAP whose demos' first frames start the generation (default: synthetic demos)"),
    ("prefix-frames", "frames of each prefix kept (default 1)"),
    ("temperature", "sampling temperature; 0 = the predicted mean (default 1)"),
    ("seed", "seed of the sampling noise and of synthetic prefixes (default 0)"),
    ("to-robot", "no-expert path: robot starts -> CycleVAE -> transformer -> CycleVAE -> robot"),
    ("cyclevae", "CycleVAE checkpoint for --to-robot (default runs/cyclevae/checkpoint.safetensors)"),
    ("robot", "robot MCAP whose first frames are the initial states for --to-robot (default data/robot.mcap)"),
    ("chunk", "demonstrations per call, for the progress bar (default 250)"),
    ("device", "cpu | gpu | gpu-soft | auto (default: XEMBODY_DEVICE, else auto)"),
];

fn bar(n: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(n as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({per_sec}, eta {eta})")
    {
        bar.set_style(style);
    }
    bar.set_message(what.to_string());
    bar
}

fn main() -> Result<()> {
    let args = Args::from_env(FLAGS)?;
    if args.help_requested() {
        return Ok(());
    }
    let device = args.device()?;
    let model = BehaviorTransformer::load(
        &args.path("checkpoint", "runs/behavior/checkpoint.safetensors")?,
        &device,
    )?;
    let count: usize = args.get("count", 1000)?;
    let seed: u64 = args.get("seed", 0)?;
    let k: usize = args.get("prefix-frames", 1)?;
    let chunk: usize = args.get::<usize>("chunk", 250)?.max(1);
    let temperature: f32 = args.get("temperature", 1.0)?;
    let sampling = if temperature == 0.0 {
        Sampling::Mean
    } else {
        Sampling::Temperature(temperature)
    };
    if count == 0 || k == 0 || k >= STEPS {
        return Err(Error::invalid(
            "generate_demos",
            format!("need --count > 0 and --prefix-frames in 1..{STEPS}"),
        ));
    }

    if args.flag("to-robot") {
        let map = load_cyclevae(
            &args.path("cyclevae", "runs/cyclevae/checkpoint.safetensors")?,
            &device,
        )?;
        return to_robot(
            &args,
            &map,
            &model,
            &device,
            (count, k, chunk, seed),
            sampling,
        );
    }

    let source = match args.opt::<String>("prefixes")? {
        Some(p) => read_dataset(std::path::Path::new(&p))?,
        None => generate(count.min(2000), seed ^ 0x5EED, &HumanOptions::default())?,
    };
    if source.embodiment() != Embodiment::Human {
        return Err(Error::invalid("--prefixes", "is not a human dataset"));
    }
    let prefixes: Vec<Trajectory> = (0..count)
        .map(|i| source.trajectories()[i % source.len()].first_frames(k))
        .collect::<Result<_>>()?;
    println!(
        "generating {count} human demos ({k} prefix frame(s), {sampling:?}) on {}",
        device.describe()
    );
    let progress = bar(count, "generated");
    let started = Instant::now();
    let mut demos = Vec::with_capacity(count);
    for (c, part) in prefixes.chunks(chunk).enumerate() {
        demos.extend(model.generate_items(part, STEPS - k, sampling, seed, c * chunk)?);
        progress.inc(part.len() as u64);
    }
    progress.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{count} demos of {STEPS} steps in {secs:.2} s ({:.0} demos/s, {:.0}x faster than the {:.2} s a person takes, {})",
        count as f64 / secs,
        count as f64 * demos[0].duration() / secs,
        demos[0].duration(),
        device.describe()
    );
    println!("generated: {}", drift_report(&demos, k)?);
    let reference: Vec<Trajectory> = source.trajectories().iter().take(count).cloned().collect();
    println!(
        "reference (the prefix source's own demos): {}",
        drift_report(&reference, k)?
    );
    let info = (0..count)
        .map(|i| ItemInfo {
            index: i as u64,
            seed: Some(seed),
            task: None,
            success: false,
            ball: source.info()[i % source.len()].ball,
        })
        .collect();
    let out = args.path("out", "data/generated_human.mcap")?;
    write_dataset(&out, &Dataset::new(demos, info)?)?;
    println!("wrote {}", out.display());
    Ok(())
}

/// The CycleVAE of the no-expert path, from its checkpoint.
fn load_cyclevae(path: &std::path::Path, device: &Device) -> Result<CycleVae> {
    CycleVae::from_checkpoint(&Checkpoint::load(path)?, device)
}

/// The no-expert path for `count` robot starts (first frames of the --robot dataset, each
/// with a context toss from the same dataset).
fn to_robot(
    args: &Args,
    map: &impl EmbodimentMap,
    model: &BehaviorTransformer,
    device: &Device,
    (count, k, chunk, seed): (usize, usize, usize, u64),
    sampling: Sampling,
) -> Result<()> {
    let robot = read_dataset(&args.path("robot", "data/robot.mcap")?)?;
    if robot.embodiment() != Embodiment::Robot {
        return Err(Error::invalid("--robot", "is not a robot dataset"));
    }
    let first: Vec<Trajectory> = (0..count)
        .map(|i| robot.trajectories()[i % robot.len()].first_frames(1))
        .collect::<Result<_>>()?;
    // Each start goes to the CycleVAE as a robot toss from (nearly) that state, not held
    // still (see xembody::model::robot_context).
    let starts = robot_contexts(&first, &robot, DEFAULT_CONTEXT_POOL, seed)?;
    println!(
        "no-expert synthesis of {count} robot trajectories on {}",
        device.describe()
    );
    let progress = bar(count, "synthesized");
    let started = Instant::now();
    let mut robots = Vec::with_capacity(count);
    let mut humans = Vec::with_capacity(count);
    for (c, part) in starts.chunks(chunk).enumerate() {
        let options = SynthesisOptions {
            prefix_frames: k,
            sampling,
            first_item: c * chunk,
        };
        for s in synthesize_batch(map, model, part, &options, seed)? {
            humans.push(s.human);
            robots.push(s.robot);
        }
        progress.inc(part.len() as u64);
    }
    progress.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{count} robot trajectories in {secs:.2} s ({:.0} per s, {})",
        count as f64 / secs,
        device.describe()
    );
    println!(
        "drift of the intermediate human demos: {}",
        drift_report(&humans, k)?
    );
    let info = (0..count)
        .map(|i| ItemInfo {
            index: i as u64,
            seed: Some(seed),
            task: None,
            success: false,
            ball: None,
        })
        .collect();
    let out = args.path("out", "data/generated_robot.mcap")?;
    write_dataset(&out, &Dataset::new(robots, info)?)?;
    println!("wrote {}", out.display());
    Ok(())
}
