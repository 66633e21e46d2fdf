//! A method followed by the projection onto the Panda's limits
//! ([`crate::sim::limit_projection`]): each generated trajectory moved as little as
//! possible, with its frames and timing kept, so that libfranka would execute it.

use crate::error::{Error, Result};
use crate::eval::harness::TrialInput;
use crate::pipeline::method::{Method, MethodId, PairedTasks, Projectable};
use crate::sim::limit_projection::{project, ProjectionOptions};
use rayon::prelude::*;
use std::time::Instant;

/// Another method's trajectories, each projected onto the limits; the projection's time
/// is added to the trial's generation time.
pub struct ProjectedMethod<'a> {
    id: MethodId,
    inner: Box<dyn Method + 'a>,
    options: ProjectionOptions,
}

impl<'a> ProjectedMethod<'a> {
    /// `inner`'s trajectories projected with the default options; an error when `inner`
    /// is not a [`Projectable`] method.
    pub fn new(inner: Box<dyn Method + 'a>) -> Result<Self> {
        let base = inner.id();
        let projectable = Projectable::of(base).ok_or_else(|| {
            Error::invalid(
                "projected method",
                format!("{} has no projected row", base.label()),
            )
        })?;
        Ok(Self {
            id: MethodId::Projected(projectable),
            inner,
            options: ProjectionOptions::default(),
        })
    }
}

impl Method for ProjectedMethod<'_> {
    fn id(&self) -> MethodId {
        self.id
    }

    fn device(&self) -> String {
        // The projection runs on the CPU, one trajectory per thread.
        format!("{} + projection on cpu", self.inner.device())
    }

    fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
        let inputs = self.inner.generate(tasks)?;
        let options = &self.options;
        Ok(inputs
            .into_par_iter()
            .zip(tasks.balls.par_iter())
            .map(|(input, &ball)| {
                let Ok(trajectory) = &input.trajectory else {
                    return input;
                };
                let t = Instant::now();
                let projected = project(trajectory, ball, options);
                let secs = input.gen_seconds + t.elapsed().as_secs_f64();
                match projected {
                    // The projection's report is the check of what it returns.
                    Ok(p) => TrialInput::new(p.trajectory, input.expert, secs)
                        .with_limit_check(ball, p.report),
                    Err(e) => TrialInput::failed(e.to_string(), input.expert, secs),
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::channels::Embodiment;
    use crate::data::Trajectory;
    use crate::sim::{limits, Ball};

    /// A method that returns the same trajectory for every task, charged 1 ms.
    struct Fixed(Trajectory);

    impl Method for Fixed {
        fn id(&self) -> MethodId {
            MethodId::PairedMapping
        }
        fn device(&self) -> String {
            "test".into()
        }
        fn generate(&self, tasks: &PairedTasks) -> Result<Vec<TrialInput>> {
            Ok((0..tasks.len())
                .map(|_| TrialInput::new(self.0.clone(), None, 1e-3))
                .collect())
        }
    }

    /// Joint 4 stepping 0.5 rad in 0.2 s (min-jerk: 4.7 rad/s against 2.175), hand closed.
    fn too_fast() -> Trajectory {
        let home = [0.0f32, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
        let mut values = Vec::new();
        for frame in 0..60 {
            let u = ((frame as f32 - 10.0) / 10.0).clamp(0.0, 1.0);
            let mut q = home;
            q[3] += 0.5 * u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
            values.extend_from_slice(&q);
            values.extend_from_slice(&[1.0, 0.0, 0.4, 0.0, 0.3]);
        }
        Trajectory::new(Embodiment::Robot, 0.02, values).unwrap()
    }

    #[test]
    fn projected_trials_pass_the_limit_check_and_carry_the_projection_time() {
        let fast = too_fast();
        assert!(!limits::check(&fast, Ball::Tennis).unwrap().ok());
        let tasks = PairedTasks {
            demos: vec![fast.clone(); 2],
            experts: vec![fast.clone(); 2],
            balls: vec![Ball::Tennis, Ball::Light],
        };
        let method = ProjectedMethod::new(Box::new(Fixed(fast))).unwrap();
        assert_eq!(
            method.id().label(),
            "Supervised paired mapping (upper bound) + limit projection"
        );
        let trials = method.generate(&tasks).unwrap();
        assert_eq!(trials.len(), 2);
        for (trial, ball) in trials.iter().zip(&tasks.balls) {
            let t = trial.trajectory.as_ref().unwrap();
            assert_eq!(t.steps(), 60);
            let check = limits::check(t, *ball).unwrap();
            assert!(check.ok());
            // The report the harness will use instead of checking again is that check.
            assert_eq!(trial.limit_check, Some((*ball, check)));
            assert!(trial.gen_seconds > 1e-3);
        }
    }
}
