//! A trajectory: T frames of one embodiment's channels, sampled at a fixed time step.

use super::channels::Embodiment;
use crate::error::{Error, Result};

/// T x channels values of one embodiment, row-major (frame after frame).
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Which body the channels describe.
    pub embodiment: Embodiment,
    /// Seconds between consecutive frames.
    pub dt: f64,
    /// `steps * embodiment.dim()` values, frame-major.
    pub values: Vec<f32>,
}

impl Trajectory {
    /// Builds a trajectory, checking that `values` holds whole frames and is finite.
    pub fn new(embodiment: Embodiment, dt: f64, values: Vec<f32>) -> Result<Self> {
        let dim = embodiment.dim();
        if values.is_empty() || !values.len().is_multiple_of(dim) {
            return Err(Error::shape(
                "Trajectory::new",
                format!(
                    "{} values do not make whole {}-channel {} frames",
                    values.len(),
                    dim,
                    embodiment.name()
                ),
            ));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::invalid(
                "Trajectory::new",
                format!("dt must be > 0, got {dt}"),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite(format!(
                "{} trajectory, frame {}, channel {}",
                embodiment.name(),
                i / dim,
                embodiment.channels()[i % dim]
            )));
        }
        Ok(Self {
            embodiment,
            dt,
            values,
        })
    }

    /// Number of frames.
    pub fn steps(&self) -> usize {
        self.values.len() / self.embodiment.dim()
    }

    /// Channels per frame.
    pub fn dim(&self) -> usize {
        self.embodiment.dim()
    }

    /// One frame's channels.
    pub fn frame(&self, t: usize) -> &[f32] {
        let d = self.dim();
        &self.values[t * d..(t + 1) * d]
    }

    /// One channel over time.
    pub fn channel(&self, c: usize) -> Vec<f32> {
        let d = self.dim();
        (0..self.steps()).map(|t| self.values[t * d + c]).collect()
    }

    /// The first `k` frames as a trajectory of their own (a generation prefix, an initial
    /// state); `k` must be in `1..=steps`.
    pub fn first_frames(&self, k: usize) -> Result<Trajectory> {
        if k == 0 || k > self.steps() {
            return Err(Error::invalid(
                "Trajectory::first_frames",
                format!("{k} frames of a {}-frame trajectory", self.steps()),
            ));
        }
        Trajectory::new(
            self.embodiment,
            self.dt,
            self.values[..k * self.dim()].to_vec(),
        )
    }

    /// Duration from the first to the last frame, in seconds.
    pub fn duration(&self) -> f64 {
        (self.steps().saturating_sub(1)) as f64 * self.dt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_partial_frames_and_names_non_finite_channel() {
        assert!(Trajectory::new(Embodiment::Robot, 0.02, vec![0.0; 13]).is_err());
        let mut v = vec![0.0; 24];
        v[12 + 11] = f32::NAN;
        let err = Trajectory::new(Embodiment::Robot, 0.02, v)
            .unwrap_err()
            .to_string();
        assert!(err.contains("frame 1") && err.contains("ball_z"), "{err}");
        let t =
            Trajectory::new(Embodiment::Robot, 0.02, (0..24).map(|i| i as f32).collect()).unwrap();
        assert_eq!(t.steps(), 2);
        assert_eq!(t.frame(1)[0], 12.0);
        assert_eq!(t.channel(2), vec![2.0, 14.0]);
    }
}
