//! The methods Table I compares against, each a real implementation trained or tuned on
//! the same unpaired data the CycleVAE gets (the paired set only for the supervised upper
//! bound and for scoring).
//!
//! The paper's DAMON (code not public) and Vid2Robot (needs video) are not rebuilt: see
//! [`NOT_REPRODUCED`].

pub mod bc;
pub mod demo_task;
pub mod retarget;
pub mod rrt;

pub use bc::{train_bc, PolicyConfig, RobotPolicy};
pub use demo_task::{demo_task, DemoTask};
pub use retarget::{RetargetOptions, Retargeter, WorkspaceMap};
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
