//! Plain stochastic gradient descent (with optional momentum).

use super::optimizer::Optimizer;
use super::param::Param;
use crate::checkpoint::Checkpoint;
use crate::error::{Error, Result};
use crate::tensor::Device;
use crate::tensor::{no_grad, Grads, Tensor};
use std::collections::HashMap;

/// `p <- p - lr * (g + momentum * velocity)`, velocity kept per parameter name.
#[derive(Debug)]
pub struct Sgd {
    /// Learning rate.
    pub lr: f32,
    /// Momentum coefficient (0 disables it).
    pub momentum: f32,
    velocity: HashMap<String, Tensor>,
}

impl Sgd {
    /// SGD with learning rate `lr` and `momentum`.
    pub fn new(lr: f32, momentum: f32) -> Sgd {
        Sgd {
            lr,
            momentum,
            velocity: HashMap::new(),
        }
    }

    /// Updates every parameter that has a gradient in `grads`, at the configured rate.
    pub fn step(&mut self, params: &[Param], grads: &Grads) -> Result<()> {
        let lr = self.lr;
        self.step_with_lr(params, grads, lr)
    }

    fn step_with_lr(&mut self, params: &[Param], grads: &Grads, lr: f32) -> Result<()> {
        no_grad(|| {
            for p in params {
                let value = p.get();
                let Some(g) = grads.get(&value) else { continue };
                if g.shape() != value.shape() {
                    return Err(Error::shape(
                        "Sgd::step",
                        format!(
                            "{}: gradient {:?} vs {:?}",
                            p.name(),
                            g.shape(),
                            value.shape()
                        ),
                    ));
                }
                let update = if self.momentum > 0.0 {
                    let v = match self.velocity.get(p.name()) {
                        Some(v) => v.mul_scalar(self.momentum)?.add(g)?,
                        None => g.clone(),
                    };
                    self.velocity.insert(p.name().to_string(), v.clone());
                    v
                } else {
                    g.clone()
                };
                p.set(value.sub(&update.mul_scalar(lr)?)?)?;
            }
            Ok(())
        })
    }
}

impl Optimizer for Sgd {
    fn step(&mut self, params: &[Param], grads: &Grads, lr: f32) -> Result<()> {
        self.step_with_lr(params, grads, lr)
    }

    fn save_state(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        for (name, v) in &self.velocity {
            ck.put(format!("{prefix}velocity.{name}"), v)?;
        }
        Ok(())
    }

    fn load_state(
        &mut self,
        ck: &Checkpoint,
        prefix: &str,
        params: &[Param],
        device: &Device,
    ) -> Result<()> {
        self.velocity.clear();
        for p in params {
            let key = format!("{prefix}velocity.{}", p.name());
            if ck.values(&key).is_ok() {
                self.velocity
                    .insert(p.name().to_string(), ck.tensor(&key, device)?);
            }
        }
        Ok(())
    }
}
