//! The main job end to end at a tiny scale: every promised file is written, the tables
//! name every method, and a second run reuses the finished stages.

use xembody::eval::baselines::bc::PolicyConfig;
use xembody::model::{BehaviorConfig, CycleVaeConfig};
use xembody::pipeline::cyclevae_stage::TrainingBudget;
use xembody::pipeline::run::{run, PipelineConfig};
use xembody::pipeline::DatasetSizes;
use xembody::Device;

#[test]
fn tiny_pipeline_writes_every_promised_file() {
    let out = std::env::temp_dir().join(format!("xembody-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let cfg = PipelineConfig {
        out: out.clone(),
        sizes: DatasetSizes {
            human: 40,
            robot: 16,
            paired_per_ball: 2,
        },
        cyclevae: CycleVaeConfig {
            hidden: vec![32],
            latent: 6,
            map_hidden: 8,
            top_k: 3,
            ..CycleVaeConfig::default()
        },
        budget: TrainingBudget {
            steps: 4,
            batch: 8,
            lr: 1e-3,
        },
        behavior: BehaviorConfig {
            d_model: 16,
            layers: 1,
            heads: 2,
            mlp_width: 32,
            context: 128,
        },
        behavior_budget: TrainingBudget {
            steps: 3,
            batch: 4,
            lr: 1e-3,
        },
        bc: PolicyConfig {
            d_model: 16,
            layers: 1,
            heads: 2,
            mlp_width: 32,
            batch: 4,
            steps: 3,
            lr: 1e-3,
        },
        seed: 5,
        fresh: false,
        scale: "tiny".into(),
        device: Device::cpu(),
    };
    run(&cfg).unwrap();
    for f in [
        "report.md",
        "results.csv",
        "tsne_before.png",
        "tsne_after.png",
        "loss_curves.png",
        "joints_expert_vs_generated.png",
        "data/human.mcap",
        "data/robot.mcap",
        "data/paired_human.mcap",
        "data/paired_robot.mcap",
        "cyclevae/full/checkpoint.safetensors",
        "cyclevae/unaligned/checkpoint.safetensors",
        "behavior/checkpoint.safetensors",
    ] {
        assert!(out.join(f).exists(), "missing {f}");
    }
    // At least one of the two example trials exists (a tiny model may not catch any ball).
    assert!(
        out.join("ball_height_success.png").exists()
            || out.join("ball_height_failure.png").exists()
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "Table I",
        "Table II",
        "Ours (CycleVAE)",
        "Ours (behavior transformer, no human)",
        "Scripted expert",
        "DAMON",
        "Kinematic retargeting",
        "Dynamic RRT*",
        "Imitation learning",
        "not reproduced",
        "MMD^2",
        "cpu, ",
    ] {
        assert!(report.contains(needle), "report lacks {needle:?}");
    }
    // A second run reuses data and trained models.
    run(&cfg).unwrap();
    let again = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        again.contains("outputs reused in this run"),
        "second run did not reuse stages"
    );
    assert!(out.join("stages.json").exists());
    std::fs::remove_dir_all(&out).unwrap();
}
