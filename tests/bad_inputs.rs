//! The bad-input corpus: damaged and crafted checkpoints, absurd flags, and property
//! tests that feed random bit flips, truncations, overwrites and length-field edits of
//! valid MCAP datasets and checkpoints to the readers. Every input is made here, by the
//! test; every refusal must name the file (or flag) and the reason, and a damaged file
//! is either refused or reads back bit-identical: never a panic, an abort or other
//! numbers.
//!
//! The long form (`cargo test --release --test bad_inputs -- --ignored`) runs 10^6
//! damaged files (`XEMBODY_DAMAGE_CASES` changes the count).

use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use xembody::checkpoint::Checkpoint;
use xembody::cli::Cli;
use xembody::cli::Run;
use xembody::data::channels::{DT, ROBOT_DIM, STEPS};
use xembody::data::human::{self, HumanOptions};
use xembody::data::mcap::{read_dataset_bytes, write_dataset};
use xembody::data::{Dataset, Embodiment, ItemInfo, NormStats, TaskParams, Trajectory};
use xembody::model::{BehaviorConfig, BehaviorTransformer, CycleVae, CycleVaeConfig};
use xembody::rng::Rng;
use xembody::sim::limits::{Q_MAX, Q_MIN};
use xembody::sim::Ball;
use xembody::Device;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("xembody-bad-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Asserts that `result` is an error whose message names `file` and contains every
/// one of `reasons`.
fn assert_refused<T: std::fmt::Debug>(result: xembody::Result<T>, file: &str, reasons: &[&str]) {
    let message = result.expect_err("bad input accepted").to_string();
    assert!(message.contains(file), "does not name {file}: {message}");
    for r in reasons {
        assert!(message.contains(r), "does not say {r:?}: {message}");
    }
}

// ---------------------------------------------------------------------------------
// Valid inputs the damage is done to.

/// Two robot episodes inside the joint limits, with and without task metadata.
fn robot_dataset() -> Dataset {
    let mut rng = Rng::new(3);
    let mut trajectories = Vec::new();
    let mut info = Vec::new();
    for i in 0..2 {
        let values: Vec<f32> = (0..STEPS * ROBOT_DIM)
            .map(|k| match k % ROBOT_DIM {
                c @ 0..=6 => rng.range(Q_MIN[c], Q_MAX[c]) as f32,
                7 | 8 => rng.range(0.0, 1.0) as f32,
                _ => rng.range(-0.5, 1.5) as f32,
            })
            .collect();
        trajectories.push(Trajectory::new(Embodiment::Robot, DT, values).unwrap());
        let task = TaskParams::sample(&mut rng, Ball::ALL[i]);
        info.push(if i == 0 {
            ItemInfo::generated(7, 42, task, true)
        } else {
            ItemInfo {
                index: 8,
                seed: None,
                task: None,
                success: false,
                ball: Some(Ball::Tennis),
            }
        });
    }
    Dataset::new(trajectories, info).unwrap()
}

fn human_dataset() -> Dataset {
    let options = HumanOptions {
        progress: false,
        ..HumanOptions::default()
    };
    human::generate(1, 5, &options).unwrap()
}

fn mcap_bytes(set: &Dataset, name: &str) -> Vec<u8> {
    let path = temp_dir(name).join("clean.mcap");
    write_dataset(&path, set).unwrap();
    std::fs::read(path).unwrap()
}

/// A small behavior transformer (a few thousand weights, so that a million damaged
/// copies are quick) and its checkpoint's bytes.
fn behavior_checkpoint() -> &'static (BehaviorTransformer, Vec<u8>) {
    static CK: OnceLock<(BehaviorTransformer, Vec<u8>)> = OnceLock::new();
    CK.get_or_init(|| {
        let config = BehaviorConfig {
            d_model: 8,
            layers: 1,
            heads: 2,
            mlp_width: 8,
            context: 4,
        };
        let stats = human_dataset().stats().clone();
        let model = BehaviorTransformer::new(config, stats, 1, &Device::cpu()).unwrap();
        let mut ck = Checkpoint::new();
        model.save_into(&mut ck).unwrap();
        let path = temp_dir("behavior-ck").join("clean.safetensors");
        ck.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        (model, bytes)
    })
}

fn tiny_cyclevae_config() -> CycleVaeConfig {
    CycleVaeConfig {
        hidden: vec![16],
        latent: 4,
        map_hidden: 8,
        top_k: 2,
        ..CycleVaeConfig::default()
    }
}

/// A small CycleVAE's checkpoint, saved through the model's own writer.
fn cyclevae_checkpoint() -> Checkpoint {
    let robot = robot_dataset();
    let model = CycleVae::new(
        tiny_cyclevae_config(),
        human_dataset().stats().clone(),
        robot.stats().clone(),
        2,
        &Device::cpu(),
    )
    .unwrap();
    let mut ck = Checkpoint::new();
    model.save_into(&mut ck).unwrap();
    ck
}

/// `ck` with its metadata `key` (JSON) edited by `edit`, saved to `dir/name` (with a
/// valid CRC: these are crafted files, not damaged ones).
fn crafted(
    ck: &Checkpoint,
    key: &str,
    edit: impl FnOnce(&mut serde_json::Value),
    dir: &Path,
    name: &str,
) -> PathBuf {
    let mut json: serde_json::Value = serde_json::from_str(ck.meta(key).unwrap()).unwrap();
    edit(&mut json);
    let mut out = ck.clone();
    out.set_meta(key, json.to_string());
    let path = dir.join(name);
    out.save(&path).unwrap();
    path
}

// ---------------------------------------------------------------------------------
// Crafted and damaged checkpoints.

#[test]
fn checkpoint_configs_with_absurd_sizes_are_refused_before_allocating() {
    let dir = temp_dir("ck-sizes");
    let ck = cyclevae_checkpoint();
    let dev = Device::cpu();
    type Case = (
        &'static str,
        fn(&mut serde_json::Value),
        &'static [&'static str],
    );
    let cases: [Case; 4] = [
        // The review's case: a hidden width of 4e9 aborted allocating 63 TB.
        (
            "width.safetensors",
            |j| j["hidden"][0] = 4_000_000_000u64.into(),
            &["MAX_LAYER_WIDTH"],
        ),
        (
            "params.safetensors",
            |j| j["hidden"] = serde_json::json!([60000, 60000]),
            &["MAX_PARAMETERS"],
        ),
        (
            "steps.safetensors",
            |j| j["steps"] = u64::MAX.into(),
            &["MAX_FRAMES"],
        ),
        (
            "negative-kl.safetensors",
            |j| j["kl_weight"] = (-5.0).into(),
            &["kl_weight", "non-negative"],
        ),
    ];
    for (name, edit, reasons) in cases {
        let path = crafted(&ck, "cyclevae.config", edit, &dir, name);
        assert_refused(CycleVae::load(&path, &dev), name, reasons);
    }
    let (_, bytes) = behavior_checkpoint();
    let behavior = Checkpoint::from_bytes(Path::new("b"), bytes).unwrap();
    let path = crafted(
        &behavior,
        "behavior.config",
        |j| j["d_model"] = 4_000_000_000u64.into(),
        &dir,
        "d-model.safetensors",
    );
    assert_refused(
        BehaviorTransformer::load(&path, &dev),
        "d-model.safetensors",
        &["d_model", "MAX_LAYER_WIDTH"],
    );
}

#[test]
fn normalisation_that_is_not_positive_and_finite_is_refused() {
    let dir = temp_dir("ck-norm");
    let ck = cyclevae_checkpoint();
    let dev = Device::cpu();
    type Case = (&'static str, fn(&mut serde_json::Value));
    let cases: [Case; 3] = [
        ("negative.safetensors", |j| j["std"][3] = (-0.2).into()),
        ("zero.safetensors", |j| j["std"][0] = 0.0.into()),
        ("nan-mean.safetensors", |j| {
            j["mean"][11] = serde_json::Value::Null
        }),
    ];
    for (name, edit) in cases {
        let path = crafted(&ck, "norm.robot", edit, &dir, name);
        let reasons: &[&str] = if name.starts_with("nan") {
            &["norm.robot"]
        } else {
            &["norm.robot", "channel", "finite and positive"]
        };
        assert_refused(CycleVae::load(&path, &dev), name, reasons);
    }
}

#[test]
fn damaged_weights_and_mismatched_checkpoints_are_refused_naming_file_and_tensor() {
    let dir = temp_dir("ck-weights");
    let ck = cyclevae_checkpoint();
    let dev = Device::cpu();
    let weight = ck
        .names()
        .find(|n| n.ends_with("weight"))
        .unwrap()
        .to_string();
    let (shape, values) = ck.values(&weight).unwrap();
    let (shape, values) = (shape.to_vec(), values.to_vec());

    let mut nan = ck.clone();
    let mut poisoned = values.clone();
    poisoned[5] = f32::NAN;
    nan.put_values(weight.clone(), &shape, poisoned).unwrap();
    nan.save(&dir.join("nan.safetensors")).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("nan.safetensors"), &dev),
        "nan.safetensors",
        &[&weight, "element 5", "finite"],
    );

    let mut misshapen = ck.clone();
    misshapen
        .put_values(weight.clone(), &[values.len()], values.clone())
        .unwrap();
    misshapen.save(&dir.join("shape.safetensors")).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("shape.safetensors"), &dev),
        "shape.safetensors",
        &[&weight],
    );

    // A behavior transformer's checkpoint is not a CycleVAE's.
    let (_, bytes) = behavior_checkpoint();
    std::fs::write(dir.join("behavior.safetensors"), bytes).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("behavior.safetensors"), &dev),
        "behavior.safetensors",
        &["not a CycleVAE checkpoint"],
    );

    // A flipped bit in a weight and a changed digit in the config: the CRC refuses both.
    let path = dir.join("clean.safetensors");
    ck.save(&path).unwrap();
    let clean = std::fs::read(&path).unwrap();
    let mut flipped = clean.clone();
    let last = flipped.len() - 3;
    flipped[last] ^= 0x10;
    std::fs::write(dir.join("flipped.safetensors"), &flipped).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("flipped.safetensors"), &dev),
        "flipped.safetensors",
        &["CRC"],
    );
    let text = String::from_utf8_lossy(&clean).to_string();
    let at = text
        .find("\\\"latent\\\":4")
        .expect("the config in the header")
        + 11;
    let mut digit = clean.clone();
    digit[at] = b'5';
    std::fs::write(dir.join("digit.safetensors"), &digit).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("digit.safetensors"), &dev),
        "digit.safetensors",
        &["CRC"],
    );

    // Not a checkpoint at all, and a truncated one.
    let mcap = mcap_bytes(&robot_dataset(), "ck-mcap");
    std::fs::write(dir.join("data.safetensors"), &mcap).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("data.safetensors"), &dev),
        "data.safetensors",
        &["not a safetensors file"],
    );
    std::fs::write(dir.join("cut.safetensors"), &clean[..clean.len() / 2]).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("cut.safetensors"), &dev),
        "cut.safetensors",
        &["safetensors"],
    );
    // Written elsewhere, without the CRC: refused by the model loader, readable on
    // purpose.
    let mut bare = clean.clone();
    let key = text.find("xembody.crc32").unwrap();
    bare[key] = b'y';
    std::fs::write(dir.join("foreign.safetensors"), &bare).unwrap();
    assert_refused(
        CycleVae::load(&dir.join("foreign.safetensors"), &dev),
        "foreign.safetensors",
        &["no content CRC"],
    );
    assert!(Checkpoint::load_unverified(&dir.join("foreign.safetensors")).is_ok());
}

// ---------------------------------------------------------------------------------
// Absurd flags.

/// Runs `args` as the `xembody` command line and returns the error it must end in.
fn refused_command(args: &[&str]) -> String {
    let cli = <Cli as clap::Parser>::try_parse_from(args).expect("the flags parse");
    match cli.command.run() {
        Ok(()) => panic!("{args:?} succeeded"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn absurd_sizes_and_weights_in_flags_are_refused_naming_the_flag_and_the_bound() {
    let dir = temp_dir("flags");
    let out = dir.join("run");
    let out = out.to_str().unwrap();
    let cases: [(&[&str], &[&str]); 8] = [
        (
            &["train-cyclevae", "--batch", "100000000"],
            &["--batch", "MAX_BATCH"],
        ),
        (
            &["train-behavior", "--batch", "100000000"],
            &["--batch", "MAX_BATCH"],
        ),
        (
            &["train-behavior", "--d-model", "4000000000"],
            &["d_model", "MAX_LAYER_WIDTH"],
        ),
        (
            &["train-cyclevae", "--hidden", "4000000000,512"],
            &["MAX_LAYER_WIDTH"],
        ),
        (
            &["train-cyclevae", "--kl-weight=-5"],
            &["kl_weight", "non-negative"],
        ),
        (
            &["generate-demos", "--count", "1000000000"],
            &["--count", "MAX_GENERATED"],
        ),
        (
            &["diagnose", "--count", "1000000000"],
            &["--count", "MAX_GENERATED"],
        ),
        (
            &["expert-generate", "1000000000"],
            &["--count", "MAX_GENERATED"],
        ),
    ];
    for (flags, reasons) in cases {
        let mut args = vec!["xembody"];
        args.extend_from_slice(flags);
        if flags[0].starts_with("train") {
            args.extend(["--out", out]);
        }
        let message = refused_command(&args);
        for r in reasons {
            assert!(message.contains(r), "{args:?}: {message}");
        }
    }
    assert!(
        !Path::new(out).exists(),
        "a refused command wrote its output"
    );
}

// ---------------------------------------------------------------------------------
// Property tests: random damage to valid files.

/// One kind of damage to a file's bytes; positions are taken modulo the file's length.
#[derive(Clone, Debug)]
enum Damage {
    /// One bit flipped.
    Flip { at: usize, bit: u8 },
    /// The file cut short.
    Truncate { to: usize },
    /// A run of bytes overwritten with others.
    Overwrite { at: usize, bytes: Vec<u8> },
    /// A little-endian 4- or 8-byte field (a length, a count, an offset) set to a value
    /// a crafted file would hold.
    Field { at: usize, value: u64, wide: bool },
}

impl Damage {
    fn apply(&self, bytes: &mut Vec<u8>) {
        let len = bytes.len();
        if len == 0 {
            return;
        }
        match self {
            Damage::Flip { at, bit } => bytes[at % len] ^= 1 << bit,
            Damage::Truncate { to } => bytes.truncate(to % len),
            Damage::Overwrite { at, bytes: new } => {
                for (i, b) in new.iter().enumerate() {
                    if let Some(slot) = bytes.get_mut(at % len + i) {
                        *slot = *b;
                    }
                }
            }
            Damage::Field { at, value, wide } => {
                let le = value.to_le_bytes();
                let field = if *wide { &le[..] } else { &le[..4] };
                for (i, b) in field.iter().enumerate() {
                    if let Some(slot) = bytes.get_mut(at % len + i) {
                        *slot = *b;
                    }
                }
            }
        }
    }
}

fn damage() -> impl Strategy<Value = Damage> {
    let field_value = prop_oneof![
        Just(0u64),
        Just(1u64),
        Just(u32::MAX as u64),
        Just(u64::MAX),
        Just(1u64 << 40),
        any::<u64>(),
    ];
    prop_oneof![
        4 => (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Damage::Flip { at, bit }),
        1 => any::<usize>().prop_map(|to| Damage::Truncate { to }),
        2 => (any::<usize>(), vec(any::<u8>(), 1..12))
            .prop_map(|(at, bytes)| Damage::Overwrite { at, bytes }),
        2 => (any::<usize>(), field_value, any::<bool>())
            .prop_map(|(at, value, wide)| Damage::Field { at, value, wide }),
    ]
}

/// One to three kinds of damage, applied in order.
fn damages() -> impl Strategy<Value = Vec<Damage>> {
    vec(damage(), 1..4)
}

fn damaged(clean: &[u8], damage: &[Damage]) -> Vec<u8> {
    let mut bytes = clean.to_vec();
    for d in damage {
        d.apply(&mut bytes);
    }
    bytes
}

fn same_bits(a: &Dataset, b: &Dataset) -> bool {
    a.len() == b.len()
        && a.embodiment() == b.embodiment()
        && a.dt().to_bits() == b.dt().to_bits()
        && a.info() == b.info()
        && a.trajectories().iter().zip(b.trajectories()).all(|(x, y)| {
            x.values.len() == y.values.len()
                && x.values
                    .iter()
                    .zip(&y.values)
                    .all(|(p, q)| p.to_bits() == q.to_bits())
        })
}

fn same_checkpoint(a: &Checkpoint, b: &Checkpoint) -> bool {
    a.names().eq(b.names())
        && a.meta_keys().eq(b.meta_keys())
        && a.meta_keys().all(|k| a.meta(k) == b.meta(k))
        && a.names().all(|n| {
            let (sa, va) = a.values(n).unwrap();
            let (sb, vb) = b.values(n).unwrap();
            sa == sb && va.iter().zip(vb).all(|(p, q)| p.to_bits() == q.to_bits())
        })
}

/// Outcome counts of a property run.
#[derive(Default, Debug)]
struct Tally {
    refused: u64,
    unchanged: u64,
}

/// Runs `cases` random damages of each dataset's file through the MCAP reader.
fn mcap_property(cases: u32, seed: u8) -> Tally {
    let sets = [robot_dataset(), human_dataset()];
    let files: Vec<Vec<u8>> = sets
        .iter()
        .map(|s| mcap_bytes(s, &format!("prop-{seed}-{}", s.embodiment().name())))
        .collect();
    let label = Path::new("damaged.mcap");
    let tally = std::cell::RefCell::new(Tally::default());
    let mut runner = runner(cases, seed);
    runner
        .run(&(0..sets.len(), damages()), |(which, damage)| {
            let bytes = damaged(&files[which], &damage);
            match read_dataset_bytes(label, bytes) {
                Err(e) => {
                    prop_assert!(e.to_string().contains("damaged.mcap"), "{}", e);
                    tally.borrow_mut().refused += 1;
                }
                Ok(read) => {
                    prop_assert!(
                        same_bits(&read, &sets[which]),
                        "other numbers: {:?}",
                        damage
                    );
                    tally.borrow_mut().unchanged += 1;
                }
            }
            Ok(())
        })
        .unwrap();
    tally.into_inner()
}

/// Runs `cases` random damages of a checkpoint through the checkpoint reader and, when
/// it reads, the model loader.
fn checkpoint_property(cases: u32, seed: u8) -> Tally {
    let (model, clean) = behavior_checkpoint();
    let reference = Checkpoint::from_bytes(Path::new("clean"), clean).unwrap();
    let label = Path::new("damaged.safetensors");
    let tally = std::cell::RefCell::new(Tally::default());
    let mut runner = runner(cases, seed);
    runner
        .run(&damages(), |damage| {
            let bytes = damaged(clean, &damage);
            match Checkpoint::from_bytes(label, &bytes) {
                Err(e) => {
                    prop_assert!(e.to_string().contains("damaged.safetensors"), "{}", e);
                    tally.borrow_mut().refused += 1;
                }
                Ok(ck) => {
                    prop_assert!(
                        same_checkpoint(&ck, &reference),
                        "other numbers: {:?}",
                        damage
                    );
                    let loaded = BehaviorTransformer::from_checkpoint(&ck, &Device::cpu());
                    prop_assert!(loaded.is_ok_and(|m| m.config() == model.config()));
                    tally.borrow_mut().unchanged += 1;
                }
            }
            Ok(())
        })
        .unwrap();
    tally.into_inner()
}

/// A deterministic runner (fixed seed, nothing persisted), so CI runs the same cases.
fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 256,
        ..Config::default()
    };
    TestRunner::new_with_rng(
        config,
        TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
    )
}

/// CI's share of the property cases per reader.
const CI_CASES: u32 = 3_000;

#[test]
fn random_damage_to_an_mcap_dataset_is_refused_or_changes_nothing() {
    let tally = mcap_property(CI_CASES, 1);
    println!("MCAP: {CI_CASES} damaged files: {tally:?}");
    assert!(tally.refused > 0);
}

#[test]
fn random_damage_to_a_checkpoint_is_refused_or_changes_nothing() {
    let tally = checkpoint_property(CI_CASES, 2);
    println!("checkpoint: {CI_CASES} damaged files: {tally:?}");
    assert!(tally.refused > 0);
}

#[test]
#[ignore = "long form: 10^6 damaged files, minutes; run with --ignored"]
fn a_million_damaged_files_are_refused_or_change_nothing() {
    let total: u64 = std::env::var("XEMBODY_DAMAGE_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    // Half through each reader, on two threads with different seeds each.
    let per_run = (total / 4).max(1) as u32;
    let started = std::time::Instant::now();
    let results: Vec<(String, Tally)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2u8)
            .map(|t| {
                s.spawn(move || {
                    vec![
                        ("MCAP".to_string(), mcap_property(per_run, 10 + t)),
                        (
                            "checkpoint".to_string(),
                            checkpoint_property(per_run, 20 + t),
                        ),
                    ]
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    for (what, tally) in &results {
        println!("{what}: {per_run} damaged files: {tally:?}");
    }
    println!(
        "{} damaged files in {:.0} s, every one refused or read back unchanged",
        4 * per_run as u64,
        started.elapsed().as_secs_f64()
    );
}

#[test]
fn the_clean_files_read_back_bit_exactly() {
    // The property tests' reference: the undamaged bytes must read.
    for set in [robot_dataset(), human_dataset()] {
        let bytes = mcap_bytes(&set, &format!("clean-{}", set.embodiment().name()));
        let read = read_dataset_bytes(Path::new("clean.mcap"), bytes).unwrap();
        assert!(same_bits(&read, &set));
    }
    let (_, clean) = behavior_checkpoint();
    let stats: NormStats = Checkpoint::from_bytes(Path::new("clean"), clean)
        .unwrap()
        .norm_stats("behavior.norm", Embodiment::Human)
        .unwrap();
    assert_eq!(stats.dim(), 31);
}
