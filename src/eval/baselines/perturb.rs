//! Perturbed copies of expert robot trajectories: the Decision Transformer's training set
//! needs trajectories whose outcomes vary, and the expert dataset holds only successes.
//!
//! A [`Perturbation`] changes what decides the toss while keeping the first frame (the
//! initial state the policy is conditioned on) exactly the expert's:
//! - the release and the catch are moved in time by shifting the synergy s1's opening and
//!   closing edges (the hand opens or closes earlier or later than the arm's motion
//!   expects);
//! - the arm's motion is scaled about the first frame, q0 + a (q(t) - q0) (a faster or
//!   slower stroke: a higher or lower toss, a different catch point);
//! - a constant joint offset is blended in over the first 0.5 s (a toss from a different
//!   pose).
//!
//! Each copy draws a severity u ~ U(0, 1) and scales every perturbation by it, so the set
//! spans near-expert trajectories (mostly successes) to strongly perturbed ones (mostly
//! failures). Joints are clamped into the Panda's limits afterwards.
//!
//! The ranges come from one perturbation kind at a time on 30 expert tosses (seed 7):
//! releasing more than about 1 frame late, or scaling the motion below about 0.93x, left
//! the ball in the hand or tossed it too low; releasing early and stronger strokes still
//! succeeded, the latter with a less centred catch; closing the hand up to 4.5 frames
//! late still caught the ball, closing it early caught it at the edge of the capture
//! region. With the ranges below about a third to a half of the copies fail.

use super::bc::clamp_joints;
use crate::data::channels::{Embodiment, ROBOT_DIM, ROBOT_JOINTS};
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::rng::Rng;

/// Largest shift of the hand's opening (release) edge, frames (4 frames = 80 ms at 50 Hz).
pub const MAX_RELEASE_SHIFT: f64 = 4.0;
/// Largest shift of the hand's closing (catch) edge, frames (200 ms).
pub const MAX_CATCH_SHIFT: f64 = 10.0;
/// Largest relative change of the arm motion's amplitude (0.3 = 0.7x to 1.3x).
pub const MAX_AMPLITUDE_CHANGE: f64 = 0.3;
/// Largest constant joint offset, rad.
pub const MAX_JOINT_OFFSET: f64 = 0.08;
/// Time over which the joint offset is blended in, s.
pub const OFFSET_BLEND_TIME: f64 = 0.5;

/// One perturbation of an expert trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perturbation {
    /// Frames the hand's opening edge is delayed by (negative: earlier).
    pub release_shift: f64,
    /// Frames the hand's closing edge is delayed by (negative: earlier).
    pub catch_shift: f64,
    /// Factor the arm's motion about the first frame is scaled by.
    pub amplitude: f64,
    /// Joint offset reached after [`OFFSET_BLEND_TIME`], rad.
    pub joint_offset: [f64; 7],
}

impl Perturbation {
    /// No change at all.
    pub const NONE: Perturbation = Perturbation {
        release_shift: 0.0,
        catch_shift: 0.0,
        amplitude: 1.0,
        joint_offset: [0.0; 7],
    };

    /// A random perturbation: severity u ~ U(0, 1), then each part uniform within u times
    /// its largest value.
    pub fn sample(rng: &mut Rng) -> Perturbation {
        let u = rng.uniform();
        let mut sym = |max: f64| u * rng.range(-max, max);
        Perturbation {
            release_shift: sym(MAX_RELEASE_SHIFT),
            catch_shift: sym(MAX_CATCH_SHIFT),
            amplitude: 1.0 + sym(MAX_AMPLITUDE_CHANGE),
            joint_offset: std::array::from_fn(|_| sym(MAX_JOINT_OFFSET)),
        }
    }

    /// The perturbed copy of a robot trajectory (first frame unchanged, joints clamped into
    /// the limits, synergy 1 into [0, 1]).
    pub fn apply(&self, traj: &Trajectory) -> Result<Trajectory> {
        if traj.embodiment != Embodiment::Robot || traj.steps() < 2 {
            return Err(Error::invalid(
                "Perturbation::apply",
                "needs a robot trajectory of at least 2 frames",
            ));
        }
        let values = [
            self.release_shift,
            self.catch_shift,
            self.amplitude,
            self.joint_offset.iter().sum(),
        ];
        if !values.iter().all(|v: &f64| v.is_finite()) {
            return Err(Error::NonFinite(format!("perturbation {self:?}")));
        }
        let n = traj.steps();
        let q0: Vec<f32> = traj.frame(0)[ROBOT_JOINTS].to_vec();
        let s1 = traj.channel(7);
        let shifted = shift_edges(&s1, self.release_shift, self.catch_shift);
        let mut out = traj.clone();
        for (t, frame) in out.values.chunks_mut(ROBOT_DIM).enumerate().take(n) {
            let blend = smoothstep(t as f64 * traj.dt / OFFSET_BLEND_TIME);
            for j in ROBOT_JOINTS {
                let q = q0[j] as f64 + self.amplitude * (frame[j] - q0[j]) as f64;
                frame[j] = (q + blend * self.joint_offset[j]) as f32;
            }
            frame[7] = shifted[t];
        }
        clamp_joints(&mut out);
        // The first frame is the initial state: keep it bit-exact (clamping could only
        // have moved it if the expert's own first frame were outside the limits).
        out.values[..ROBOT_DIM].copy_from_slice(traj.frame(0));
        Ok(out)
    }
}

/// Cubic smooth step on [0, 1] (0 below, 1 above).
fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// Value of `x` at fractional frame `t` (linear interpolation, clamped to the ends).
fn sample_at(x: &[f32], t: f64) -> f32 {
    let last = (x.len() - 1) as f64;
    let t = t.clamp(0.0, last);
    let i = (t.floor() as usize).min(x.len() - 2);
    let w = (t - i as f64) as f32;
    x[i] * (1.0 - w) + x[i + 1] * w
}

/// Synergy 1 with its opening edge delayed by `release` frames and its closing edge by
/// `catch` frames. The edges are the first fall below 0.5 and the next rise above it;
/// frames before the midpoint of the open phase follow the release shift, frames after it
/// the catch shift. Without both edges the channel is returned unchanged.
pub fn shift_edges(s1: &[f32], release: f64, catch: f64) -> Vec<f32> {
    if s1.len() < 2 {
        return s1.to_vec();
    }
    let open = s1.iter().position(|&v| v < 0.5);
    let close = open.and_then(|o| s1[o..].iter().position(|&v| v > 0.5).map(|c| o + c));
    let (Some(open), Some(close)) = (open, close) else {
        return s1.to_vec();
    };
    let mid = 0.5 * (open + close) as f64;
    (0..s1.len())
        .map(|t| {
            let t = t as f64;
            let shift = if t < mid { release } else { catch };
            sample_at(s1, t - shift)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_move_by_the_shift() {
        // Closed for 10 frames, open for 10, closed again.
        let s1: Vec<f32> = (0..30)
            .map(|t| if (10..20).contains(&t) { 0.0 } else { 1.0 })
            .collect();
        let out = shift_edges(&s1, 2.0, -3.0);
        let open = out.iter().position(|&v| v < 0.5).unwrap();
        let close = open + out[open..].iter().position(|&v| v > 0.5).unwrap();
        assert_eq!((open, close), (12, 17));
        // Fractional shift interpolates linearly: half a frame late, frame 10 is 0.5.
        let half = shift_edges(&s1, 0.5, 0.0);
        assert_eq!(half[10], 0.5);
        assert_eq!(half[9], 1.0);
    }

    #[test]
    fn none_changes_nothing_and_amplitude_scales_about_the_first_frame() {
        let mut values = Vec::new();
        for t in 0..8 {
            let mut f = [0.0f32; ROBOT_DIM];
            f[3] = -1.0 - 0.05 * t as f32;
            f[7] = 1.0;
            values.extend(f);
        }
        let traj = Trajectory::new(Embodiment::Robot, 0.02, values).unwrap();
        let same = Perturbation::NONE.apply(&traj).unwrap();
        assert_eq!(same.values, traj.values);
        let scaled = Perturbation {
            amplitude: 2.0,
            ..Perturbation::NONE
        }
        .apply(&traj)
        .unwrap();
        // q4(t) = -1 - 0.05 t scaled by 2 about -1: -1 - 0.1 t.
        for t in 0..8 {
            let want = -1.0 - 0.1 * t as f32;
            assert!((scaled.frame(t)[3] - want).abs() < 1e-6, "frame {t}");
        }
    }
}
