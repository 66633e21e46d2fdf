//! Every method on the paired evaluation tasks in the simulator, ball by ball, as typed
//! results (a method id with its evaluation).

use super::method::{Method, MethodId, PairedTasks, NOT_REPRODUCED};
use crate::data::dataset::Dataset;
use crate::error::Result;
use crate::eval::harness::{evaluate_method, ConditionEvaluation, MethodEvaluation, MethodResult};
use crate::eval::trial_rows::{trial_row, TRIALS_HEADER};
use crate::eval::Execution;
use crate::sim::{Ball, EpisodeOptions};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One method's evaluation on one ball, under every execution.
#[derive(Clone, Debug)]
pub struct Evaluated {
    /// Which method.
    pub id: MethodId,
    /// Every execution's results and trial records.
    pub evaluation: MethodEvaluation,
}

/// For each ball with paired tasks: every method in `methods`' order under each of
/// `executions`, then the rows of the methods that are not reproduced. `progress` gets
/// one line per method and ball as each finishes (the stage takes minutes, and its
/// output may be a log file rather than a terminal).
pub fn evaluate_methods(
    methods: &[Box<dyn Method + '_>],
    paired_human: &Dataset,
    paired_robot: &Dataset,
    options: &EpisodeOptions,
    executions: &[Execution],
    progress: &mut dyn FnMut(String),
) -> Result<Vec<Evaluated>> {
    let mut evaluations = Vec::new();
    let mut balls = Vec::new();
    for ball in Ball::ALL {
        let tasks = PairedTasks::of_ball(paired_human, paired_robot, ball)?;
        if !tasks.is_empty() {
            balls.push((ball, tasks));
        }
    }
    let (total, mut done) = (balls.len() * methods.len(), 0);
    for (ball, tasks) in balls {
        for method in methods {
            let id = method.id();
            let started = Instant::now();
            let trials = method.generate(&tasks)?;
            let evaluation = evaluate_method(
                id.label(),
                ball,
                &trials,
                &method.device(),
                options,
                executions,
            )?;
            done += 1;
            let seconds = started.elapsed().as_secs_f64();
            progress(progress_line(&evaluation, seconds, done, total));
            evaluations.push(Evaluated { id, evaluation });
        }
        for id in NOT_REPRODUCED {
            evaluations.push(Evaluated {
                id,
                evaluation: not_reproduced(id, ball, executions),
            });
        }
    }
    Ok(evaluations)
}

/// `   tennis ball, Ours (CycleVAE): 50 trials, success open loop 0.0 % (50 at a joint
/// limit), ...; 0.3 s (25 of 46)`: the progress line of one method on one ball.
fn progress_line(evaluation: &MethodEvaluation, seconds: f64, done: usize, total: usize) -> String {
    let mut results = evaluation.results().peekable();
    let Some(first) = results.peek() else {
        return format!("   evaluated {done} of {total}: no executions asked for");
    };
    let (ball, method, trials) = (first.ball.name(), first.method.clone(), first.trials);
    let successes: Vec<String> = results
        .map(|r| match r.limit_aborts {
            0 => format!("{} {:.1} %", r.execution.name(), r.success_ratio),
            n => format!(
                "{} {:.1} % ({n} at a joint limit)",
                r.execution.name(),
                r.success_ratio
            ),
        })
        .collect();
    format!(
        "   {ball} ball, {method}: {trials} trials, success {}; {seconds:.1} s ({done} of {total})",
        successes.join(", ")
    )
}

/// The number-less rows (one per execution) of a method that is not reproduced.
pub fn not_reproduced(id: MethodId, ball: Ball, executions: &[Execution]) -> MethodEvaluation {
    MethodEvaluation {
        conditions: executions
            .iter()
            .map(|&execution| ConditionEvaluation {
                result: MethodResult::not_reproduced(
                    id.label(),
                    ball,
                    execution,
                    id.not_reproduced_note().unwrap_or(""),
                ),
                trials: vec![],
            })
            .collect(),
    }
}

/// Folder of the evaluation stage's files (`trials.csv`, shard folders) in a run folder.
pub fn evaluation_dir(run: &Path) -> PathBuf {
    run.join("evaluation")
}

/// File name of every trial's outcome in [`evaluation_dir`].
pub const TRIALS_FILE: &str = "trials.csv";

/// `trials.csv` of `evaluations`: the header, then every trial's row, ball by ball, method
/// by method in evaluation order, each execution's trials in index order.
pub fn trial_table(evaluations: &[Evaluated]) -> String {
    let mut out = format!("{TRIALS_HEADER}\n");
    for e in evaluations {
        for c in &e.evaluation.conditions {
            for t in &c.trials {
                out.push_str(&trial_row(
                    e.id.label(),
                    c.result.ball,
                    c.result.execution,
                    t,
                ));
                out.push('\n');
            }
        }
    }
    out
}

/// The results of every evaluation, each method's rows in execution order.
pub fn result_rows(evaluations: &[Evaluated]) -> Vec<MethodResult> {
    evaluations
        .iter()
        .flat_map(|e| e.evaluation.results().cloned())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn not_reproduced_rows_carry_the_label_and_note_in_every_execution() {
        let e = not_reproduced(MethodId::Damon, Ball::Light, &Execution::ALL);
        assert!(!e.reproduced());
        for execution in Execution::ALL {
            let r = e.result(execution).unwrap();
            assert_eq!(r.method, "DAMON");
            assert!(!r.reproduced);
            assert!(r.note.contains("code not public"));
        }
        let rows = result_rows(&[Evaluated {
            id: MethodId::Damon,
            evaluation: e,
        }]);
        let executions: Vec<Execution> = rows.iter().map(|r| r.execution).collect();
        assert_eq!(executions, Execution::ALL);
    }

    #[test]
    fn the_progress_line_names_the_ball_method_and_every_executions_outcome() {
        let mut e = not_reproduced(MethodId::Damon, Ball::Tennis, &Execution::ALL);
        for (i, c) in e.conditions.iter_mut().enumerate() {
            c.result.trials = 50;
            c.result.success_ratio = 10.0 * i as f64;
            c.result.limit_aborts = if i == 0 { 7 } else { 0 };
        }
        let line = progress_line(&e, 2.26, 3, 46);
        assert_eq!(
            line,
            "   tennis ball, DAMON: 50 trials, success open loop 0.0 % (7 at a joint limit), \
             rate limiter 10.0 %, adaptive catch 20.0 %; 2.3 s (3 of 46)"
        );
        let none = MethodEvaluation { conditions: vec![] };
        assert_eq!(
            progress_line(&none, 0.0, 1, 2),
            "   evaluated 1 of 2: no executions asked for"
        );
    }
}
