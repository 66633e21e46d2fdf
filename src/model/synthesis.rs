//! Robot motion with no human present (the paper's Fig. 2, ii.b and iii): from a robot's
//! initial state, a human prefix through the robot->human mapping, its continuation by
//! the behavior transformer, and the completed demonstration mapped back to the robot.
//!
//! The CycleVAE maps whole 128-step trajectories, so a robot start is given to it as a
//! trajectory: the initial state held for all steps (the robot standing with the ball in
//! its hand), or better a robot trajectory prefix (for example a planner's first frames)
//! padded by holding its last frame, which shows the encoder motion and not only a pose.
//! Only the first `prefix_frames` frames of the decoded human trajectory are kept: they
//! fix the arm pose and the ball, and everything after them is the transformer's, which
//! knows how a toss unfolds while the decoded rendering of a robot at rest does not.

use super::behavior::{BehaviorTransformer, Sampling};
use crate::data::channels::{Embodiment, ROBOT_DIM, STEPS};
use crate::data::trajectory::Trajectory;
use crate::error::{Error, Result};

/// The two directions of a learned human <-> robot mapping of whole trajectories
/// (implemented by the CycleVAE).
pub trait EmbodimentMap {
    /// Human demonstrations for robot trajectories.
    fn robot_to_human(&self, trajectories: &[Trajectory]) -> Result<Vec<Trajectory>>;
    /// Robot trajectories for human demonstrations.
    fn human_to_robot(&self, demos: &[Trajectory]) -> Result<Vec<Trajectory>>;
}

/// How the no-expert path conditions and samples the transformer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthesisOptions {
    /// Frames of the mapped human trajectory kept as the transformer's prefix (>= 1).
    pub prefix_frames: usize,
    /// How the transformer draws each frame.
    pub sampling: Sampling,
    /// Index of the first start in a larger run split into calls (start `i` draws the
    /// noise of item `first_item + i`; see [`BehaviorTransformer::generate_items`]).
    pub first_item: usize,
}

impl Default for SynthesisOptions {
    /// One prefix frame (the initial pose and ball), sampling at temperature 1.
    fn default() -> Self {
        Self {
            prefix_frames: 1,
            sampling: Sampling::Temperature(1.0),
            first_item: 0,
        }
    }
}

/// One synthesized demonstration: the human motion the transformer made and the robot
/// trajectory mapped from it.
#[derive(Clone, Debug, PartialEq)]
pub struct Synthesized {
    /// The completed human demonstration ([`STEPS`] frames).
    pub human: Trajectory,
    /// Its robot trajectory ([`STEPS`] frames).
    pub robot: Trajectory,
}

/// A [`STEPS`]-frame robot trajectory: `prefix`, then its last frame held.
pub fn hold_robot_prefix(prefix: &Trajectory) -> Result<Trajectory> {
    if prefix.embodiment != Embodiment::Robot {
        return Err(Error::invalid(
            "hold_robot_prefix",
            format!("needs a robot trajectory, got {}", prefix.embodiment.name()),
        ));
    }
    if prefix.steps() > STEPS {
        return Err(Error::invalid(
            "hold_robot_prefix",
            format!("prefix has {} frames, more than {STEPS}", prefix.steps()),
        ));
    }
    let mut values = prefix.values.clone();
    let last = prefix.frame(prefix.steps() - 1).to_vec();
    for _ in prefix.steps()..STEPS {
        values.extend_from_slice(&last);
    }
    Trajectory::new(Embodiment::Robot, prefix.dt, values)
}

/// One robot trajectory from a 12-value initial state (7 joint angles, 2 synergies, ball
/// xyz) with the default options; `seed` picks the transformer's sampling noise.
pub fn synthesize_without_expert(
    map: &impl EmbodimentMap,
    transformer: &BehaviorTransformer,
    robot_initial_state: &[f32],
    seed: u64,
) -> Result<Trajectory> {
    if robot_initial_state.len() != ROBOT_DIM {
        return Err(Error::invalid(
            "synthesize_without_expert",
            format!(
                "robot initial state has {} values, needs {ROBOT_DIM} (7 joints, 2 synergies, ball xyz)",
                robot_initial_state.len()
            ),
        ));
    }
    let start = Trajectory::new(
        Embodiment::Robot,
        crate::data::channels::DT,
        robot_initial_state.to_vec(),
    )?;
    let mut out = synthesize_batch(
        map,
        transformer,
        &[start],
        &SynthesisOptions::default(),
        seed,
    )?;
    Ok(out.remove(0).robot)
}

/// The batched no-expert path: one synthesized demonstration per robot start (each a
/// robot trajectory of 1 to [`STEPS`] frames: an initial state or a prefix), all in one
/// CycleVAE and one transformer call. Demonstration `i` draws element `i` of the noise
/// stream `seed` (see [`BehaviorTransformer::generate`]).
pub fn synthesize_batch(
    map: &impl EmbodimentMap,
    transformer: &BehaviorTransformer,
    robot_starts: &[Trajectory],
    options: &SynthesisOptions,
    seed: u64,
) -> Result<Vec<Synthesized>> {
    const OP: &str = "synthesize_batch";
    if robot_starts.is_empty() {
        return Err(Error::invalid(OP, "no robot starts given"));
    }
    if options.prefix_frames == 0 || options.prefix_frames >= STEPS {
        return Err(Error::invalid(
            OP,
            format!(
                "prefix_frames must be in 1..{STEPS}, got {}",
                options.prefix_frames
            ),
        ));
    }
    let held = robot_starts
        .iter()
        .map(hold_robot_prefix)
        .collect::<Result<Vec<_>>>()?;
    let mapped = map.robot_to_human(&held)?;
    if mapped.len() != held.len() {
        return Err(Error::invalid(
            OP,
            format!(
                "robot_to_human returned {} demos for {} trajectories",
                mapped.len(),
                held.len()
            ),
        ));
    }
    let k = options.prefix_frames;
    let prefixes = mapped
        .iter()
        .enumerate()
        .map(|(i, h)| {
            if h.embodiment != Embodiment::Human || h.steps() < k {
                return Err(Error::invalid(
                    OP,
                    format!(
                        "robot_to_human gave item {i} as a {}-frame {} trajectory; need >= {k} human frames",
                        h.steps(),
                        h.embodiment.name()
                    ),
                ));
            }
            Trajectory::new(Embodiment::Human, h.dt, h.values[..k * h.dim()].to_vec())
        })
        .collect::<Result<Vec<_>>>()?;
    let humans = transformer.generate_items(
        &prefixes,
        STEPS - k,
        options.sampling,
        seed,
        options.first_item,
    )?;
    let robots = map.human_to_robot(&humans)?;
    if robots.len() != humans.len() {
        return Err(Error::invalid(
            OP,
            format!(
                "human_to_robot returned {} trajectories for {} demos",
                robots.len(),
                humans.len()
            ),
        ));
    }
    Ok(humans
        .into_iter()
        .zip(robots)
        .map(|(human, robot)| Synthesized { human, robot })
        .collect())
}
