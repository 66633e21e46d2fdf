//! The methods Table I compares against, each a real implementation trained or tuned on
//! the same unpaired data the CycleVAE gets, except the supervised upper bound (`paired`),
//! which is trained on a paired training set of its own; the paired evaluation set is
//! only for scoring. The Decision Transformer (`decision`) adds simulated, return-labelled
//! perturbations of the robot data (`perturb`, `returns`, `labelled`).
//!
//! The paper's DAMON (code not public) and Vid2Robot (needs video) are not rebuilt: see
//! [`NOT_REPRODUCED`].

pub mod bc;
pub mod decision;
pub mod demo_task;
pub mod labelled;
pub mod paired;
pub mod perturb;
pub mod retarget;
pub mod returns;
pub mod rrt;

pub use bc::{train_bc, PolicyConfig, RobotPolicy};
pub use decision::{train_decision, DecisionConfig, DecisionTransformer};
pub use demo_task::{demo_task, DemoTask};
pub use labelled::LabelledSet;
pub use paired::{train_paired, PairedConfig, PairedMapping};
pub use perturb::Perturbation;
pub use retarget::{RetargetOptions, Retargeter, WorkspaceMap};
pub use returns::{episode_return, ReturnTerms, MAX_RETURN};
pub use rrt::{CollisionModel, RrtConfig, RrtPlan, RrtPlanner};

/// The paper's baselines that cannot be rebuilt faithfully, with the reason shown in
/// their table rows (no numbers are produced for them).
pub const NOT_REPRODUCED: [(&str, &str); 2] = [
    (
        "DAMON",
        "not reproduced: the authors' latent-space planner has no public code",
    ),
    (
        "Vid2Robot",
        "not reproduced: a video-conditioned policy needs video input, which these datasets do not have",
    ),
];
