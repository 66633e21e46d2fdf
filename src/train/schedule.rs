//! Learning-rate schedules.

/// The learning rate as a function of the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LrSchedule {
    /// The same rate every step.
    Constant(f32),
    /// Linear warm-up from 0 to `peak` over `warmup` steps, then cosine decay to
    /// `peak * floor` at step `total`.
    WarmupCosine {
        /// Largest rate, reached at the end of warm-up.
        peak: f32,
        /// Warm-up length in steps.
        warmup: usize,
        /// Step at which the decay reaches its floor.
        total: usize,
        /// Final rate as a fraction of `peak`.
        floor: f32,
    },
}

impl LrSchedule {
    /// The rate at `step` (0-based).
    pub fn at(&self, step: usize) -> f32 {
        match *self {
            LrSchedule::Constant(lr) => lr,
            LrSchedule::WarmupCosine {
                peak,
                warmup,
                total,
                floor,
            } => {
                if step < warmup {
                    return peak * (step + 1) as f32 / warmup as f32;
                }
                let span = total.saturating_sub(warmup).max(1);
                let progress = ((step - warmup) as f32 / span as f32).min(1.0);
                let cosine = 0.5 * (1.0 + (std::f32::consts::PI * progress).cos());
                peak * (floor + (1.0 - floor) * cosine)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_cosine_hits_its_corners() {
        let s = LrSchedule::WarmupCosine {
            peak: 1e-3,
            warmup: 10,
            total: 110,
            floor: 0.1,
        };
        assert!((s.at(0) - 1e-4).abs() < 1e-9);
        assert!((s.at(9) - 1e-3).abs() < 1e-9);
        assert!((s.at(60) - 1e-3 * 0.55).abs() < 1e-8, "{}", s.at(60));
        assert!((s.at(110) - 1e-4).abs() < 1e-9);
        assert!((s.at(10_000) - 1e-4).abs() < 1e-9);
        assert_eq!(LrSchedule::Constant(0.5).at(7), 0.5);
    }
}
