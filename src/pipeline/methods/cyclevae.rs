//! A CycleVAE variant mapping each paired human demonstration to the robot (Ours and the
//! ablations of Table I).

use crate::error::Result;
use crate::eval::harness::TrialInput;
use crate::model::CycleVae;
use crate::pipeline::cyclevae_stage::VariantId;
use crate::pipeline::method::{Method, MethodId, PairedTasks};
use std::time::Instant;

/// human -> robot with one CycleVAE variant, one demonstration at a time (each timed).
pub struct CycleVaeMethod<'a> {
    variant: VariantId,
    model: &'a CycleVae,
    device: String,
}

impl<'a> CycleVaeMethod<'a> {
    /// The method of `variant`'s trained `model`, generating on `device`.
    pub fn new(variant: VariantId, model: &'a CycleVae, device: String) -> Self {
        Self {
            variant,
            model,
            device,
        }
    }
}

impl Method for CycleVaeMethod<'_> {
    fn id(&self) -> MethodId {
        MethodId::CycleVae(self.variant)
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        tasks
            .demos
            .iter()
            .zip(&tasks.experts)
            .map(|(d, e)| {
                let t = Instant::now();
                let robot = self
                    .model
                    .human_to_robot(std::slice::from_ref(d))?
                    .remove(0);
                Ok(TrialInput::new(
                    robot,
                    Some(e.clone()),
                    t.elapsed().as_secs_f64(),
                ))
            })
            .collect()
    }
}
