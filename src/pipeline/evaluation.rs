//! Every method on the paired evaluation tasks in the simulator, ball by ball, as typed
//! results (a method id with its evaluation).

use super::method::{Method, MethodId, PairedTasks, NOT_REPRODUCED};
use crate::data::dataset::Dataset;
use crate::error::Result;
use crate::eval::harness::{evaluate_method, MethodEvaluation, MethodResult};
use crate::sim::{Ball, EpisodeOptions};

/// One method's evaluation on one ball.
#[derive(Clone, Debug)]
pub struct Evaluated {
    /// Which method.
    pub id: MethodId,
    /// Both conditions' results and trial records.
    pub evaluation: MethodEvaluation,
}

/// For each ball with paired tasks: every method in `methods`' order, then the rows of
/// the methods that are not reproduced.
pub fn evaluate_methods(
    methods: &[Box<dyn Method + '_>],
    paired_human: &Dataset,
    paired_robot: &Dataset,
    options: &EpisodeOptions,
) -> Result<Vec<Evaluated>> {
    let mut evaluations = Vec::new();
    for ball in Ball::ALL {
        let tasks = PairedTasks::of_ball(paired_human, paired_robot, ball)?;
        if tasks.is_empty() {
            continue;
        }
        for method in methods {
            let id = method.id();
            let trials = method.generate(&tasks)?;
            let evaluation = evaluate_method(id.label(), ball, &trials, &method.device(), options)?;
            evaluations.push(Evaluated { id, evaluation });
        }
        for id in NOT_REPRODUCED {
            evaluations.push(Evaluated {
                id,
                evaluation: not_reproduced(id, ball),
            });
        }
    }
    Ok(evaluations)
}

/// The number-less rows (both conditions) of a method that is not reproduced.
pub fn not_reproduced(id: MethodId, ball: Ball) -> MethodEvaluation {
    let row = MethodResult::not_reproduced(
        id.label(),
        ball,
        false,
        id.not_reproduced_note().unwrap_or(""),
    );
    MethodEvaluation {
        filtered: MethodResult {
            limit_filter: true,
            ..row.clone()
        },
        raw: row,
        raw_trials: vec![],
        filtered_trials: vec![],
    }
}

/// The results of every evaluation, each method's unfiltered row then its filtered one.
pub fn result_rows(evaluations: &[Evaluated]) -> Vec<MethodResult> {
    evaluations
        .iter()
        .flat_map(|e| [e.evaluation.raw.clone(), e.evaluation.filtered.clone()])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn not_reproduced_rows_carry_the_label_and_note_in_both_conditions() {
        let e = not_reproduced(MethodId::Damon, Ball::Light);
        assert_eq!(e.raw.method, "DAMON");
        assert!(!e.raw.limit_filter && e.filtered.limit_filter);
        assert!(!e.raw.reproduced && !e.filtered.reproduced);
        assert_eq!(e.filtered.note, e.raw.note);
        assert!(e.raw.note.contains("code not public"));
        let rows = result_rows(&[Evaluated {
            id: MethodId::Damon,
            evaluation: e,
        }]);
        assert_eq!(rows.len(), 2);
        assert!(!rows[0].limit_filter && rows[1].limit_filter);
    }
}
