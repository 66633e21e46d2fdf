//! Paper-scale figures (ignored by default; they take a while on 2 cores):
//! `cargo test --release --test data_paper_scale -- --ignored --nocapture`
//! prints human generation speed, MCAP write/read times and file sizes.

use std::time::Instant;
use xembody::data::channels::{DT, ROBOT_DIM, STEPS};
use xembody::data::human::{self, HumanOptions};
use xembody::data::mcap::{read_dataset, write_dataset};
use xembody::data::{Dataset, Embodiment, ItemInfo, Trajectory};
use xembody::rng::Rng;

fn mib(path: &std::path::Path) -> f64 {
    std::fs::metadata(path).unwrap().len() as f64 / (1024.0 * 1024.0)
}

/// Smooth stand-in robot trajectories (the expert's come from the simulation): each
/// channel a random low-frequency sinusoid, so compression sees realistic structure.
fn robot_like(n: usize) -> Dataset {
    let mut trajectories = Vec::with_capacity(n);
    let mut info = Vec::with_capacity(n);
    for i in 0..n {
        let mut rng = Rng::for_item(1, i as u64);
        let p: Vec<(f64, f64, f64, f64)> = (0..ROBOT_DIM)
            .map(|_| {
                (
                    rng.range(-1.0, 1.0),
                    rng.range(0.1, 0.8),
                    rng.range(0.2, 1.5),
                    rng.range(0.0, 6.3),
                )
            })
            .collect();
        let values = (0..STEPS)
            .flat_map(|k| {
                p.iter()
                    .map(move |(o, a, f, ph)| (o + a * (f * k as f64 * DT + ph).sin()) as f32)
            })
            .collect();
        trajectories.push(Trajectory::new(Embodiment::Robot, DT, values).unwrap());
        info.push(ItemInfo::generated(
            i as u64,
            1,
            human::sample_task(&mut rng),
            true,
        ));
    }
    Dataset::new(trajectories, info).unwrap()
}

#[test]
#[ignore]
fn paper_scale_generation_and_mcap_io() {
    let dir = std::env::temp_dir().join(format!("xembody-paper-scale-{}", std::process::id()));
    let threads = rayon::current_num_threads();
    let options = HumanOptions {
        progress: false,
        ..HumanOptions::default()
    };
    let n = 10_000;
    let t = Instant::now();
    let humans = human::generate(n, 2026, &options).unwrap();
    let gen = t.elapsed().as_secs_f64();
    println!("human generation: {n} trajectories in {gen:.2} s = {:.0} trajectories/s (cpu, {threads} threads)", n as f64 / gen);

    let robots = robot_like(1_000);
    for (name, set) in [("human", &humans), ("robot", &robots)] {
        let path = dir.join(format!("{name}.mcap"));
        let t = Instant::now();
        write_dataset(&path, set).unwrap();
        let write = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let back = read_dataset(&path).unwrap();
        let read = t.elapsed().as_secs_f64();
        assert_eq!(&back, set);
        println!(
            "{name} MCAP: {} trajectories x {STEPS} frames, {:.1} MiB, write {write:.2} s, read {read:.2} s (cpu, {threads} threads)",
            set.len(),
            mib(&path)
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
