//! Perturbations of a commanded robot trajectory, for measuring how robust a toss is:
//! the three the expert must survive (issue 13) — a moving average, a joint offset and a
//! delay. Each changes only the command channels (7 joints and 2 synergies); the ball
//! channels are left as they were.

use crate::data::channels::{Embodiment, ROBOT_DIM};
use crate::data::Trajectory;
use crate::error::{Error, Result};

/// Joint and synergy channels: the ones a robot is commanded with.
const COMMAND_CHANNELS: usize = 9;

/// One of the perturbations of this module, with its size: a value to list and name.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Perturbation {
    /// The trajectory unchanged.
    AsPlanned,
    /// [`moving_average`] over this many frames.
    MovingAverage(usize),
    /// [`joint_offset`] by this many radians.
    JointOffset(f64),
    /// [`delay`] by this many frames.
    Delay(usize),
}

impl Perturbation {
    /// The three the expert must survive (issue 13), after the unperturbed trajectory.
    pub const ISSUE_13: [Perturbation; 4] = [
        Perturbation::AsPlanned,
        Perturbation::MovingAverage(5),
        Perturbation::JointOffset(0.05),
        Perturbation::Delay(4),
    ];

    /// Name in tables ("5-frame moving average").
    pub fn name(self) -> String {
        match self {
            Perturbation::AsPlanned => "as planned".into(),
            Perturbation::MovingAverage(k) => format!("{k}-frame moving average"),
            Perturbation::JointOffset(r) => format!("+{r} rad on every joint"),
            Perturbation::Delay(k) => format!("{k}-frame delay"),
        }
    }

    /// The perturbed trajectory.
    pub fn apply(self, traj: &Trajectory) -> Result<Trajectory> {
        match self {
            Perturbation::AsPlanned => {
                robot(traj, "Perturbation::apply")?;
                Ok(traj.clone())
            }
            Perturbation::MovingAverage(k) => moving_average(traj, k),
            Perturbation::JointOffset(r) => joint_offset(traj, r),
            Perturbation::Delay(k) => delay(traj, k),
        }
    }
}

fn robot(traj: &Trajectory, what: &str) -> Result<()> {
    if traj.embodiment != Embodiment::Robot {
        return Err(Error::invalid(
            what,
            format!("expects a robot trajectory, got {:?}", traj.embodiment),
        ));
    }
    Ok(())
}

/// Centred moving average over `frames` frames (odd; the window shrinks at the ends) of
/// the joint and synergy channels.
pub fn moving_average(traj: &Trajectory, frames: usize) -> Result<Trajectory> {
    robot(traj, "moving_average")?;
    if frames == 0 || frames.is_multiple_of(2) {
        return Err(Error::invalid(
            "moving_average",
            format!("window must be odd and positive, got {frames} frames"),
        ));
    }
    let half = frames / 2;
    let steps = traj.steps();
    let mut out = traj.values.clone();
    for k in 0..steps {
        // A symmetric window keeps the average unbiased in time at the ends.
        let reach = half.min(k).min(steps - 1 - k);
        let (lo, hi) = (k - reach, k + reach);
        for c in 0..COMMAND_CHANNELS {
            let sum: f64 = (lo..=hi)
                .map(|i| f64::from(traj.values[i * ROBOT_DIM + c]))
                .sum();
            out[k * ROBOT_DIM + c] = (sum / (hi - lo + 1) as f64) as f32;
        }
    }
    Trajectory::new(Embodiment::Robot, traj.dt, out)
}

/// Every joint channel shifted by `radians`.
pub fn joint_offset(traj: &Trajectory, radians: f64) -> Result<Trajectory> {
    robot(traj, "joint_offset")?;
    if !radians.is_finite() {
        return Err(Error::NonFinite(format!("joint offset {radians}")));
    }
    let mut out = traj.values.clone();
    for frame in out.chunks_mut(ROBOT_DIM) {
        for v in &mut frame[..7] {
            *v += radians as f32;
        }
    }
    Trajectory::new(Embodiment::Robot, traj.dt, out)
}

/// The command channels delayed by `frames` frames (the first frame is held meanwhile).
pub fn delay(traj: &Trajectory, frames: usize) -> Result<Trajectory> {
    robot(traj, "delay")?;
    let steps = traj.steps();
    let mut out = traj.values.clone();
    for k in 0..steps {
        let from = k.saturating_sub(frames);
        for c in 0..COMMAND_CHANNELS {
            out[k * ROBOT_DIM + c] = traj.values[from * ROBOT_DIM + c];
        }
    }
    Trajectory::new(Embodiment::Robot, traj.dt, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> Trajectory {
        let values = (0..10)
            .flat_map(|k| (0..ROBOT_DIM).map(move |c| (k * 100 + c) as f32))
            .collect();
        Trajectory::new(Embodiment::Robot, 0.02, values).unwrap()
    }

    #[test]
    fn moving_average_of_a_ramp_is_the_ramp_and_the_ball_is_untouched() {
        let t = ramp();
        let m = moving_average(&t, 5).unwrap();
        assert_eq!(m, t); // a centred average of a linear ramp is the ramp
        let mut bent = t.clone();
        bent.values[5 * ROBOT_DIM] += 50.0;
        let m = moving_average(&bent, 5).unwrap();
        assert_eq!(m.frame(5)[0], 510.0); // (500 + 50) averaged with 4 unchanged
        assert_eq!(m.frame(3)[0], 310.0);
        assert_eq!(m.frame(0)[0], 0.0); // a window of one frame at the end
        assert_eq!(m.frame(5)[9], bent.frame(5)[9]);
        assert!(moving_average(&t, 4).is_err());
    }

    #[test]
    fn offset_moves_only_joints_and_delay_holds_the_first_frame() {
        let t = ramp();
        let o = joint_offset(&t, 0.5).unwrap();
        assert_eq!(o.frame(2)[6], 206.5);
        assert_eq!(o.frame(2)[7], 207.0);
        let d = delay(&t, 4).unwrap();
        assert_eq!(d.frame(3)[0], 0.0);
        assert_eq!(d.frame(6)[8], 208.0);
        assert_eq!(d.frame(6)[9], 609.0);
    }
}
