//! Latent alignment: MMD between M_HR(mu_H) and mu_R of the unaligned and the full
//! CycleVAE, and the t-SNE pictures of both.

use super::cyclevae_stage::VariantId;
use super::datasets::Datasets;
use super::figures;
use super::models::TrainedModels;
use crate::data::Trajectory;
use crate::error::Result;
use crate::eval::mmd::{mmd, Mmd};
use crate::model::CycleVae;
use std::path::Path;

/// Training trajectories per embodiment the MMD is measured on.
pub const ALIGNMENT_SAMPLES: usize = 400;

/// MMD^2 before (the unaligned variant) and after (the full loss) alignment.
#[derive(Clone, Copy, Debug)]
pub struct Alignment {
    /// The unaligned model (lambda1 = lambda2 = 0).
    pub before: Mmd,
    /// The full-loss model.
    pub after: Mmd,
}

/// Measures the alignment on the first [`ALIGNMENT_SAMPLES`] training trajectories of each
/// embodiment and draws `tsne_before.png` and `tsne_after.png` into `out`.
pub fn latent_alignment(
    data: &Datasets,
    models: &TrainedModels,
    out: &Path,
    seed: u64,
) -> Result<Alignment> {
    let n = ALIGNMENT_SAMPLES;
    let humans: Vec<Trajectory> = data.human.trajectories().iter().take(n).cloned().collect();
    let robots: Vec<Trajectory> = data.robot.trajectories().iter().take(n).cloned().collect();
    type Rows = Vec<Vec<f32>>;
    let latents = |m: &CycleVae| -> Result<(Rows, Rows)> {
        Ok((m.human_latents(&humans, true)?, m.robot_latents(&robots)?))
    };
    let (hb, rb) = latents(models.cyclevae(VariantId::Unaligned)?)?;
    let (ha, ra) = latents(models.cyclevae(VariantId::Full)?)?;
    let before = mmd(&hb, &rb, None)?;
    let after = mmd(&ha, &ra, None)?;
    figures::tsne_pair(&out.join("tsne.png"), (&hb, &rb), (&ha, &ra), seed)?;
    Ok(Alignment { before, after })
}
