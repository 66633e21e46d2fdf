//! The evaluation harness and the result tables against hand-computed cases.

use std::path::Path;
use xembody::data::{Embodiment, Trajectory};
use xembody::eval::harness::{run_trials, summarise_trials, TrialPart};
use xembody::eval::metrics::{arm_joints, joint_rmse, smoothness};
use xembody::eval::tables::{csv_text, success_side_by_side, table_one, table_two, CSV_COLUMNS};
use xembody::eval::trial_codec::{Decoder, Encoder};
use xembody::eval::{evaluate_method, Execution, MethodEvaluation, MethodResult, TrialInput};
use xembody::sim::{expert, Ball, EpisodeOptions, LimitKind, LimitReport, LimitViolation};

/// The expert's first frame held for the whole trajectory (the hand never opens).
fn frozen(expert: &Trajectory) -> Trajectory {
    let first = expert.frame(0).to_vec();
    let values = (0..expert.steps()).flat_map(|_| first.clone()).collect();
    Trajectory::new(Embodiment::Robot, expert.dt, values).unwrap()
}

#[test]
fn harness_counts_known_successes_failures_and_paired_errors() {
    let (items, _) = expert::generate(1, &[Ball::Light], 7).unwrap();
    let good = items[0].trajectory.clone();
    let still = frozen(&good);
    // Joint 4 at 0 rad is above its upper limit (-0.0698 rad): the simulator refuses it.
    let mut bad = still.clone();
    for f in bad.values.chunks_mut(12) {
        f[3] = 0.0;
    }
    let inputs = vec![
        TrialInput::new(good.clone(), Some(good.clone()), 0.1),
        TrialInput::new(still.clone(), Some(good.clone()), 0.2),
        TrialInput::failed("no path", None, 0.3),
        TrialInput::new(bad, None, 0.4),
    ];
    let ev = evaluate_method(
        "test",
        Ball::Light,
        &inputs,
        "cpu, test",
        &EpisodeOptions::default(),
        &Execution::ALL,
    )
    .unwrap();
    let order: Vec<Execution> = ev.results().map(|r| r.execution).collect();
    assert_eq!(order, Execution::ALL);
    let raw = ev.result(Execution::OpenLoop).unwrap();
    assert_eq!((raw.trials, raw.successes), (4, 1));
    assert_eq!(raw.success_ratio, 25.0);
    assert!((raw.t_gen_seconds - 0.25).abs() < 1e-12);
    let limited = ev.condition(Execution::RateLimiter).unwrap();
    let adaptive = ev.condition(Execution::AdaptiveCatch).unwrap();
    assert_eq!(limited.result.t_gen_seconds, raw.t_gen_seconds);
    assert_eq!(adaptive.result.t_gen_seconds, raw.t_gen_seconds);
    assert_eq!(raw.device, "cpu, test");
    // The expert and the still trajectory are inside every limit (the refused one breaks
    // the position limit; the failed generation has no trajectory).
    assert_eq!(raw.limit_pass_fraction, 0.5);
    // Paired errors: 0 for the expert against itself, the still one's against the expert.
    assert_eq!(raw.paired_trials, 2);
    let expected_rmse = 0.5 * joint_rmse(&still, &good).unwrap();
    assert!((raw.joint_rmse.unwrap() - expected_rmse).abs() < 1e-12);
    // The stroke lifts the cup about 0.15 m for a fraction of the 2.5 s.
    assert!(raw.hand_error.unwrap() > 0.01, "{:?}", raw.hand_error);
    // Outcomes per trial.
    let t = &ev.condition(Execution::OpenLoop).unwrap().trials;
    assert!(t[0].success && t[0].failure.is_none());
    assert_eq!(t[1].failure.as_deref(), Some("not released"));
    assert_eq!(t[2].failure.as_deref(), Some("generation failed: no path"));
    assert!(t[3]
        .failure
        .as_deref()
        .unwrap()
        .starts_with("refused by the simulator"));
    assert!(t[2].smoothness.is_none() && t[3].smoothness.is_none());
    // S_r: mean and median over the two executed trials, on the executed joints.
    let s: Vec<f64> = t[..2]
        .iter()
        .map(|r| smoothness(&arm_joints(r.executed.as_ref().unwrap()).unwrap()))
        .collect();
    assert_eq!(s, vec![t[0].smoothness.unwrap(), t[1].smoothness.unwrap()]);
    assert!((raw.smoothness_mean - 0.5 * (s[0] + s[1])).abs() < 1e-12);
    assert!((raw.smoothness_median - 0.5 * (s[0] + s[1])).abs() < 1e-12);
    // Holding still executes almost no joint motion; the toss moves the joints.
    assert!(s[1] < 0.05 && s[0] > 1.0, "{s:?}");
    // The expert is inside every limit, so the rate limiter leaves it succeeding, and
    // nothing inside the limits is aborted.
    assert!(limited.trials[0].success, "{:?}", limited.trials[0].failure);
    assert!(t[0].aborted.is_none() && t[1].aborted.is_none());
    // With the adaptive catch the expert is caught, the platform's record and the
    // re-planned command are kept, and the trials without a run have neither.
    let a = &adaptive.trials;
    assert!(a[0].success, "{:?}", a[0].failure);
    let record = a[0].platform.as_ref().unwrap();
    assert!(record.fused > 5 && !record.prediction_errors.is_empty());
    assert!(a[0].commanded.is_some());
    assert!(t[0].platform.is_none() && t[0].commanded.is_none());
    assert!(a[2].platform.is_none() && a[3].platform.is_none());
    assert_eq!(a[1].failure.as_deref(), Some("not released"));
    let (ok, failed) = ev.example_trials(Execution::OpenLoop);
    assert_eq!(ok.unwrap().index, 0);
    assert_eq!(failed.unwrap().index, 1);
    assert!(!ok.unwrap().ball_height.is_empty());

    // Parts of the trials (as evaluation shards run them), through their bytes and put
    // together in trial order, summarise exactly as the whole: every float the same bits.
    let options = EpisodeOptions::default();
    let mut whole = TrialPart {
        facts: vec![],
        records: vec![vec![]; Execution::ALL.len()],
    };
    for range in [0..1, 1..1, 1..3, 3..4] {
        let part = run_trials(
            "test",
            &inputs,
            range,
            Ball::Light,
            &options,
            &Execution::ALL,
        )
        .unwrap();
        let mut e = Encoder::new();
        e.put(&part);
        let bytes = e.into_bytes();
        let mut d = Decoder::new(&bytes, Path::new("records.bin"));
        let part: TrialPart = d.get().unwrap();
        d.finish().unwrap();
        whole.facts.extend(part.facts);
        for (all, records) in whole.records.iter_mut().zip(part.records) {
            all.extend(records);
        }
    }
    let merged =
        summarise_trials("test", Ball::Light, "cpu, test", &Execution::ALL, whole).unwrap();
    // (The catch planner's time per update is wall-clock time, measured in each episode.)
    let timeless = |e: &MethodEvaluation| {
        let mut e = e.clone();
        for c in &mut e.conditions {
            for p in c.trials.iter_mut().filter_map(|t| t.platform.as_mut()) {
                (p.planner.seconds, p.planner.max_seconds) = (0.0, 0.0);
            }
        }
        format!("{e:?}")
    };
    assert_eq!(timeless(&merged), timeless(&ev));
    // Records that do not cover the trials in order are refused.
    let mut short = run_trials(
        "test",
        &inputs,
        0..4,
        Ball::Light,
        &options,
        &Execution::ALL,
    )
    .unwrap();
    short.records[1].pop();
    let err = summarise_trials("test", Ball::Light, "cpu", &Execution::ALL, short).unwrap_err();
    assert!(
        err.to_string().contains("do not cover trials 0..4"),
        "{err}"
    );
}

fn row(
    method: &str,
    ball: Ball,
    trials: usize,
    successes: usize,
    sr: f64,
    t_gen: f64,
) -> MethodResult {
    let mut r = MethodResult::not_reproduced(method, ball, Execution::OpenLoop, "");
    r.reproduced = true;
    r.trials = trials;
    r.successes = successes;
    r.success_ratio = 100.0 * successes as f64 / trials as f64;
    let (lo, hi) = xembody::eval::metrics::wilson_interval(successes, trials).unwrap();
    r.success_interval = (100.0 * lo, 100.0 * hi);
    r.smoothness_mean = sr;
    r.smoothness_median = sr;
    r.t_gen_seconds = t_gen;
    r.device = "cpu, 2 threads".into();
    r.limit_pass_fraction = 0.5;
    r
}

#[test]
fn tables_and_csv_have_the_papers_layout_and_values() {
    let results = vec![
        row("Ours", Ball::Light, 10, 9, 1.25, 0.5),
        row("Ours", Ball::Tennis, 30, 15, 2.5, 1.5),
        MethodResult::not_reproduced("DAMON", Ball::Light, Execution::OpenLoop, "no public code"),
        MethodResult::not_reproduced("DAMON", Ball::Tennis, Execution::OpenLoop, "no public code"),
    ];
    let t1 = table_one(&results, Execution::OpenLoop).unwrap();
    let lines: Vec<&str> = t1.lines().collect();
    assert_eq!(lines.len(), 4);
    assert!(lines[0].starts_with(
        "| Method | R_success A (%, 95 % CI) | R_success B (%, 95 % CI) | S_r A (rad) | S_r B (rad) | T_gen avg (ms)"
    ));
    // T_gen weighted by trials: (10 * 0.5 + 30 * 1.5) / 40 = 1.25 s.
    assert_eq!(
        lines[2],
        "| Ours | 90.0 (59.6-98.2) | 50.0 (33.2-66.8) | 1.25 | 2.50 | 1250.00 | cpu, 2 threads |"
    );
    assert!(lines[3].starts_with("| DAMON | not reproduced |"));
    // No rows for another execution.
    assert_eq!(
        table_one(&results, Execution::AdaptiveCatch)
            .unwrap()
            .lines()
            .count(),
        2
    );
    let t2 = table_two(&results, Execution::OpenLoop).unwrap();
    // Pooled: 24 / 40 = 60 % (Wilson 44.6-73.7), S_r (10 * 1.25 + 30 * 2.5) / 40 = 2.1875.
    assert!(
        t2.contains("| Ours | 60.0 (44.6-73.7) | 2.19 | 1250.00 |"),
        "{t2}"
    );
    assert!(t2.contains("| DAMON | not reproduced |"));
    let csv = csv_text(&results);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5);
    assert_eq!(lines[0], CSV_COLUMNS.join(","));
    // A comma in a field is quoted; missing numbers are empty.
    let (lo, hi) = results[0].success_interval;
    assert!((lo - 59.585).abs() < 1e-3 && (hi - 98.212).abs() < 1e-3);
    assert_eq!(
        lines[1],
        format!(
            "Ours,light,open_loop,true,10,9,90,{lo},{hi},0,1.25,1.25,0.5,\"cpu, 2 threads\",0.5,0,,,"
        )
    );
    assert!(lines[4].starts_with("DAMON,tennis,open_loop,false,0,0,,"));
    // Side by side: a column per (ball, execution); a missing execution is a dash, a
    // method with no reproduced row is left out.
    let mut adaptive = row("Ours", Ball::Light, 10, 10, 1.25, 0.5);
    adaptive.execution = Execution::AdaptiveCatch;
    let mut with_adaptive = results.clone();
    with_adaptive.push(adaptive);
    let side = success_side_by_side(
        &with_adaptive,
        &[Execution::OpenLoop, Execution::AdaptiveCatch],
    )
    .unwrap();
    let lines: Vec<&str> = side.lines().collect();
    assert_eq!(lines.len(), 3, "{side}");
    assert_eq!(lines[0], "| Method | R_success A, open loop (%) | R_success A, adaptive catch (%) | R_success B, open loop (%) | R_success B, adaptive catch (%) |");
    assert_eq!(
        lines[2],
        "| Ours | 90.0 (59.6-98.2) | 100.0 (72.2-100.0) | 50.0 (33.2-66.8) | — |"
    );
    let dir = std::env::temp_dir().join(format!("xembody-eval-csv-{}", std::process::id()));
    let path = dir.join("results.csv");
    xembody::eval::tables::write_csv(&path, &results).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), csv);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A limit check carried by the input stands in for the harness's own, for the ball it
/// was made for only.
#[test]
fn the_harness_uses_a_carried_limit_check_for_its_ball_only() {
    let (items, _) = expert::generate(1, &[Ball::Light], 7).unwrap();
    let still = frozen(&items[0].trajectory);
    // A report the trajectory does not deserve (it is at rest within every limit): had
    // the harness checked again, the trial would pass.
    let breach = LimitViolation {
        joint: 3,
        kind: LimitKind::Velocity,
        start: 0.5,
        time: 0.5,
        duration: 0.1,
        value: 9.0,
        limit: 2.175,
    };
    let carried = LimitReport {
        violations: vec![breach],
        ..LimitReport::default()
    };
    let inputs = vec![TrialInput::new(still, None, 0.1).with_limit_check(Ball::Light, carried)];
    let options = EpisodeOptions::default();
    let run = |ball| {
        run_trials(
            "test",
            &inputs,
            0..1,
            ball,
            &options,
            &[Execution::OpenLoop],
        )
    };
    let light = run(Ball::Light).unwrap();
    assert!(!light.facts[0].passes_limits);
    let aborted = light.records[0][0]
        .aborted
        .as_ref()
        .expect("aborted by the carried breach");
    assert_eq!((aborted.joint, aborted.start), (3, 0.5));
    let tennis = run(Ball::Tennis).unwrap();
    assert!(
        tennis.facts[0].passes_limits,
        "checked afresh for another ball"
    );
    assert!(tennis.records[0][0].aborted.is_none());
}
