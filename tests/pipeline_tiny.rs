//! The main job end to end at a tiny scale: every promised file is written, the tables
//! name every method, and a second run reuses the finished stages.

use xembody::data::mcap::read_dataset;
use xembody::eval::baselines::{LabelledSet, MAX_RETURN};
use xembody::pipeline::{run, PairedSet, PipelineConfig};

#[test]
fn tiny_pipeline_writes_every_promised_file() {
    let out = std::env::temp_dir().join(format!("xembody-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let cfg = PipelineConfig {
        out: out.clone(),
        ..PipelineConfig::tiny()
    };
    let paired_per_ball = cfg.paired.per_ball;
    run(&cfg).unwrap();
    for f in [
        "report.md",
        "results.csv",
        "tsne_before.png",
        "tsne_after.png",
        "loss_curves.png",
        "joints_expert_vs_generated.png",
        "success_rates_open_loop.png",
        "evaluation/trials.csv",
        "data/human.mcap",
        "data/robot.mcap",
        "data/paired_human.mcap",
        "data/paired_robot.mcap",
        "data/paired_train_human.mcap",
        "data/paired_train_robot.mcap",
        "paired/checkpoint.safetensors",
        "decision_transformer/checkpoint.safetensors",
        "decision_transformer/labelled/labelled.mcap",
        "decision_transformer/labelled/returns.json",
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
        "Decision Transformer (return-conditioned)",
        "Supervised paired mapping (upper bound)",
        "not reproduced",
        "MMD^2",
        "cpu, ",
        "With the adaptive catch",
        "side by side",
        "## Platform (adaptive catch)",
        "caused by the planner",
        "prediction_error_scripted_expert_reference.png",
    ] {
        assert!(report.contains(needle), "report lacks {needle:?}");
    }
    // The planner never causes a limit abort.
    assert!(
        report.contains("Limit aborts with the adaptive catch: 0 after a committed plan"),
        "{report}"
    );
    // The expert is caught with the adaptive catch: its prediction errors and a caught
    // trial's palm path are drawn.
    assert!(out
        .join("prediction_error_scripted_expert_reference.png")
        .exists());
    assert!(out.join("palm_path_caught.png").exists());
    // The new baselines have numbers in results.csv (three executions, both balls).
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    for method in [
        "Decision Transformer (return-conditioned)",
        "Supervised paired mapping (upper bound)",
    ] {
        let rows: Vec<&str> = csv
            .lines()
            .filter(|l| l.split(',').next() == Some(method))
            .collect();
        assert_eq!(rows.len(), 6, "{method}: {rows:?}");
        for row in rows {
            let cells: Vec<&str> = row.split(',').collect();
            assert_eq!(cells[3], "true", "{method} not reproduced: {row}");
            assert_eq!(cells[4], "2", "{method}: 2 trials per ball: {row}");
        }
    }
    assert!(!report.contains("Decision Transformer | not reproduced"));
    // Every generated method, the baselines included, has its projected rows.
    for base in [
        "Ours (CycleVAE)",
        "Ours (behavior transformer, no human)",
        "Kinematic retargeting (DLS IK)",
        "Dynamic RRT*",
        "Imitation learning (transformer BC)",
        "Decision Transformer (return-conditioned)",
        "Supervised paired mapping (upper bound)",
    ] {
        let label = format!("{base} + limit projection");
        // A label with a comma is quoted in the CSV.
        let (plain, quoted) = (format!("{label},"), format!("\"{label}\","));
        let rows = csv
            .lines()
            .filter(|l| l.starts_with(&plain) || l.starts_with(&quoted))
            .count();
        assert_eq!(rows, 6, "{label}");
    }
    assert_eq!(
        csv.lines()
            .filter(|l| l.starts_with("Scripted expert (reference) + limit projection"))
            .count(),
        0
    );
    // The projected rows: every projected trajectory passes the limit check unchanged
    // (limit_pass_fraction, the first column after the quoted device).
    let projected: Vec<&str> = csv
        .lines()
        .filter(|l| l.starts_with("Ours (CycleVAE) + limit projection,"))
        .collect();
    assert_eq!(projected.len(), 6, "{projected:?}");
    for row in projected {
        let after_device = row.rsplit('"').next().unwrap_or("");
        assert_eq!(after_device.split(',').nth(1), Some("1"), "{row}");
    }
    // The labelled set: one return in [0, 2] per simulated copy of the 16 experts.
    let labelled = LabelledSet::read(&out.join("decision_transformer/labelled")).unwrap();
    assert_eq!(labelled.data.len() + labelled.refused, 16);
    assert!(labelled
        .returns
        .iter()
        .all(|r| (0.0..=MAX_RETURN).contains(r)));
    // The paired training split shares no task with the evaluation set.
    let train = PairedSet::read_training(&out.join("data")).unwrap();
    let eval = read_dataset(&out.join("data/paired_robot.mcap")).unwrap();
    assert_eq!(train.human.len(), 2 * paired_per_ball);
    for t in train.robot.info() {
        assert!(
            eval.info().iter().all(|e| e.task != t.task),
            "evaluation task {:?} in the paired training set",
            t.task
        );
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
