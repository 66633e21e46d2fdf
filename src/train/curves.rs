//! Loss curves: a CSV table of per-step values, rewritten atomically, and its PNG plot.

use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use crate::plot::{line_chart, ChartSpec, Series};
use std::path::{Path, PathBuf};

/// Rows of `step, columns...` kept in memory and flushed to a CSV file.
#[derive(Clone, Debug)]
pub struct CurveLog {
    path: PathBuf,
    columns: Vec<String>,
    rows: Vec<(usize, Vec<f64>)>,
}

impl CurveLog {
    /// A log for `columns` written to `path`; an existing file with the same header is
    /// read back, keeping the rows of steps below `keep_below` (later ones belong to an
    /// interrupted run that is being redone).
    pub fn open(path: &Path, columns: &[&str], keep_below: usize) -> Result<CurveLog> {
        let mut log = CurveLog {
            path: path.to_path_buf(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: Vec::new(),
        };
        if let Ok(text) = std::fs::read_to_string(path) {
            let mut lines = text.lines();
            let header = lines.next().unwrap_or_default();
            if header == log.header() {
                for (i, line) in lines.enumerate() {
                    let mut fields = line.split(',');
                    let step: usize = fields
                        .next()
                        .and_then(|s| s.parse().ok())
                        .ok_or_else(|| Error::format(path, format!("line {}: bad step", i + 2)))?;
                    if step >= keep_below {
                        continue;
                    }
                    let values = fields
                        .map(|f| f.parse::<f64>())
                        .collect::<std::result::Result<Vec<f64>, _>>()
                        .map_err(|e| Error::format(path, format!("line {}: {e}", i + 2)))?;
                    if values.len() != log.columns.len() {
                        return Err(Error::format(
                            path,
                            format!(
                                "line {}: {} values for the {} columns",
                                i + 2,
                                values.len(),
                                log.columns.len()
                            ),
                        ));
                    }
                    log.rows.push((step, values));
                }
            }
        }
        Ok(log)
    }

    fn header(&self) -> String {
        std::iter::once("step".to_string())
            .chain(self.columns.iter().cloned())
            .collect::<Vec<_>>()
            .join(",")
    }

    /// Adds one row.
    pub fn push(&mut self, step: usize, values: &[f64]) -> Result<()> {
        if values.len() != self.columns.len() {
            return Err(Error::shape(
                "CurveLog::push",
                format!("{} values for columns {:?}", values.len(), self.columns),
            ));
        }
        self.rows.push((step, values.to_vec()));
        Ok(())
    }

    /// The rows so far.
    pub fn rows(&self) -> &[(usize, Vec<f64>)] {
        &self.rows
    }

    /// The last row, if any.
    pub fn last(&self) -> Option<&(usize, Vec<f64>)> {
        self.rows.last()
    }

    /// Writes the CSV file atomically.
    pub fn flush(&self) -> Result<()> {
        let mut text = self.header();
        text.push('\n');
        for (step, values) in &self.rows {
            text.push_str(&step.to_string());
            for v in values {
                text.push(',');
                text.push_str(&format!("{v}"));
            }
            text.push('\n');
        }
        write_atomic(&self.path, text.as_bytes())
    }

    /// Plots the named columns (all when `columns` is empty) against step; log y when
    /// [`wants_log_y`] says the values suit it (a negative NLL, say, needs linear).
    pub fn plot(&self, path: &Path, title: &str, columns: &[&str]) -> Result<()> {
        let series: Vec<Series> = self
            .columns
            .iter()
            .enumerate()
            .filter(|(_, c)| columns.is_empty() || columns.contains(&c.as_str()))
            .map(|(i, c)| Series {
                name: c.clone(),
                points: self.rows.iter().map(|(s, v)| (*s as f64, v[i])).collect(),
            })
            .collect();
        let log_y = wants_log_y(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        line_chart(
            path,
            &ChartSpec {
                title,
                x_label: "step",
                y_label: "loss",
                log_y,
            },
            &series,
        )
    }
}

/// Whether a log y axis suits `values`: every finite value is positive (a log axis
/// cannot show the rest, and would drop those series) and they span more than a decade
/// (within one, a log axis gets no labelled tick).
pub fn wants_log_y(values: impl IntoIterator<Item = f64>) -> bool {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        if v <= 0.0 {
            return false;
        }
        lo = lo.min(v);
        hi = hi.max(v);
    }
    hi > 10.0 * lo
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_y_only_for_positive_values_spanning_a_decade() {
        // CycleVAE terms: KL ~50 beside MSE ~0.003.
        assert!(wants_log_y([50.0, 0.003, 0.2, f64::NAN]));
        // A behaviour NLL is negative: linear, or the series would vanish.
        assert!(!wants_log_y([-2.2, 0.0013]));
        assert!(!wants_log_y([0.0, 1.0, 100.0]));
        // MSE alone, within a decade.
        assert!(!wants_log_y([0.0013, 0.003]));
        assert!(!wants_log_y([]));
    }

    #[test]
    fn csv_round_trips_and_resume_drops_later_rows() {
        let dir = std::env::temp_dir().join(format!("xembody-curves-{}", std::process::id()));
        let path = dir.join("train.csv");
        let _ = std::fs::remove_dir_all(&dir);
        let mut log = CurveLog::open(&path, &["total", "kl"], usize::MAX).unwrap();
        for s in 0..5 {
            log.push(s, &[1.0 / (s + 1) as f64, 0.25]).unwrap();
        }
        log.flush().unwrap();
        let back = CurveLog::open(&path, &["total", "kl"], 3).unwrap();
        assert_eq!(back.rows().len(), 3);
        assert_eq!(back.rows()[2], (2, vec![1.0 / 3.0, 0.25]));
        assert!(log.push(9, &[1.0]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
