//! The main job: data, models, every method in the simulator, tables and pictures, in one
//! run folder. Stages whose outputs exist are reused unless `fresh` is set.

use super::baselines_stage::{labelled_set, paired_training_set, PairedBaseline};
use super::behavior_stage::train_behavior;
use super::cyclevae_stage::{train_variant, variants, TrainingBudget};
use super::datasets::{DatasetSizes, Datasets};
use super::figures;
use crate::data::dataset::Dataset;
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::eval::baselines::bc::{load_finished_bc, train_bc, PolicyConfig};
use crate::eval::baselines::decision::{train_decision, DecisionConfig};
use crate::eval::baselines::paired::{train_paired, PairedConfig};
use crate::eval::baselines::retarget::{RetargetOptions, Retargeter};
use crate::eval::baselines::rrt::RrtPlanner;
use crate::eval::harness::{evaluate_method, MethodEvaluation, MethodResult, TrialInput};
use crate::eval::mmd::{mmd, Mmd};
use crate::eval::tables::{table_one, table_two, write_csv};
use crate::fsutil::write_atomic;
use crate::model::{
    robot_contexts, synthesize_batch, BehaviorConfig, BehaviorTransformer, CycleVae,
    CycleVaeConfig, Sampling, SynthesisOptions, DEFAULT_CONTEXT_POOL,
};
use crate::sim::{Ball, EpisodeOptions};
use crate::tensor::Device;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Everything the main job needs to know.
#[derive(Clone, Debug)]
pub struct PipelineConfig {
    /// Run folder.
    pub out: PathBuf,
    /// Dataset sizes.
    pub sizes: DatasetSizes,
    /// CycleVAE architecture and loss weights.
    pub cyclevae: CycleVaeConfig,
    /// CycleVAE optimisation budget (each variant).
    pub budget: TrainingBudget,
    /// Behavior transformer sizes.
    pub behavior: BehaviorConfig,
    /// Behavior transformer optimisation budget.
    pub behavior_budget: TrainingBudget,
    /// The imitation-learning baseline's policy and training budget.
    pub bc: PolicyConfig,
    /// The Decision Transformer baseline: sizes, budget, labelled copies per expert.
    pub decision: DecisionConfig,
    /// The paired supervised upper bound: training tasks per ball and budget.
    pub paired: PairedBaseline,
    /// Seed of the whole run.
    pub seed: u64,
    /// Redo every stage even when its outputs exist.
    pub fresh: bool,
    /// Label of the scale ("default", "paper", "tiny").
    pub scale: String,
    /// Where models train and generate.
    pub device: Device,
}

/// Wall time of each stage, for the report. Times of stages that did their work are kept
/// in `stages.json` in the run folder, so a later run that reuses a stage's outputs can
/// still report what the stage originally cost.
struct StageTimes {
    /// (stage, seconds this run, reused, seconds when the work was done if known).
    rows: Vec<(String, f64, bool, Option<f64>)>,
    /// Seconds of each stage the last time it did its work.
    computed: std::collections::BTreeMap<String, f64>,
    file: PathBuf,
}

impl StageTimes {
    fn run<T>(&mut self, name: &str, f: impl FnOnce() -> Result<(T, bool)>) -> Result<T> {
        let t = Instant::now();
        println!("== {name}");
        let (value, reused) = f()?;
        let secs = t.elapsed().as_secs_f64();
        println!(
            "   {name}: {secs:.1} s{}",
            if reused {
                " (reused existing outputs)"
            } else {
                ""
            }
        );
        let original = if reused {
            self.computed.get(name).copied()
        } else {
            self.computed.insert(name.to_string(), secs);
            Some(secs)
        };
        self.rows.push((name.to_string(), secs, reused, original));
        if let Ok(text) = serde_json::to_string_pretty(&self.computed) {
            write_atomic(&self.file, text.as_bytes())?;
        }
        Ok(value)
    }

    fn load(out: &std::path::Path) -> StageTimes {
        let file = out.join("stages.json");
        let computed = std::fs::read_to_string(&file)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        StageTimes {
            rows: Vec::new(),
            computed,
            file,
        }
    }
}

/// Items of a dataset tossing `ball` (by the metadata's ball), in dataset order.
fn indices_for_ball(data: &Dataset, ball: Ball) -> Vec<usize> {
    data.info()
        .iter()
        .enumerate()
        .filter(|(_, i)| i.ball == Some(ball))
        .map(|(k, _)| k)
        .collect()
}

/// Generates robot trajectories from human demos with `model`, timing each one.
fn cyclevae_trials(
    model: &CycleVae,
    demos: &[Trajectory],
    experts: &[Trajectory],
) -> Result<Vec<TrialInput>> {
    demos
        .iter()
        .zip(experts)
        .map(|(d, e)| {
            let t = Instant::now();
            let robot = model.human_to_robot(std::slice::from_ref(d))?.remove(0);
            Ok(TrialInput {
                trajectory: Ok(robot),
                expert: Some(e.clone()),
                gen_seconds: t.elapsed().as_secs_f64(),
            })
        })
        .collect()
}

/// Frames of a human demonstration given to the behavior transformer as its prefix
/// (0.16 s: the initial pose and ball, before the toss starts).
pub const BEHAVIOR_PREFIX: usize = 8;

/// Table II's generated demonstrations: each paired task's first frames continued by the
/// transformer (its mean, deterministic), then mapped by the CycleVAE.
fn behavior_trials(
    model: &CycleVae,
    bt: &BehaviorTransformer,
    demos: &[Trajectory],
    experts: &[Trajectory],
    seed: u64,
) -> Result<Vec<TrialInput>> {
    let t = Instant::now();
    let prefixes: Vec<Trajectory> = demos
        .iter()
        .map(|d| d.first_frames(BEHAVIOR_PREFIX))
        .collect::<Result<_>>()?;
    let generated = bt.generate(
        &prefixes,
        crate::data::STEPS - BEHAVIOR_PREFIX,
        Sampling::Mean,
        seed,
    )?;
    let robots = model.human_to_robot(&generated)?;
    let per = t.elapsed().as_secs_f64() / demos.len() as f64;
    Ok(robots
        .into_iter()
        .zip(experts)
        .map(|(r, e)| TrialInput {
            trajectory: Ok(r),
            expert: Some(e.clone()),
            gen_seconds: per,
        })
        .collect())
}

/// The no-expert path (paper Fig. 2 ii.b, iii): from each task's initial robot state only,
/// given to the CycleVAE as a robot-dataset toss from that state (see
/// [`crate::model::robot_context`]).
fn no_expert_trials(
    model: &CycleVae,
    bt: &BehaviorTransformer,
    experts: &[Trajectory],
    robot_data: &Dataset,
    seed: u64,
) -> Result<Vec<TrialInput>> {
    let t = Instant::now();
    let first_frames: Vec<Trajectory> = experts
        .iter()
        .map(|e| e.first_frames(1))
        .collect::<Result<_>>()?;
    let starts = robot_contexts(&first_frames, robot_data, DEFAULT_CONTEXT_POOL, seed)?;
    let options = SynthesisOptions {
        sampling: Sampling::Mean,
        ..SynthesisOptions::default()
    };
    let made = synthesize_batch(model, bt, &starts, &options, seed)?;
    let per = t.elapsed().as_secs_f64() / experts.len() as f64;
    Ok(made
        .into_iter()
        .zip(experts)
        .map(|(m, e)| TrialInput {
            trajectory: Ok(m.robot),
            expert: Some(e.clone()),
            gen_seconds: per,
        })
        .collect())
}

/// Runs the whole experiment.
pub fn run(cfg: &PipelineConfig) -> Result<()> {
    let device = cfg.device.clone();
    println!(
        "xembody pipeline: scale {}, device {}, run folder {}",
        cfg.scale,
        device.describe(),
        cfg.out.display()
    );
    std::fs::create_dir_all(&cfg.out).map_err(|e| Error::io(&cfg.out, e))?;
    let mut times = StageTimes::load(&cfg.out);
    let data_dir = cfg.out.join("data");

    let data = times.run("data", || {
        if !cfg.fresh && Datasets::exist(&data_dir) {
            return Ok((Datasets::read(&data_dir)?, true));
        }
        let d = Datasets::generate_logged(cfg.sizes, cfg.seed)?;
        d.write(&data_dir)?;
        Ok((d, false))
    })?;

    // Every trained model's folder, cleared together when the run starts fresh.
    let model_dir = cfg.out.join("cyclevae");
    let paired_dir = cfg.out.join("paired");
    let dt_dir = cfg.out.join("decision_transformer");
    let (behavior_dir, bc_dir) = (cfg.out.join("behavior"), cfg.out.join("bc"));
    if cfg.fresh {
        for dir in [&model_dir, &behavior_dir, &bc_dir, &paired_dir, &dt_dir] {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
    let mut models = Vec::new();
    for v in variants(&cfg.cyclevae) {
        let model = times.run(&format!("train CycleVAE {}", v.name), || {
            let (m, report) = train_variant(
                &v,
                &data.human,
                &data.robot,
                cfg.budget,
                cfg.seed,
                &model_dir,
                &device,
            )?;
            Ok((m, report.is_none()))
        })?;
        models.push((v, model));
    }
    let model = |name: &str| -> Result<&CycleVae> {
        models
            .iter()
            .find(|(v, _)| v.name == name)
            .map(|(_, m)| m)
            .ok_or_else(|| Error::invalid("pipeline", format!("no variant {name}")))
    };

    let behavior = times.run("train behavior transformer", || {
        train_behavior(
            cfg.behavior,
            &data.human,
            cfg.behavior_budget,
            cfg.seed,
            &behavior_dir,
            &device,
        )
    })?;

    let policy = times.run(
        "train imitation-learning policy (behaviour cloning)",
        || {
            if let Some(policy) = load_finished_bc(&cfg.bc, &bc_dir, &device)? {
                return Ok((policy, true));
            }
            let (policy, _) = train_bc(&data.robot, &cfg.bc, cfg.seed, &bc_dir, &device)?;
            Ok((policy, false))
        },
    )?;

    // The paired supervised upper bound: its own paired tasks, the CycleVAE's widths.
    let paired_train = times.run("paired training data (supervised upper bound)", || {
        paired_training_set(&data_dir, cfg.paired.per_ball, cfg.seed, cfg.fresh)
    })?;
    let paired_config = PairedConfig::like_cyclevae(
        &cfg.cyclevae,
        cfg.paired.budget.steps,
        cfg.paired.budget.batch,
        cfg.paired.budget.lr,
    );
    let paired_model = times.run("train paired supervised mapping", || {
        train_paired(
            &paired_train.human,
            &paired_train.robot,
            &paired_config,
            cfg.seed,
            &paired_dir,
            &device,
        )
    })?;

    // The Decision Transformer: perturbed experts labelled with returns in the simulator.
    let labelled = times.run("label returns (perturbed experts in the simulator)", || {
        labelled_set(
            &data.robot,
            cfg.decision.copies,
            cfg.seed,
            &dt_dir.join("labelled"),
            cfg.fresh,
        )
    })?;
    let decision = times.run("train Decision Transformer", || {
        train_decision(&labelled, &cfg.decision, cfg.seed, &dt_dir, &device)
    })?;

    // Latent alignment: MMD between M_HR(mu_H) and mu_R, before (unaligned) and after.
    let (mmd_before, mmd_after) = times.run("latent alignment (MMD, t-SNE)", || {
        let n = 400;
        let humans: Vec<Trajectory> = data.human.trajectories().iter().take(n).cloned().collect();
        let robots: Vec<Trajectory> = data.robot.trajectories().iter().take(n).cloned().collect();
        type Rows = Vec<Vec<f32>>;
        let latents = |m: &CycleVae| -> Result<(Rows, Rows)> {
            Ok((m.human_latents(&humans, true)?, m.robot_latents(&robots)?))
        };
        let (hb, rb) = latents(model("unaligned")?)?;
        let (ha, ra) = latents(model("full")?)?;
        let before = mmd(&hb, &rb, None)?;
        let after = mmd(&ha, &ra, None)?;
        figures::tsne_pair(&cfg.out.join("tsne.png"), (&hb, &rb), (&ha, &ra), cfg.seed)?;
        Ok(((before, after), false))
    })?;

    // Every method on the paired evaluation tasks, per ball.
    let options = EpisodeOptions::default();
    let dev_name = device.describe();
    let mut evaluations: Vec<MethodEvaluation> = Vec::new();
    times.run("evaluate methods in the simulator", || {
        let humans = data.paired_human.trajectories();
        let experts = data.paired_robot.trajectories();
        for ball in Ball::ALL {
            let idx = indices_for_ball(&data.paired_robot, ball);
            let demos: Vec<Trajectory> = idx.iter().map(|&i| humans[i].clone()).collect();
            let exp: Vec<Trajectory> = idx.iter().map(|&i| experts[i].clone()).collect();
            if demos.is_empty() {
                continue;
            }
            let expert_inputs: Vec<TrialInput> = exp
                .iter()
                .map(|e| TrialInput {
                    trajectory: Ok(e.clone()),
                    expert: Some(e.clone()),
                    gen_seconds: 0.0,
                })
                .collect();
            evaluations.push(evaluate_method(
                "Scripted expert (reference)",
                ball,
                &expert_inputs,
                "cpu",
                &options,
            )?);
            for (v, m) in &models {
                if v.name == "unaligned" {
                    continue;
                }
                let label = if v.name == "full" {
                    "Ours (CycleVAE)".to_string()
                } else {
                    format!("Ours {}", v.description.trim_start_matches("ablation: "))
                };
                let trials = cyclevae_trials(m, &demos, &exp)?;
                evaluations.push(evaluate_method(&label, ball, &trials, &dev_name, &options)?);
            }
            let full = model("full")?;
            evaluations.push(evaluate_method(
                "Ours (behavior transformer demos -> CycleVAE)",
                ball,
                &behavior_trials(full, &behavior, &demos, &exp, cfg.seed)?,
                &dev_name,
                &options,
            )?);
            evaluations.push(evaluate_method(
                "Ours (behavior transformer, no human)",
                ball,
                &no_expert_trials(full, &behavior, &exp, &data.robot, cfg.seed)?,
                &dev_name,
                &options,
            )?);
            // Baselines.
            let retargeter =
                Retargeter::calibrate(&data.human, &data.robot, RetargetOptions::default())?;
            let timed = |f: &dyn Fn(&Trajectory) -> Result<Trajectory>| -> Vec<TrialInput> {
                demos
                    .iter()
                    .zip(&exp)
                    .map(|(d, e)| {
                        let t = Instant::now();
                        let trajectory = f(d).map_err(|err| err.to_string());
                        TrialInput {
                            trajectory,
                            expert: Some(e.clone()),
                            gen_seconds: t.elapsed().as_secs_f64(),
                        }
                    })
                    .collect()
            };
            evaluations.push(evaluate_method(
                "Kinematic retargeting (DLS IK)",
                ball,
                &timed(&|d| retargeter.retarget(d)),
                "cpu, 1 thread",
                &options,
            )?);
            let planner = RrtPlanner::default();
            evaluations.push(evaluate_method(
                "Dynamic RRT*",
                ball,
                &timed(&|d| Ok(planner.plan(d, ball, cfg.seed)?.trajectory)),
                "cpu, 1 thread",
                &options,
            )?);
            let starts: Vec<Trajectory> = exp
                .iter()
                .map(|e| e.first_frames(1))
                .collect::<Result<_>>()?;
            let t = Instant::now();
            let rolled = policy.rollout(&starts)?;
            let per = t.elapsed().as_secs_f64() / starts.len() as f64;
            let bc_trials: Vec<TrialInput> = rolled
                .into_iter()
                .zip(&exp)
                .map(|(r, e)| TrialInput {
                    trajectory: Ok(r),
                    expert: Some(e.clone()),
                    gen_seconds: per,
                })
                .collect();
            evaluations.push(evaluate_method(
                "Imitation learning (transformer BC)",
                ball,
                &bc_trials,
                &dev_name,
                &options,
            )?);
            let t = Instant::now();
            let generated = decision.generate(&starts)?;
            let per = t.elapsed().as_secs_f64() / starts.len() as f64;
            let dt_trials: Vec<TrialInput> = generated
                .into_iter()
                .zip(&exp)
                .map(|(r, e)| TrialInput::new(r, Some(e.clone()), per))
                .collect();
            evaluations.push(evaluate_method(
                "Decision Transformer (return-conditioned)",
                ball,
                &dt_trials,
                &dev_name,
                &options,
            )?);
            evaluations.push(evaluate_method(
                "Supervised paired mapping (upper bound)",
                ball,
                &timed(&|d| {
                    Ok(paired_model
                        .human_to_robot(std::slice::from_ref(d))?
                        .remove(0))
                }),
                &dev_name,
                &options,
            )?);
            for not in [
                (
                    "DAMON",
                    "the authors' latent-space planner: code not public, not rebuilt",
                ),
                (
                    "Vid2Robot",
                    "needs video demonstrations: not applicable to keypoint data",
                ),
            ] {
                let row = MethodResult::not_reproduced(not.0, ball, false, not.1);
                evaluations.push(MethodEvaluation {
                    filtered: MethodResult {
                        limit_filter: true,
                        ..row.clone()
                    },
                    raw: row,
                    raw_trials: vec![],
                    filtered_trials: vec![],
                });
            }
        }
        Ok(((), false))
    })?;

    let results: Vec<MethodResult> = evaluations
        .iter()
        .flat_map(|e| [e.raw.clone(), e.filtered.clone()])
        .collect();
    times.run("report and figures", || {
        write_csv(&cfg.out.join("results.csv"), &results)?;
        figures::loss_curves(&cfg.out.join("loss_curves.png"), &model_dir)?;
        // Ours for both pictures when it has both outcomes; otherwise the first generated
        // method that has the missing one (the expert only as a last resort).
        let ours = evaluations
            .iter()
            .find(|e| e.raw.method == "Ours (CycleVAE)");
        let with = |success: bool| {
            let has = |e: &&MethodEvaluation| {
                let (ok, failed) = e.example_trials(false);
                if success {
                    ok.is_some()
                } else {
                    failed.is_some()
                }
            };
            let generated = |e: &&MethodEvaluation| !e.raw.method.starts_with("Scripted expert");
            ours.filter(has)
                .or_else(|| evaluations.iter().filter(generated).find(has))
                .or_else(|| evaluations.iter().find(has))
        };
        figures::ball_heights(&cfg.out, with(true), with(false))?;
        if let (Some(demo), Some(expert)) = (
            data.paired_human.trajectories().first(),
            data.paired_robot.trajectories().first(),
        ) {
            let generated = model("full")?
                .human_to_robot(std::slice::from_ref(demo))?
                .remove(0);
            figures::joints(
                &cfg.out.join("joints_expert_vs_generated.png"),
                expert,
                &generated,
            )?;
        }
        Ok(((), false))
    })?;
    let facts = BaselineFacts {
        labelled: &labelled,
        target_return: decision.target_return,
        paired_tasks: paired_train.robot.len(),
    };
    let report = report_text(
        cfg,
        &device,
        &results,
        (mmd_before, mmd_after),
        &times,
        &facts,
    )?;
    write_atomic(&cfg.out.join("report.md"), report.as_bytes())?;
    println!("report: {}", cfg.out.join("report.md").display());
    Ok(())
}

/// What the report says about the data of the Decision Transformer and the paired mapping.
struct BaselineFacts<'a> {
    labelled: &'a crate::eval::baselines::LabelledSet,
    target_return: f64,
    paired_tasks: usize,
}

fn report_text(
    cfg: &PipelineConfig,
    device: &Device,
    results: &[MethodResult],
    (before, after): (Mmd, Mmd),
    times: &StageTimes,
    facts: &BaselineFacts,
) -> Result<String> {
    let mut s = String::new();
    let date = std::process::Command::new("date")
        .arg("-u")
        .arg("+%Y-%m-%d %H:%M UTC")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .unwrap_or_default();
    let _ = writeln!(s, "# xembody run report\n");
    let _ = writeln!(s, "- date: {}", date.trim());
    let _ = writeln!(
        s,
        "- scale: {} ({} human / {} robot training trajectories, {} paired tasks per ball)",
        cfg.scale, cfg.sizes.human, cfg.sizes.robot, cfg.sizes.paired_per_ball
    );
    let _ = writeln!(s, "- device: {}", device.describe());
    let _ = writeln!(
        s,
        "- CycleVAE: hidden {:?}, latent {}, {} steps at batch {} per embodiment, peak lr {}",
        cfg.cyclevae.hidden, cfg.cyclevae.latent, cfg.budget.steps, cfg.budget.batch, cfg.budget.lr
    );
    let _ = writeln!(
        s,
        "- behavior transformer: {:?}, {} steps at batch {}",
        cfg.behavior, cfg.behavior_budget.steps, cfg.behavior_budget.batch
    );
    let (labelled, target_return, paired_tasks) =
        (facts.labelled, facts.target_return, facts.paired_tasks);
    let (lo, mean, hi) = labelled.return_range();
    let _ = writeln!(
        s,
        "- Decision Transformer: {:?}, trained on {} perturbed expert copies labelled in the simulator ({:.1} % successful, return min {lo:.3} / mean {mean:.3} / max {hi:.3} of 2), target return {:.3}",
        cfg.decision.policy,
        labelled.data.len(),
        100.0 * labelled.success_fraction(),
        target_return
    );
    let _ = writeln!(
        s,
        "- supervised paired mapping (upper bound): CycleVAE widths, {} paired training tasks (seeds disjoint from the evaluation set), {} steps at batch {}",
        paired_tasks, cfg.paired.budget.steps, cfg.paired.budget.batch
    );
    let _ = writeln!(s, "- seed: {}\n", cfg.seed);
    let _ = writeln!(
        s,
        "## Table I: methods on the paired evaluation tasks (A = light ball, B = tennis ball)\n"
    );
    let _ = writeln!(
        s,
        "Executed as generated, as libfranka would (a command beyond a joint limit aborts the trial: failure \"limit\"):\n\n{}",
        table_one(results, false)?
    );
    let _ = writeln!(
        s,
        "Through libfranka's rate limiter (limitRate: commanded velocity, acceleration and jerk clamped tick by tick; position and torque breaches still abort):\n\n{}",
        table_one(results, true)?
    );
    let table2: Vec<MethodResult> = results
        .iter()
        .filter(|r| {
            r.method == "Ours (CycleVAE)"
                || r.method.starts_with("Ours (behavior transformer demos")
        })
        .cloned()
        .collect();
    let _ = writeln!(s, "## Table II: expert (held-out human) demonstrations vs behavior-transformer demonstrations, both mapped by the CycleVAE\n\n{}", table_two(&table2, false)?);
    let _ = writeln!(s, "## Latent alignment\n");
    let _ = writeln!(s, "MMD^2 between M_HR(mu_H) and mu_R (Gaussian kernel, median-heuristic bandwidth, 400 + 400 training trajectories):\n");
    let _ = writeln!(s, "| model | MMD^2 | bandwidth |\n|---|---|---|");
    let _ = writeln!(
        s,
        "| before alignment (lambda1 = lambda2 = 0) | {:.4} | {:.3} |",
        before.mmd2, before.bandwidth
    );
    let _ = writeln!(
        s,
        "| after alignment (full loss) | {:.4} | {:.3} |\n",
        after.mmd2, after.bandwidth
    );
    let _ = writeln!(s, "(The paper reports 7.78 -> 1.06 on its own, unnormalised scale; compare the ratio, not the values.)\n");
    let _ = writeln!(s, "## Paired-set errors and limits\n");
    let _ = writeln!(s, "| method | ball | T_gen per trajectory (ms) | joint RMSE (rad) | hand error (m) | pass limit check unchanged | aborted at a limit (as generated / rate-limited) |\n|---|---|---|---|---|---|---|");
    for r in results.iter().filter(|r| r.reproduced && !r.limit_filter) {
        let f = |v: Option<f64>| v.map_or("—".to_string(), |x| format!("{x:.3}"));
        let limited = results
            .iter()
            .find(|q| q.limit_filter && q.method == r.method && q.ball == r.ball)
            .map_or(0, |q| q.limit_aborts);
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} | {} | {} | {:.0} % | {} / {} of {} |",
            r.method,
            r.ball.name(),
            1e3 * r.t_gen_seconds,
            f(r.joint_rmse),
            f(r.hand_error),
            100.0 * r.limit_pass_fraction,
            r.limit_aborts,
            limited,
            r.trials
        );
    }
    let _ = writeln!(
        s,
        "\n## Stages\n\n| stage | wall time when computed (s) |\n|---|---|"
    );
    for (name, secs, reused, original) in &times.rows {
        let cell = match (reused, original) {
            (false, _) => format!("{secs:.1}"),
            (true, Some(o)) => format!("{o:.1} (outputs reused in this run: {secs:.1})"),
            (true, None) => format!("{secs:.1} (outputs reused; original time unknown)"),
        };
        let _ = writeln!(s, "| {name} | {cell} |");
    }
    let _ = writeln!(s, "\n## Pictures\n\n- `tsne_before.png`, `tsne_after.png`: t-SNE of human (M_HR(mu_H)) and robot (mu_R) latents before and after alignment");
    let _ = writeln!(
        s,
        "- `loss_curves.png`: training curves of the CycleVAE variants"
    );
    let _ = writeln!(s, "- `joints_expert_vs_generated.png`: arm joints of the expert and of the CycleVAE for one paired task");
    let _ = writeln!(s, "- `ball_height_success.png`, `ball_height_failure.png`: ball height over time for a successful and a failed trial");
    let _ = writeln!(s, "\nRaw numbers: `results.csv`.");
    Ok(s)
}
