//! Adam and AdamW with bias correction, one fused update kernel per parameter tensor.
//!
//! Parameters are [`Param`] slots (tensors are immutable): [`Adam::step`] reads each
//! parameter's current value, looks its gradient up in the [`Grads`] of a loss computed
//! from that value, runs the fused `adam_step` kernel on the parameter's device and
//! writes the new value back with [`Param::set`]. Moment estimates are kept per
//! parameter name.
//!
//! The state (step count, and m and v per parameter) is exposed as named tensors by
//! [`Adam::state_tensors`] / [`Adam::load_state_tensors`], and through the
//! [`Optimizer`] trait's checkpoint methods.

use super::optimizer::Optimizer;
use super::param::Param;
use crate::backend::AdamStepSpec;
use crate::checkpoint::Checkpoint;
use crate::error::{Error, Result};
use crate::tensor::{no_grad, Device, Grads, Tensor};
use std::collections::BTreeMap;

/// Adam hyper-parameters (defaults as Kingma & Ba 2015: lr 1e-3, betas 0.9/0.999, eps 1e-8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the first-moment average.
    pub beta1: f32,
    /// Decay of the second-moment average.
    pub beta2: f32,
    /// Added to sqrt(v_hat) in the denominator.
    pub eps: f32,
    /// Weight decay coefficient (0 disables it).
    pub weight_decay: f32,
    /// Decoupled weight decay (AdamW, Loshchilov & Hutter 2019: p -= lr wd p) instead of
    /// an L2 term wd p added to the gradient (classic Adam).
    pub decoupled: bool,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            decoupled: false,
        }
    }
}

impl AdamConfig {
    /// Adam with learning rate `lr` and the default betas and eps.
    pub fn adam(lr: f32) -> Self {
        Self {
            lr,
            ..Self::default()
        }
    }

    /// AdamW with learning rate `lr` and decoupled weight decay `weight_decay`.
    pub fn adamw(lr: f32, weight_decay: f32) -> Self {
        Self {
            lr,
            weight_decay,
            decoupled: true,
            ..Self::default()
        }
    }
}

/// The Adam/AdamW optimiser state: step count and per-parameter moment estimates.
pub struct Adam {
    config: AdamConfig,
    step: u64,
    /// (m, v) per parameter name, created at the parameter's first update.
    moments: BTreeMap<String, (Tensor, Tensor)>,
}

/// Name of the step counter in [`Adam::state_tensors`].
const STEP_NAME: &str = "adam.step";

/// Steps are stored as an f32 scalar, exact up to 2^24.
const MAX_SAVED_STEP: u64 = 1 << 24;

impl Adam {
    /// A fresh optimiser (step 0, no moments), or an error naming a bad hyper-parameter.
    pub fn new(config: AdamConfig) -> Result<Adam> {
        let bad =
            |what: &str, v: f32| Error::invalid("Adam", format!("{what} = {v} is out of range"));
        if !(config.lr.is_finite() && config.lr >= 0.0) {
            return Err(bad("lr", config.lr));
        }
        if !(0.0..1.0).contains(&config.beta1) {
            return Err(bad("beta1", config.beta1));
        }
        if !(0.0..1.0).contains(&config.beta2) {
            return Err(bad("beta2", config.beta2));
        }
        if !(config.eps.is_finite() && config.eps > 0.0) {
            return Err(bad("eps", config.eps));
        }
        if !(config.weight_decay.is_finite() && config.weight_decay >= 0.0) {
            return Err(bad("weight_decay", config.weight_decay));
        }
        Ok(Adam {
            config,
            step: 0,
            moments: BTreeMap::new(),
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate (for schedules); the state is kept.
    pub fn set_lr(&mut self, lr: f32) {
        self.config.lr = lr;
    }

    /// Number of updates done so far.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// One update at the configured learning rate: every parameter with a gradient in
    /// `grads` gets its new value; parameters without a gradient are left as they are.
    pub fn step(&mut self, params: &[Param], grads: &Grads) -> Result<()> {
        let lr = self.config.lr;
        self.step_with_lr(params, grads, lr)
    }

    fn step_with_lr(&mut self, params: &[Param], grads: &Grads, lr: f32) -> Result<()> {
        self.step += 1;
        let t = self.step as f64;
        let c = &self.config;
        let spec = AdamStepSpec {
            lr,
            beta1: c.beta1,
            beta2: c.beta2,
            eps: c.eps,
            weight_decay: c.weight_decay,
            decoupled: c.decoupled,
            bias_correction1: (1.0 - (c.beta1 as f64).powf(t)) as f32,
            bias_correction2: (1.0 - (c.beta2 as f64).powf(t)) as f32,
        };
        no_grad(|| -> Result<()> {
            for param in params {
                let value = param.get();
                let Some(grad) = grads.get(&value) else {
                    continue;
                };
                let (m, v) = match self.moments.remove(param.name()) {
                    Some((m, v)) if m.shape() == value.shape() => {
                        (m.to_device(value.device())?, v.to_device(value.device())?)
                    }
                    Some((m, _)) => {
                        return Err(Error::shape(
                            "Adam::step",
                            format!(
                                "{}: value {:?} but moments {:?}",
                                param.name(),
                                value.shape(),
                                m.shape()
                            ),
                        ))
                    }
                    None => (value.zeros_like()?, value.zeros_like()?),
                };
                let (p, m, v) = Tensor::adam_step(&value, grad, m, v, &spec)?;
                param.set(p)?;
                self.moments.insert(param.name().to_string(), (m, v));
            }
            Ok(())
        })
    }

    /// The state as named tensors: `adam.step` (f32 scalar, exact to 2^24) and
    /// `adam.m.{param}`, `adam.v.{param}` for every parameter updated at least once.
    pub fn state_tensors(&self) -> Result<Vec<(String, Tensor)>> {
        if self.step > MAX_SAVED_STEP {
            return Err(Error::invalid(
                "Adam::state_tensors",
                format!(
                    "step {} exceeds 2^24, the exact range of the saved f32",
                    self.step
                ),
            ));
        }
        let mut out = vec![(
            STEP_NAME.to_string(),
            Tensor::scalar(self.step as f32, &Device::cpu())?,
        )];
        for (name, (m, v)) in &self.moments {
            out.push((format!("adam.m.{name}"), m.clone()));
            out.push((format!("adam.v.{name}"), v.clone()));
        }
        Ok(out)
    }

    /// Restores a state given by [`Adam::state_tensors`] (tensors may be on any device;
    /// each moves to its parameter's device at the next step).
    pub fn load_state_tensors(&mut self, named: &[(String, Tensor)]) -> Result<()> {
        const OP: &str = "Adam::load_state";
        let mut step = None;
        let mut halves: BTreeMap<String, (Option<Tensor>, Option<Tensor>)> = BTreeMap::new();
        for (name, t) in named {
            if name == STEP_NAME {
                let s = t.item()?;
                if !(s >= 0.0 && s.fract() == 0.0) {
                    return Err(Error::invalid(
                        OP,
                        format!("{name} = {s} is not a step count"),
                    ));
                }
                step = Some(s as u64);
            } else if let Some(p) = name.strip_prefix("adam.m.") {
                halves.entry(p.to_string()).or_default().0 = Some(t.detach());
            } else if let Some(p) = name.strip_prefix("adam.v.") {
                halves.entry(p.to_string()).or_default().1 = Some(t.detach());
            } else {
                return Err(Error::invalid(OP, format!("unknown state tensor {name:?}")));
            }
        }
        let step = step.ok_or_else(|| Error::invalid(OP, format!("no {STEP_NAME} tensor")))?;
        let mut moments = BTreeMap::new();
        for (name, entry) in halves {
            match entry {
                (Some(m), Some(v)) if m.shape() == v.shape() => {
                    moments.insert(name, (m, v));
                }
                _ => {
                    return Err(Error::invalid(
                        OP,
                        format!("{name} needs both adam.m.{name} and adam.v.{name} of one shape"),
                    ))
                }
            }
        }
        self.step = step;
        self.moments = moments;
        Ok(())
    }
}

impl Optimizer for Adam {
    fn step(&mut self, params: &[Param], grads: &Grads, lr: f32) -> Result<()> {
        self.step_with_lr(params, grads, lr)
    }

    fn save_state(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        for (name, t) in self.state_tensors()? {
            ck.put(format!("{prefix}{name}"), &t)?;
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
        let mut named = vec![(
            STEP_NAME.to_string(),
            ck.tensor(&format!("{prefix}{STEP_NAME}"), device)?,
        )];
        for p in params {
            for part in ["m", "v"] {
                let key = format!("{prefix}adam.{part}.{}", p.name());
                if ck.values(&key).is_ok() {
                    named.push((
                        format!("adam.{part}.{}", p.name()),
                        ck.tensor(&key, device)?,
                    ));
                }
            }
        }
        self.load_state_tensors(&named)
    }
}
