//! Every trial's outcome as one CSV row (`trials.csv`): what the evaluation stage keeps of
//! each trial, in a form whose bytes depend only on the trials, so a sharded evaluation
//! can be checked against an unsharded one.

use super::execution::Execution;
use super::harness::TrialRecord;
use super::tables::{csv_field, num};
use crate::sim::Ball;

/// The header line of `trials.csv` (without its newline).
pub const TRIALS_HEADER: &str =
    "method,ball,execution,trial,success,failure,limit_abort,smoothness_rad,release_s,catch_s";

/// One trial's row of `trials.csv` (without its newline): method label, ball, execution,
/// trial index, success, failure reason, the limit breach it was aborted at, S_r, release
/// and catch times (empty where there is none).
pub fn trial_row(method: &str, ball: Ball, execution: Execution, t: &TrialRecord) -> String {
    let opt = |v: Option<f64>| v.map_or(String::new(), num);
    [
        csv_field(method),
        ball.name().to_string(),
        execution.csv_name().to_string(),
        t.index.to_string(),
        t.success.to_string(),
        csv_field(t.failure.as_deref().unwrap_or("")),
        csv_field(&t.aborted.as_ref().map_or(String::new(), |a| a.to_string())),
        opt(t.smoothness),
        opt(t.release_time),
        opt(t.catch_time),
    ]
    .join(",")
}
