//! The paper's metrics (success ratio, smoothness S_r) and the paired-set errors.

use crate::data::channels::ROBOT_JOINTS;
use crate::data::{Embodiment, Trajectory};
use crate::error::{Error, Result};

/// R_success = S / N * 100 %, the percentage of successful trials.
pub fn success_ratio(successes: &[bool]) -> Result<f64> {
    if successes.is_empty() {
        return Err(Error::invalid("success_ratio", "no trials"));
    }
    Ok(100.0 * successes.iter().filter(|&&s| s).count() as f64 / successes.len() as f64)
}

/// The 95 % Wilson score interval of a success proportion: (low, high) as fractions.
///
/// For k successes in n trials, p = k / n and z = 1.959964 (the 97.5 % normal quantile):
/// centre (p + z^2 / 2n) / (1 + z^2 / n), half-width z sqrt(p (1 - p) / n + z^2 / 4n^2)
/// / (1 + z^2 / n) (Wilson 1927). Unlike the normal interval it stays inside [0, 1] and is
/// not empty at 0 or n successes.
pub fn wilson_interval(successes: usize, trials: usize) -> Result<(f64, f64)> {
    if trials == 0 || successes > trials {
        return Err(Error::invalid(
            "wilson_interval",
            format!("{successes} successes in {trials} trials"),
        ));
    }
    let z = 1.959_963_984_540_054;
    let n = trials as f64;
    let p = successes as f64 / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    // The bounds are exactly 0 at no successes and 1 at all (centre -+ half cancels there
    // up to rounding).
    let low = if successes == 0 { 0.0 } else { centre - half };
    let high = if successes == trials {
        1.0
    } else {
        centre + half
    };
    Ok((low, high))
}

/// S_r = sum_i || theta_i - theta_(i+1) ||_2 over consecutive frames of the 7 arm joints
/// (radians; synergies and ball excluded), the paper's smoothness measure: lower is smoother.
///
/// `joints` holds frames of 7 joint angles each; every method is scored on the joint
/// trajectory the simulator executed, sampled at the same rate.
pub fn smoothness(joints: &[[f64; 7]]) -> f64 {
    joints
        .windows(2)
        .map(|w| {
            (0..7)
                .map(|j| (w[1][j] - w[0][j]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum()
}

/// The 7 arm joint angles of each frame of a robot trajectory.
pub fn arm_joints(trajectory: &Trajectory) -> Result<Vec<[f64; 7]>> {
    if trajectory.embodiment != Embodiment::Robot {
        return Err(Error::invalid("arm_joints", "needs a robot trajectory"));
    }
    Ok((0..trajectory.steps())
        .map(|t| {
            let f = trajectory.frame(t);
            let mut q = [0.0; 7];
            for (j, c) in ROBOT_JOINTS.enumerate() {
                q[j] = f[c] as f64;
            }
            q
        })
        .collect())
}

/// Root-mean-square joint error (rad) between two robot trajectories of equal length,
/// over the 7 arm joints and all frames.
pub fn joint_rmse(a: &Trajectory, b: &Trajectory) -> Result<f64> {
    let (qa, qb) = (arm_joints(a)?, arm_joints(b)?);
    if qa.len() != qb.len() {
        return Err(Error::shape(
            "joint_rmse",
            format!("{} vs {} frames", qa.len(), qb.len()),
        ));
    }
    let sum: f64 = qa
        .iter()
        .zip(&qb)
        .map(|(x, y)| (0..7).map(|j| (x[j] - y[j]).powi(2)).sum::<f64>())
        .sum();
    Ok((sum / (7 * qa.len()) as f64).sqrt())
}

/// Mean Euclidean distance between two equally long sequences of 3-D points (m).
pub fn mean_position_error(a: &[[f64; 3]], b: &[[f64; 3]]) -> Result<f64> {
    if a.len() != b.len() || a.is_empty() {
        return Err(Error::shape(
            "mean_position_error",
            format!("{} vs {} points", a.len(), b.len()),
        ));
    }
    Ok(a.iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .sum::<f64>()
        / a.len() as f64)
}

/// Median of a sample (NaNs excluded); None when empty.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_its_closed_forms() {
        let z2 = 1.959_963_984_540_054f64.powi(2);
        // No successes: [0, z^2 / (n + z^2)]; all successes: [n / (n + z^2), 1].
        let (lo, hi) = wilson_interval(0, 50).unwrap();
        assert_eq!(lo, 0.0);
        assert!((hi - z2 / (50.0 + z2)).abs() < 1e-12);
        let (lo, hi) = wilson_interval(50, 50).unwrap();
        assert!((lo - 50.0 / (50.0 + z2)).abs() < 1e-12);
        assert!((hi - 1.0).abs() < 1e-12);
        // 10 of 20: the tabulated 0.2993-0.7007, symmetric about 0.5.
        let (lo, hi) = wilson_interval(10, 20).unwrap();
        assert!((lo - 0.2993).abs() < 1e-4 && (hi - 0.7007).abs() < 1e-4);
        assert!(wilson_interval(3, 2).is_err() && wilson_interval(0, 0).is_err());
    }

    #[test]
    fn metrics_match_hand_computed_cases() {
        assert_eq!(success_ratio(&[true, false, true, true]).unwrap(), 75.0);
        assert!(success_ratio(&[]).is_err());
        // Steps (3,4,0..) then (0,0,..): lengths 5 and 5.
        let q = [
            [0.0; 7],
            [3.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [3.0, 4.0, 0.0, 0.0, 0.0, 0.0, 5.0],
        ];
        assert!((smoothness(&q) - 10.0).abs() < 1e-12);
        let mut a = vec![0.0f32; 2 * 12];
        let mut b = a.clone();
        a[0] = 1.0;
        b[12 + 6] = -1.0;
        let ta = Trajectory::new(Embodiment::Robot, 0.02, a).unwrap();
        let tb = Trajectory::new(Embodiment::Robot, 0.02, b).unwrap();
        // Two non-zero differences of 1 over 14 entries.
        assert!((joint_rmse(&ta, &tb).unwrap() - (2.0f64 / 14.0).sqrt()).abs() < 1e-12);
        let e = mean_position_error(
            &[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]],
            &[[3.0, 4.0, 0.0], [1.0, 1.0, 1.0]],
        )
        .unwrap();
        assert!((e - 2.5).abs() < 1e-12);
        assert_eq!(median(&[3.0, 1.0, 2.0, f64::NAN]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0]), Some(2.5));
    }
}
