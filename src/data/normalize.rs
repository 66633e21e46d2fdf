//! Per-channel normalisation statistics: z-scores of every channel over all frames.
//!
//! Models see `(x - mean) / std` per channel; their outputs are mapped back with the same
//! numbers. Statistics come from the training set and are reused for validation and
//! generated data, so they are a value of their own rather than a property of one dataset.

use super::channels::Embodiment;
use super::trajectory::Trajectory;
use crate::error::{Error, Result};

/// Smallest standard deviation used for scaling, in the channel's unit (m, rad or synergy).
///
/// A channel that is (nearly) constant, such as a synergy the expert never uses, would
/// otherwise be divided by ~0 and amplify rounding noise into huge values. 1e-3 is far
/// below the spread of every channel that moves (centimetres, tenths of a radian).
pub const STD_FLOOR: f64 = 1e-3;

/// Mean and (floored) standard deviation of each channel of one embodiment.
#[derive(Clone, Debug, PartialEq)]
pub struct NormStats {
    /// Which layout the statistics belong to.
    pub embodiment: Embodiment,
    /// Per-channel mean over all frames.
    pub mean: Vec<f64>,
    /// Per-channel population standard deviation over all frames, at least [`STD_FLOOR`].
    pub std: Vec<f64>,
}

impl NormStats {
    /// Statistics over every frame of `trajectories` (all of `embodiment`).
    ///
    /// Two passes in f64 (mean, then squared deviations) so the result does not suffer the
    /// cancellation of a one-pass sum of squares.
    pub fn from_trajectories(embodiment: Embodiment, trajectories: &[Trajectory]) -> Result<Self> {
        let dim = embodiment.dim();
        if let Some((i, t)) = trajectories
            .iter()
            .enumerate()
            .find(|(_, t)| t.embodiment != embodiment)
        {
            return Err(Error::invalid(
                "NormStats::from_trajectories",
                format!(
                    "trajectory {i} is {}, expected {}",
                    t.embodiment.name(),
                    embodiment.name()
                ),
            ));
        }
        let frames: usize = trajectories.iter().map(|t| t.steps()).sum();
        if frames == 0 {
            return Err(Error::invalid(
                "NormStats::from_trajectories",
                "no frames to take statistics over",
            ));
        }
        let mut mean = vec![0.0f64; dim];
        for t in trajectories {
            for frame in t.values.chunks_exact(dim) {
                for (m, &v) in mean.iter_mut().zip(frame) {
                    *m += v as f64;
                }
            }
        }
        mean.iter_mut().for_each(|m| *m /= frames as f64);
        let mut var = vec![0.0f64; dim];
        for t in trajectories {
            for frame in t.values.chunks_exact(dim) {
                for ((s, &v), m) in var.iter_mut().zip(frame).zip(&mean) {
                    let d = v as f64 - m;
                    *s += d * d;
                }
            }
        }
        let std = var
            .iter()
            .map(|s| (s / frames as f64).sqrt().max(STD_FLOOR))
            .collect();
        Ok(Self {
            embodiment,
            mean,
            std,
        })
    }

    /// Channels per frame.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The z-scored copy of `trajectory`.
    pub fn normalize(&self, trajectory: &Trajectory) -> Result<Trajectory> {
        self.check(trajectory.embodiment, "NormStats::normalize")?;
        let mut out = trajectory.clone();
        self.normalize_in_place(&mut out.values)?;
        Ok(out)
    }

    /// The trajectory in channel units again (inverse of [`normalize`](Self::normalize)).
    pub fn denormalize(&self, trajectory: &Trajectory) -> Result<Trajectory> {
        self.check(trajectory.embodiment, "NormStats::denormalize")?;
        let mut out = trajectory.clone();
        self.denormalize_in_place(&mut out.values)?;
        Ok(out)
    }

    /// Z-scores a flat frame-major buffer in place: any number of whole frames, e.g. a batch
    /// `[n, T * channels]`.
    pub fn normalize_in_place(&self, values: &mut [f32]) -> Result<()> {
        self.check_len(values.len(), "NormStats::normalize_in_place")?;
        let scale: Vec<f64> = self.std.iter().map(|s| 1.0 / s).collect();
        for frame in values.chunks_exact_mut(self.dim()) {
            for ((v, m), k) in frame.iter_mut().zip(&self.mean).zip(&scale) {
                *v = ((*v as f64 - m) * k) as f32;
            }
        }
        Ok(())
    }

    /// Maps a flat frame-major buffer of z-scores back to channel units in place.
    pub fn denormalize_in_place(&self, values: &mut [f32]) -> Result<()> {
        self.check_len(values.len(), "NormStats::denormalize_in_place")?;
        for frame in values.chunks_exact_mut(self.dim()) {
            for ((v, m), s) in frame.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v as f64 * s + m) as f32;
            }
        }
        Ok(())
    }

    fn check(&self, embodiment: Embodiment, op: &str) -> Result<()> {
        if embodiment != self.embodiment {
            return Err(Error::invalid(
                op,
                format!(
                    "statistics are for {} data, got a {} trajectory",
                    self.embodiment.name(),
                    embodiment.name()
                ),
            ));
        }
        Ok(())
    }

    fn check_len(&self, len: usize, op: &'static str) -> Result<()> {
        if !len.is_multiple_of(self.dim()) {
            return Err(Error::shape(
                op,
                format!("{len} values are not whole {}-channel frames", self.dim()),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::channels::ROBOT_DIM;

    fn robot(values: Vec<f32>) -> Trajectory {
        Trajectory::new(Embodiment::Robot, 0.02, values).unwrap()
    }

    #[test]
    fn stats_match_hand_computation_and_floor_constant_channels() {
        // Two frames per trajectory, channel 0 takes 1, 2, 3, 6 (mean 3, var 3.5), channel 1
        // is constant (std floored), the rest zero.
        let mut a = vec![0.0; 2 * ROBOT_DIM];
        let mut b = vec![0.0; 2 * ROBOT_DIM];
        a[0] = 1.0;
        a[ROBOT_DIM] = 2.0;
        b[0] = 3.0;
        b[ROBOT_DIM] = 6.0;
        for v in [&mut a, &mut b] {
            v[1] = 5.0;
            v[ROBOT_DIM + 1] = 5.0;
        }
        let s =
            NormStats::from_trajectories(Embodiment::Robot, &[robot(a.clone()), robot(b)]).unwrap();
        assert_eq!(s.mean[0], 3.0);
        assert_eq!(s.std[0], 3.5f64.sqrt());
        assert_eq!(s.mean[1], 5.0);
        assert_eq!(s.std[1], STD_FLOOR);
        let n = s.normalize(&robot(a)).unwrap();
        assert!((n.values[0] as f64 - (1.0 - 3.0) / 3.5f64.sqrt()).abs() < 1e-6);
        assert_eq!(n.values[1], 0.0);
        let back = s.denormalize(&n).unwrap();
        assert!((back.values[0] - 1.0).abs() < 1e-6);
        assert_eq!(back.values[1], 5.0);
    }

    #[test]
    fn rejects_other_embodiment_and_partial_frames() {
        let s = NormStats::from_trajectories(Embodiment::Robot, &[robot(vec![1.0; ROBOT_DIM])])
            .unwrap();
        let human = Trajectory::new(Embodiment::Human, 0.02, vec![0.0; 31]).unwrap();
        assert!(s
            .normalize(&human)
            .unwrap_err()
            .to_string()
            .contains("human"));
        assert!(s.normalize_in_place(&mut [0.0; 13]).is_err());
        assert!(
            NormStats::from_trajectories(Embodiment::Human, &[robot(vec![1.0; ROBOT_DIM])])
                .is_err()
        );
    }
}
