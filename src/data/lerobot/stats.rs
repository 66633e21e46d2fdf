//! Per-feature statistics as LeRobot's `meta/stats.json` holds them: for each dimension
//! of a feature, `min`, `max`, `mean`, `std` (population, divided by the count) and the
//! quantiles `q01`, `q10`, `q50`, `q90`, `q99`, plus `count` (frames).
//!
//! Everything is computed in f64 from the values as stored (f32 or i64). The quantiles are
//! exact (linear interpolation between order statistics, NumPy's default), where LeRobot's
//! recorder estimates them from a histogram.

use crate::error::{Error, Result};

/// The quantiles written, with their names.
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// Statistics of one feature, one entry per dimension.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureStats {
    /// Smallest value.
    pub min: Vec<f64>,
    /// Largest value.
    pub max: Vec<f64>,
    /// Mean.
    pub mean: Vec<f64>,
    /// Population standard deviation.
    pub std: Vec<f64>,
    /// The [`QUANTILES`], in order, each per dimension.
    pub quantiles: Vec<Vec<f64>>,
    /// Number of frames.
    pub count: u64,
}

/// Quantile `q` of sorted `v` (linear interpolation; `v` not empty).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

impl FeatureStats {
    /// Statistics of `values`, `dim` values per frame, frame after frame; `what` names the
    /// feature in errors (no frames, a non-finite value).
    pub fn of(values: &[f64], dim: usize, what: &str) -> Result<Self> {
        if dim == 0 || values.is_empty() || !values.len().is_multiple_of(dim) {
            return Err(Error::invalid(
                what,
                format!(
                    "statistics need whole frames: {} values of {dim} per frame",
                    values.len()
                ),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite(format!(
                "{what}: frame {} dimension {} is {}",
                i / dim,
                i % dim,
                values[i]
            )));
        }
        let n = values.len() / dim;
        let mut out = FeatureStats {
            min: Vec::with_capacity(dim),
            max: Vec::with_capacity(dim),
            mean: Vec::with_capacity(dim),
            std: Vec::with_capacity(dim),
            quantiles: vec![Vec::with_capacity(dim); QUANTILES.len()],
            count: n as u64,
        };
        for d in 0..dim {
            let mut col: Vec<f64> = values.iter().skip(d).step_by(dim).copied().collect();
            let mean = col.iter().sum::<f64>() / n as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
            col.sort_by(f64::total_cmp);
            out.min.push(col[0]);
            out.max.push(col[n - 1]);
            out.mean.push(mean);
            out.std.push(var.sqrt());
            for (slot, (_, q)) in out.quantiles.iter_mut().zip(QUANTILES) {
                slot.push(quantile(&col, q));
            }
        }
        Ok(out)
    }

    /// The statistics by name, in the order LeRobot writes them: `min`, `max`, `mean`,
    /// `std`, `count` (as f64), the quantiles.
    pub fn entries(&self) -> Vec<(&'static str, Vec<f64>)> {
        let mut v = vec![
            ("min", self.min.clone()),
            ("max", self.max.clone()),
            ("mean", self.mean.clone()),
            ("std", self.std.clone()),
            ("count", vec![self.count as f64]),
        ];
        for ((name, _), q) in QUANTILES.iter().zip(&self.quantiles) {
            v.push((name, q.clone()));
        }
        v
    }

    /// The statistics as a JSON object (`count` as an integer).
    pub fn to_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        for (name, values) in self.entries() {
            let v = if name == "count" {
                serde_json::json!([self.count])
            } else {
                serde_json::json!(values)
            };
            m.insert(name.to_string(), v);
        }
        serde_json::Value::Object(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_per_dimension() {
        // Two dimensions, four frames.
        let v = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 4.0, 40.0];
        let s = FeatureStats::of(&v, 2, "x").unwrap();
        assert_eq!(s.min, [1.0, 10.0]);
        assert_eq!(s.max, [4.0, 40.0]);
        assert_eq!(s.mean, [2.5, 25.0]);
        assert!((s.std[0] - 1.25f64.sqrt()).abs() < 1e-15);
        assert_eq!(s.quantiles[2], [2.5, 25.0]); // median
        assert!((s.quantiles[0][0] - 1.03).abs() < 1e-12); // 0.01 * 3 = 0.03 past 1
        assert_eq!(s.count, 4);
        assert!(FeatureStats::of(&[1.0, f64::NAN], 1, "y")
            .unwrap_err()
            .to_string()
            .contains("y: frame 1"));
        assert!(FeatureStats::of(&[1.0, 2.0, 3.0], 2, "z").is_err());
    }
}
