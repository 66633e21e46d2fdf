//! From camera frames (30 or 60 Hz, with missed frames) to the dataset's 50 Hz grid.
//!
//! A grid time is linearly interpolated between the nearest camera frames before and
//! after it that have a value. A run of up to [`MAX_GAP_FRAMES`] camera frames without a
//! value is bridged that way ("filled"); a longer one leaves the grid times inside it
//! without a value, and a demonstration that needs them is rejected. Nothing is
//! extrapolated beyond the first or last valued frame.

use glam::DVec3;

/// Longest run of camera frames without a value that is filled by interpolation.
pub const MAX_GAP_FRAMES: usize = 5;

/// Values that can be interpolated linearly.
pub trait Lerp: Copy {
    /// `self` at `s = 0`, `other` at `s = 1`.
    fn lerp_to(&self, other: &Self, s: f64) -> Self;
}

impl Lerp for DVec3 {
    fn lerp_to(&self, other: &Self, s: f64) -> Self {
        self.lerp(*other, s)
    }
}

impl<const N: usize> Lerp for [DVec3; N] {
    fn lerp_to(&self, other: &Self, s: f64) -> Self {
        std::array::from_fn(|i| self[i].lerp(other[i], s))
    }
}

/// A value per camera frame, `None` where the frame has none.
#[derive(Clone, Debug)]
pub struct FrameSeries<T> {
    /// Frame times, s, strictly increasing.
    pub times: Vec<f64>,
    pub values: Vec<Option<T>>,
    /// The camera's frame period, s (the median spacing of `times`).
    pub period: f64,
}

/// One grid time's value, or why it has none.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sample<T> {
    /// Interpolated between valued frames; `filled` frames without a value lay between.
    Value { value: T, filled: usize },
    /// Inside a run of `frames` frames without a value, longer than the limit.
    Gap { frames: usize, from: f64 },
    /// Before the first or after the last valued frame.
    Outside,
}

impl<T: Lerp> FrameSeries<T> {
    /// A series from frame times and values (the caller checks that `times` increase).
    pub fn new(times: Vec<f64>, values: Vec<Option<T>>) -> FrameSeries<T> {
        let mut spacing: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        spacing.sort_by(f64::total_cmp);
        let period = spacing.get(spacing.len() / 2).copied().unwrap_or(0.0);
        FrameSeries {
            times,
            values,
            period,
        }
    }

    /// The value at time `t` (see [`Sample`]).
    pub fn at(&self, t: f64) -> Sample<T> {
        // The last frame at or before t, and the first at or after it.
        let after = self.times.partition_point(|&x| x < t);
        let valued_before = (0..(after + 1).min(self.times.len()))
            .rev()
            .find(|&i| self.times[i] <= t && self.values[i].is_some());
        let valued_after = (after..self.times.len()).find(|&i| self.values[i].is_some());
        let (Some(i), Some(j)) = (valued_before, valued_after) else {
            return Sample::Outside;
        };
        let missing = j.saturating_sub(i + 1);
        if missing > MAX_GAP_FRAMES {
            return Sample::Gap {
                frames: missing,
                from: self.times[i],
            };
        }
        let (Some(a), Some(b)) = (&self.values[i], &self.values[j]) else {
            return Sample::Outside;
        };
        let span = self.times[j] - self.times[i];
        let s = if span > 0.0 {
            (t - self.times[i]) / span
        } else {
            0.0
        };
        Sample::Value {
            value: a.lerp_to(b, s),
            filled: missing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(missing: &[usize]) -> FrameSeries<DVec3> {
        let times: Vec<f64> = (0..40).map(|k| k as f64 / 30.0).collect();
        let values = (0..40)
            .map(|k| (!missing.contains(&k)).then(|| DVec3::splat(k as f64 / 30.0)))
            .collect();
        FrameSeries::new(times, values)
    }

    #[test]
    fn a_ramp_is_interpolated_exactly_and_gaps_up_to_the_limit_are_filled() {
        let s = series(&[10, 11, 12, 13, 14]);
        assert!((s.period - 1.0 / 30.0).abs() < 1e-12);
        let Sample::Value { value, filled } = s.at(0.4) else {
            panic!("{:?}", s.at(0.4))
        };
        assert!((value - DVec3::splat(0.4)).length() < 1e-12);
        assert_eq!(filled, 5);
        assert_eq!(s.at(-0.01), Sample::Outside);
        assert_eq!(s.at(39.5 / 30.0), Sample::Outside);
    }

    #[test]
    fn a_gap_one_past_the_limit_has_no_value() {
        let s = series(&[10, 11, 12, 13, 14, 15]);
        assert!(matches!(s.at(0.4), Sample::Gap { frames: 6, .. }));
        // Just outside the gap, values are there.
        assert!(matches!(s.at(9.0 / 30.0), Sample::Value { filled: 0, .. }));
    }
}
