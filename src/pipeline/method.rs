//! Methods as values: every method and baseline of Table I behind one trait, named by an
//! enum whose labels are the tables' display strings.

use super::cyclevae_stage::VariantId;
use crate::data::dataset::Dataset;
use crate::data::Trajectory;
use crate::error::{Error, Result};
use crate::eval::harness::TrialInput;
use crate::sim::Ball;

/// A method or baseline of the experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MethodId {
    /// The scripted expert's own trajectories (the reference).
    ScriptedExpert,
    /// A CycleVAE variant mapping the paired human demonstrations (human -> robot).
    CycleVae(VariantId),
    /// A method's trajectories projected onto the Panda's limits.
    Projected(Projectable),
    /// Behavior-transformer continuations of the demonstrations, mapped by the CycleVAE.
    BehaviorDemos,
    /// The no-expert path from each task's initial robot state.
    NoHuman,
    /// Kinematic retargeting by damped-least-squares IK.
    Retargeting,
    /// The dynamic RRT* planner.
    Rrt,
    /// The transformer behaviour-cloning policy.
    ImitationLearning,
    /// The return-conditioned Decision Transformer.
    DecisionTransformer,
    /// The paired supervised mapping (upper bound).
    PairedMapping,
    /// DAMON (not reproduced).
    Damon,
    /// Vid2Robot (not reproduced).
    Vid2Robot,
}

/// The methods whose trajectories are also evaluated after the projection onto the limits
/// ([`crate::sim::limit_projection`]): every generated method, so that each one is
/// compared with the same chance of being executed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Projectable {
    /// A CycleVAE variant, human -> robot.
    CycleVae(VariantId),
    /// Behavior-transformer demonstrations mapped by the CycleVAE.
    BehaviorDemos,
    /// The no-human path.
    NoHuman,
    /// Kinematic retargeting.
    Retargeting,
    /// The dynamic RRT* planner.
    Rrt,
    /// The behaviour-cloning policy.
    ImitationLearning,
    /// The Decision Transformer.
    DecisionTransformer,
    /// The paired supervised mapping.
    PairedMapping,
}

impl Projectable {
    /// The projectable method `id` names, if it is one.
    pub fn of(id: MethodId) -> Option<Projectable> {
        match id {
            MethodId::CycleVae(v) => Some(Projectable::CycleVae(v)),
            MethodId::BehaviorDemos => Some(Projectable::BehaviorDemos),
            MethodId::NoHuman => Some(Projectable::NoHuman),
            MethodId::Retargeting => Some(Projectable::Retargeting),
            MethodId::Rrt => Some(Projectable::Rrt),
            MethodId::ImitationLearning => Some(Projectable::ImitationLearning),
            MethodId::DecisionTransformer => Some(Projectable::DecisionTransformer),
            MethodId::PairedMapping => Some(Projectable::PairedMapping),
            _ => None,
        }
    }

    /// The method whose trajectories are projected.
    pub fn base(self) -> MethodId {
        match self {
            Projectable::CycleVae(v) => MethodId::CycleVae(v),
            Projectable::BehaviorDemos => MethodId::BehaviorDemos,
            Projectable::NoHuman => MethodId::NoHuman,
            Projectable::Retargeting => MethodId::Retargeting,
            Projectable::Rrt => MethodId::Rrt,
            Projectable::ImitationLearning => MethodId::ImitationLearning,
            Projectable::DecisionTransformer => MethodId::DecisionTransformer,
            Projectable::PairedMapping => MethodId::PairedMapping,
        }
    }

    /// The base method's label followed by " + limit projection".
    fn label(self) -> &'static str {
        match self {
            Projectable::CycleVae(VariantId::Full) => "Ours (CycleVAE) + limit projection",
            Projectable::CycleVae(VariantId::NoCycle) => "Ours without L_cycle + limit projection",
            Projectable::CycleVae(VariantId::NoAlign) => {
                "Ours without L_mean + L_cov + limit projection"
            }
            Projectable::CycleVae(VariantId::NoCov) => "Ours without L_cov + limit projection",
            Projectable::CycleVae(VariantId::Unaligned) => {
                "Ours unaligned (lambda1 = lambda2 = 0) + limit projection"
            }
            Projectable::BehaviorDemos => {
                "Ours (behavior transformer demos -> CycleVAE) + limit projection"
            }
            Projectable::NoHuman => "Ours (behavior transformer, no human) + limit projection",
            Projectable::Retargeting => "Kinematic retargeting (DLS IK) + limit projection",
            Projectable::Rrt => "Dynamic RRT* + limit projection",
            Projectable::ImitationLearning => {
                "Imitation learning (transformer BC) + limit projection"
            }
            Projectable::DecisionTransformer => {
                "Decision Transformer (return-conditioned) + limit projection"
            }
            Projectable::PairedMapping => {
                "Supervised paired mapping (upper bound) + limit projection"
            }
        }
    }
}

/// The paper's baselines that are not rebuilt: their rows carry a note instead of numbers.
pub const NOT_REPRODUCED: [MethodId; 2] = [MethodId::Damon, MethodId::Vid2Robot];

impl MethodId {
    /// The method's name in the tables and results.csv.
    pub fn label(self) -> &'static str {
        match self {
            MethodId::ScriptedExpert => "Scripted expert (reference)",
            MethodId::CycleVae(VariantId::Full) => "Ours (CycleVAE)",
            MethodId::CycleVae(VariantId::NoCycle) => "Ours without L_cycle",
            MethodId::CycleVae(VariantId::NoAlign) => "Ours without L_mean + L_cov",
            MethodId::CycleVae(VariantId::NoCov) => "Ours without L_cov",
            MethodId::CycleVae(VariantId::Unaligned) => "Ours unaligned (lambda1 = lambda2 = 0)",
            MethodId::Projected(p) => p.label(),
            MethodId::BehaviorDemos => "Ours (behavior transformer demos -> CycleVAE)",
            MethodId::NoHuman => "Ours (behavior transformer, no human)",
            MethodId::Retargeting => "Kinematic retargeting (DLS IK)",
            MethodId::Rrt => "Dynamic RRT*",
            MethodId::ImitationLearning => "Imitation learning (transformer BC)",
            MethodId::DecisionTransformer => "Decision Transformer (return-conditioned)",
            MethodId::PairedMapping => "Supervised paired mapping (upper bound)",
            MethodId::Damon => "DAMON",
            MethodId::Vid2Robot => "Vid2Robot",
        }
    }

    /// Why a method is not reproduced (None for the methods that are).
    pub fn not_reproduced_note(self) -> Option<&'static str> {
        match self {
            MethodId::Damon => {
                Some("the authors' latent-space planner: code not public, not rebuilt")
            }
            MethodId::Vid2Robot => {
                Some("needs video demonstrations: not applicable to keypoint data")
            }
            _ => None,
        }
    }

    /// Whether the method generates its trajectories (everything but the expert).
    pub fn is_generated(self) -> bool {
        self != MethodId::ScriptedExpert
    }

    /// Every method and baseline, each projectable one also projected.
    pub fn all() -> Vec<MethodId> {
        let bases = VariantId::ALL.map(MethodId::CycleVae).into_iter().chain([
            MethodId::BehaviorDemos,
            MethodId::NoHuman,
            MethodId::Retargeting,
            MethodId::Rrt,
            MethodId::ImitationLearning,
            MethodId::DecisionTransformer,
            MethodId::PairedMapping,
        ]);
        let mut all = vec![MethodId::ScriptedExpert];
        for base in bases {
            all.push(base);
            if let Some(p) = Projectable::of(base) {
                all.push(MethodId::Projected(p));
            }
        }
        all.extend(NOT_REPRODUCED);
        all
    }

    /// The method whose [`MethodId::label`] is `label` (reading a shard manifest), if any.
    pub fn from_label(label: &str) -> Option<MethodId> {
        MethodId::all().into_iter().find(|id| id.label() == label)
    }
}

/// Paired tasks given to a method: each task's human demonstration, the expert robot
/// trajectory of the same task, and its ball, in the same order.
#[derive(Clone, Debug)]
pub struct PairedTasks {
    /// Human demonstrations of the tasks.
    pub demos: Vec<Trajectory>,
    /// Expert robot trajectories of the same tasks.
    pub experts: Vec<Trajectory>,
    /// The ball of each task.
    pub balls: Vec<Ball>,
}

impl PairedTasks {
    /// The tasks of a paired set (human and robot datasets in the same order) that toss
    /// `ball` (by the robot metadata's ball), in dataset order.
    pub fn of_ball(human: &Dataset, robot: &Dataset, ball: Ball) -> Result<PairedTasks> {
        check_paired(human, robot)?;
        let idx: Vec<usize> = robot
            .info()
            .iter()
            .enumerate()
            .filter(|(_, i)| i.ball == Some(ball))
            .map(|(k, _)| k)
            .collect();
        Ok(PairedTasks {
            demos: idx
                .iter()
                .map(|&i| human.trajectories()[i].clone())
                .collect(),
            experts: idx
                .iter()
                .map(|&i| robot.trajectories()[i].clone())
                .collect(),
            balls: vec![ball; idx.len()],
        })
    }

    /// The first `n` tasks of a paired set, whatever their ball (a task without one is
    /// taken as the tennis ball's).
    pub fn first(human: &Dataset, robot: &Dataset, n: usize) -> Result<PairedTasks> {
        check_paired(human, robot)?;
        let n = n.min(robot.len());
        Ok(PairedTasks {
            demos: human.trajectories()[..n].to_vec(),
            experts: robot.trajectories()[..n].to_vec(),
            balls: robot.info()[..n]
                .iter()
                .map(|i| i.ball.unwrap_or(Ball::Tennis))
                .collect(),
        })
    }

    /// Number of tasks.
    pub fn len(&self) -> usize {
        self.experts.len()
    }

    /// Whether there are no tasks.
    pub fn is_empty(&self) -> bool {
        self.experts.is_empty()
    }

    /// Each task's first robot frame (the initial state the robot-only methods start from).
    pub fn robot_starts(&self) -> Result<Vec<Trajectory>> {
        self.experts.iter().map(|e| e.first_frames(1)).collect()
    }
}

fn check_paired(human: &Dataset, robot: &Dataset) -> Result<()> {
    if human.len() != robot.len() {
        return Err(Error::invalid(
            "paired tasks",
            format!(
                "{} human demonstrations but {} robot trajectories",
                human.len(),
                robot.len()
            ),
        ));
    }
    Ok(())
}

/// A method of the experiment: makes one robot trajectory per paired task, timing the
/// generation itself.
pub trait Method {
    /// Which method this is.
    fn id(&self) -> MethodId;

    /// Where it generates ("cpu, 2 threads", an adapter name, ...).
    fn device(&self) -> String;

    /// One trial per task, in task order, each with the task's expert trajectory and the
    /// measured generation time per trajectory.
    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ablation_labels_follow_the_variant_descriptions() {
        for v in [VariantId::NoCycle, VariantId::NoAlign, VariantId::NoCov] {
            let label = format!("Ours {}", v.description().trim_start_matches("ablation: "));
            assert_eq!(MethodId::CycleVae(v).label(), label);
        }
        assert_eq!(
            MethodId::CycleVae(VariantId::Full).label(),
            "Ours (CycleVAE)"
        );
    }

    #[test]
    fn projected_labels_are_the_base_label_plus_the_projection() {
        let all = VariantId::ALL
            .iter()
            .map(|v| Projectable::CycleVae(*v))
            .chain([
                Projectable::BehaviorDemos,
                Projectable::NoHuman,
                Projectable::Retargeting,
                Projectable::Rrt,
                Projectable::ImitationLearning,
                Projectable::DecisionTransformer,
                Projectable::PairedMapping,
            ]);
        for p in all {
            assert_eq!(Projectable::of(p.base()), Some(p));
            assert_eq!(
                MethodId::Projected(p).label(),
                format!("{} + limit projection", p.base().label())
            );
        }
        assert_eq!(Projectable::of(MethodId::ScriptedExpert), None);
        assert_eq!(Projectable::of(MethodId::Damon), None);
    }

    #[test]
    fn every_method_is_listed_once_and_found_by_its_label() {
        let all = MethodId::all();
        for id in &all {
            // A new variant must be listed in `all` (this match stops compiling first).
            match id {
                MethodId::ScriptedExpert
                | MethodId::CycleVae(_)
                | MethodId::Projected(_)
                | MethodId::BehaviorDemos
                | MethodId::NoHuman
                | MethodId::Retargeting
                | MethodId::Rrt
                | MethodId::ImitationLearning
                | MethodId::DecisionTransformer
                | MethodId::PairedMapping
                | MethodId::Damon
                | MethodId::Vid2Robot => {}
            }
            assert_eq!(
                MethodId::from_label(id.label()),
                Some(*id),
                "{}",
                id.label()
            );
        }
        assert_eq!(all.len(), 1 + 2 * (VariantId::ALL.len() + 7) + 2);
        assert_eq!(MethodId::from_label("Ours (CycleVAE) "), None);
    }

    #[test]
    fn only_damon_and_vid2robot_carry_a_note() {
        for id in NOT_REPRODUCED {
            assert!(id.not_reproduced_note().is_some());
        }
        assert_eq!(MethodId::Rrt.not_reproduced_note(), None);
        assert!(!MethodId::ScriptedExpert.is_generated());
        assert!(MethodId::NoHuman.is_generated());
    }
}
