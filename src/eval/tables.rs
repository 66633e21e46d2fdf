//! Method results as a CSV file and as the paper's Table I and Table II in Markdown.

use super::execution::Execution;
use super::harness::MethodResult;
use super::metrics::wilson_interval;
use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use crate::sim::Ball;
use std::fmt::Write as _;
use std::path::Path;

/// Column names of [`write_csv`], in order.
pub const CSV_COLUMNS: [&str; 19] = [
    "method",
    "ball",
    "execution",
    "reproduced",
    "trials",
    "successes",
    "success_ratio_pct",
    "success_ci95_low_pct",
    "success_ci95_high_pct",
    "limit_aborts",
    "smoothness_mean_rad",
    "smoothness_median_rad",
    "t_gen_s",
    "device",
    "limit_pass_fraction",
    "paired_trials",
    "joint_rmse_rad",
    "hand_error_m",
    "note",
];

/// Quotes a CSV field when it holds a comma, quote or newline (RFC 4180).
pub(crate) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A number as CSV text: shortest round-trip form, empty when not finite.
pub(crate) fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_default()
}

/// The results as CSV text, one row per (method, ball, execution); empty cells for
/// missing numbers.
pub fn csv_text(results: &[MethodResult]) -> String {
    let mut out = CSV_COLUMNS.join(",");
    out.push('\n');
    for r in results {
        let row = [
            csv_field(&r.method),
            r.ball.name().to_string(),
            r.execution.csv_name().to_string(),
            r.reproduced.to_string(),
            r.trials.to_string(),
            r.successes.to_string(),
            num(r.success_ratio),
            num(r.success_interval.0),
            num(r.success_interval.1),
            r.limit_aborts.to_string(),
            num(r.smoothness_mean),
            num(r.smoothness_median),
            num(r.t_gen_seconds),
            csv_field(&r.device),
            num(r.limit_pass_fraction),
            r.paired_trials.to_string(),
            opt(r.joint_rmse),
            opt(r.hand_error),
            csv_field(&r.note),
        ];
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// Writes [`csv_text`] to `path` atomically.
pub fn write_csv(path: &Path, results: &[MethodResult]) -> Result<()> {
    write_atomic(path, csv_text(results).as_bytes())
}

/// Methods in first-appearance order.
fn methods(results: &[MethodResult]) -> Vec<&str> {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.method.as_str()) {
            names.push(&r.method);
        }
    }
    names
}

fn find<'a>(
    results: &'a [MethodResult],
    method: &str,
    ball: Ball,
    execution: Execution,
) -> Option<&'a MethodResult> {
    results
        .iter()
        .find(|r| r.method == method && r.ball == ball && r.execution == execution)
}

fn cell(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "—".to_string()
    }
}

/// A success ratio with its 95 % Wilson interval: "24.0 (14.3-37.4)".
fn with_interval(r: &MethodResult) -> String {
    if !r.success_ratio.is_finite() {
        return "—".to_string();
    }
    format!(
        "{} ({}-{})",
        cell(r.success_ratio, 1),
        cell(r.success_interval.0, 1),
        cell(r.success_interval.1, 1)
    )
}

/// Table I in the paper's layout: method | R_success (%) A, B | S_r (rad) A, B | T_gen avg (ms),
/// with A the light and B the tennis ball, for the rows of `execution`.
/// T_gen is averaged over the balls weighted by trials; the device is listed per method.
/// Rows of methods that are not reproduced say so instead of numbers.
pub fn table_one(results: &[MethodResult], execution: Execution) -> Result<String> {
    if results.is_empty() {
        return Err(Error::invalid("table_one", "no results"));
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| Method | R_success A (%, 95 % CI) | R_success B (%, 95 % CI) | S_r A (rad) | S_r B (rad) | T_gen avg (ms) | device |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|");
    for method in methods(results) {
        let a = find(results, method, Ball::Light, execution);
        let b = find(results, method, Ball::Tennis, execution);
        let rows: Vec<&MethodResult> = [a, b].into_iter().flatten().collect();
        if rows.is_empty() {
            continue;
        }
        if rows.iter().all(|r| !r.reproduced) {
            let note = &rows[0].note;
            let _ = writeln!(out, "| {method} | not reproduced | | | | | {note} |");
            continue;
        }
        let ratio = |r: Option<&MethodResult>| r.map_or("—".into(), with_interval);
        let sr = |r: Option<&MethodResult>| r.map_or("—".into(), |r| cell(r.smoothness_mean, 2));
        let n: usize = rows.iter().filter(|r| r.reproduced).map(|r| r.trials).sum();
        let t_gen = rows
            .iter()
            .filter(|r| r.reproduced)
            .map(|r| r.t_gen_seconds * r.trials as f64)
            .sum::<f64>()
            / n.max(1) as f64;
        let device = rows
            .iter()
            .find(|r| r.reproduced)
            .map_or("", |r| r.device.as_str());
        let _ = writeln!(
            out,
            "| {method} | {} | {} | {} | {} | {} | {device} |",
            ratio(a),
            ratio(b),
            sr(a),
            sr(b),
            cell(1e3 * t_gen, 2)
        );
    }
    Ok(out)
}

/// Table II in the paper's layout: method | R_success (%) | S_r (rad) | T_gen (ms), each method
/// pooled over the balls it was run on (successes and trials summed, S_r and T_gen
/// averaged weighted by trials), for the rows of `execution`.
pub fn table_two(results: &[MethodResult], execution: Execution) -> Result<String> {
    if results.is_empty() {
        return Err(Error::invalid("table_two", "no results"));
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| Method | R_success (%, 95 % CI) | S_r (rad) | T_gen (ms) |"
    );
    let _ = writeln!(out, "|---|---|---|---|");
    for method in methods(results) {
        let rows: Vec<&MethodResult> = results
            .iter()
            .filter(|r| r.method == method && r.execution == execution && r.reproduced)
            .collect();
        let n: usize = rows.iter().map(|r| r.trials).sum();
        if n == 0 {
            let _ = writeln!(out, "| {method} | not reproduced | | |");
            continue;
        }
        let s: usize = rows.iter().map(|r| r.successes).sum();
        let (low, high) = wilson_interval(s, n)?;
        let weighted = |f: &dyn Fn(&MethodResult) -> f64| {
            rows.iter().map(|r| f(r) * r.trials as f64).sum::<f64>() / n as f64
        };
        let _ = writeln!(
            out,
            "| {method} | {} ({}-{}) | {} | {} |",
            cell(100.0 * s as f64 / n as f64, 1),
            cell(100.0 * low, 1),
            cell(100.0 * high, 1),
            cell(weighted(&|r| r.smoothness_mean), 2),
            cell(1e3 * weighted(&|r| r.t_gen_seconds), 2)
        );
    }
    Ok(out)
}

/// Success ratios of every method under each of `executions`, side by side per ball:
/// method | A under each execution | B under each execution (95 % Wilson intervals).
pub fn success_side_by_side(results: &[MethodResult], executions: &[Execution]) -> Result<String> {
    if results.is_empty() || executions.is_empty() {
        return Err(Error::invalid(
            "success_side_by_side",
            "no results or no executions",
        ));
    }
    let mut out = String::from("| Method |");
    for ball in ["A", "B"] {
        for e in executions {
            let _ = write!(out, " R_success {ball}, {} (%) |", e.name());
        }
    }
    out.push_str("\n|---|");
    out.push_str(&"---|".repeat(2 * executions.len()));
    out.push('\n');
    for method in methods(results) {
        let cells: Vec<Option<&MethodResult>> = [Ball::Light, Ball::Tennis]
            .into_iter()
            .flat_map(|ball| executions.iter().map(move |e| (ball, *e)))
            .map(|(ball, e)| find(results, method, ball, e))
            .collect();
        if cells.iter().flatten().all(|r| !r.reproduced) {
            continue;
        }
        let _ = write!(out, "| {method} |");
        for c in cells {
            let _ = write!(out, " {} |", c.map_or("—".into(), with_interval));
        }
        out.push('\n');
    }
    Ok(out)
}
