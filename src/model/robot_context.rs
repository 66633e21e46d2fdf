//! Robot context for the no-expert path: for a robot's initial state, a whole robot
//! trajectory from the robot's own dataset that starts (nearly) there.
//!
//! Why: the CycleVAE maps whole trajectories, and a start held still for 128 steps is a
//! trajectory its robot encoder never saw (every training trajectory tosses). Measured at
//! the paper scale: the held starts of all 100 paired tasks decode to one human start
//! outside the demonstrations' range (wrist at y 0.24 m, z 0.98 m against real starts at
//! y -0.06..0.16 m, z 1.0..1.2 m), and 0 of 100 synthesized tosses succeed; with a
//! robot-dataset toss from the same state as context, 94 of 100 do. No human data is
//! involved: the context is the robot's own experience of tossing from that state.

use crate::data::channels::Embodiment;
use crate::data::dataset::Dataset;
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};
use crate::rng::Rng;

/// Nearest trajectories a start's context is drawn from: enough that starts sharing one
/// state (every paired task starts at the home pose) get varied contexts.
pub const DEFAULT_CONTEXT_POOL: usize = 16;

/// Mixed into the seed of the per-start choice.
const CHOICE_STREAM: u64 = 0x5C0E_C7A1;

/// For each robot start (its frame 0 counts), one of the `pool` trajectories of
/// `robot_data` whose first frames are nearest to it (Euclidean distance in the dataset's
/// normalised units), picked by `seed` and the start's index so that starts sharing a
/// state get different contexts. The returned trajectories are the dataset's, unchanged.
pub fn robot_contexts(
    starts: &[Trajectory],
    robot_data: &Dataset,
    pool: usize,
    seed: u64,
) -> Result<Vec<Trajectory>> {
    const OP: &str = "robot_contexts";
    if robot_data.embodiment() != Embodiment::Robot || robot_data.is_empty() {
        return Err(Error::invalid(
            OP,
            format!(
                "needs a non-empty robot dataset, got {} {} trajectories",
                robot_data.len(),
                robot_data.embodiment().name()
            ),
        ));
    }
    if pool == 0 {
        return Err(Error::invalid(OP, "pool must be >= 1"));
    }
    let stats = robot_data.stats();
    let first_frames: Vec<Vec<f32>> = robot_data
        .trajectories()
        .iter()
        .map(|t| normalized_frame0(t, stats))
        .collect::<Result<_>>()?;
    starts
        .iter()
        .enumerate()
        .map(|(i, start)| {
            if start.embodiment != Embodiment::Robot {
                return Err(Error::invalid(
                    OP,
                    format!("start {i} is a {} trajectory", start.embodiment.name()),
                ));
            }
            let s = normalized_frame0(start, stats)?;
            let mut by_distance: Vec<(f32, usize)> = first_frames
                .iter()
                .enumerate()
                .map(|(j, f)| (squared_distance(&s, f), j))
                .collect();
            // Ties (identical starts) keep dataset order, so the choice is reproducible.
            by_distance.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let candidates = pool.min(by_distance.len());
            let pick = Rng::for_item(seed ^ CHOICE_STREAM, i as u64).below(candidates);
            Ok(robot_data.trajectories()[by_distance[pick].1].clone())
        })
        .collect()
}

fn normalized_frame0(
    t: &Trajectory,
    stats: &crate::data::normalize::NormStats,
) -> Result<Vec<f32>> {
    Ok(stats.normalize(&t.first_frames(1)?)?.values)
}

fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::channels::{DT, ROBOT_DIM, STEPS};
    use crate::data::dataset::ItemInfo;
    use crate::sim::Ball;
    use crate::task::TaskParams;

    /// A robot trajectory whose every value is `v` (first frame) then `v + 1`.
    fn traj(v: f32) -> Trajectory {
        let mut values = vec![v; ROBOT_DIM];
        values.extend(vec![v + 1.0; (STEPS - 1) * ROBOT_DIM]);
        Trajectory::new(Embodiment::Robot, DT, values).unwrap()
    }

    fn dataset(values: &[f32]) -> Dataset {
        let trajectories: Vec<Trajectory> = values.iter().map(|&v| traj(v)).collect();
        let info = (0..values.len())
            .map(|i| {
                let task = TaskParams::sample(&mut Rng::new(i as u64), Ball::Tennis);
                ItemInfo::generated(i as u64, 0, task, true)
            })
            .collect();
        Dataset::new(trajectories, info).unwrap()
    }

    #[test]
    fn picks_among_the_nearest_first_frames_reproducibly() {
        let data = dataset(&[0.0, 10.0, 0.2, 9.0, -0.1, 30.0]);
        let start = Trajectory::new(Embodiment::Robot, DT, vec![0.05; ROBOT_DIM]).unwrap();
        // pool 1: the single nearest first frame (0.0).
        let one = robot_contexts(std::slice::from_ref(&start), &data, 1, 0).unwrap();
        assert_eq!(one[0], traj(0.0));
        // pool 3: always one of 0.0, 0.2, -0.1, never the far ones; same seed, same picks.
        let starts = vec![start.clone(); 40];
        let a = robot_contexts(&starts, &data, 3, 7).unwrap();
        assert_eq!(a, robot_contexts(&starts, &data, 3, 7).unwrap());
        let near = [traj(0.0), traj(0.2), traj(-0.1)];
        assert!(a.iter().all(|t| near.contains(t)));
        // Starts sharing a state get different contexts (all three appear).
        assert!(near.iter().all(|n| a.contains(n)));
        assert!(robot_contexts(std::slice::from_ref(&start), &data, 0, 0).is_err());
        let human = Trajectory::new(Embodiment::Human, DT, vec![0.0; 31]).unwrap();
        assert!(robot_contexts(&[human], &data, 1, 0).is_err());
    }
}
