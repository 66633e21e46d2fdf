//! Adam and AdamW with bias correction, one fused update kernel per parameter tensor.
//!
//! Tensors are immutable, so an update produces new parameter tensors: the model hands
//! its parameters as a `&mut [Tensor]` together with the [`Grads`] of a loss computed
//! from them, and [`Adam::step`] replaces every slot with a fresh var holding the updated
//! values (on the parameter's device). The model then reads its parameters back from that
//! slice (or keeps them there as its storage). Slot `i` always means the same parameter:
//! the moment estimates are kept per slot.
//!
//! The state (step count, and m and v per slot) is exposed as named tensors by
//! [`Adam::state_tensors`] so a checkpoint can store it beside the weights, and restored
//! with [`Adam::load_state`].

use crate::backend::fused::AdamStepSpec;
use crate::error::{Error, Result};
use crate::tensor::{no_grad, Grads, Tensor};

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
    /// (m, v) per parameter slot, created at the slot's first update.
    moments: Vec<Option<(Tensor, Tensor)>>,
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
            moments: Vec::new(),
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

    /// One update: every parameter with a gradient in `grads` is replaced by a new var
    /// with the updated values; parameters without a gradient are left as they are.
    pub fn step(&mut self, params: &mut [Tensor], grads: &Grads) -> Result<()> {
        if self.moments.len() < params.len() {
            self.moments.resize(params.len(), None);
        }
        self.step += 1;
        let t = self.step as f64;
        let c = &self.config;
        let spec = AdamStepSpec {
            lr: c.lr,
            beta1: c.beta1,
            beta2: c.beta2,
            eps: c.eps,
            weight_decay: c.weight_decay,
            decoupled: c.decoupled,
            bias_correction1: (1.0 - (c.beta1 as f64).powf(t)) as f32,
            bias_correction2: (1.0 - (c.beta2 as f64).powf(t)) as f32,
        };
        no_grad(|| -> Result<()> {
            for (slot, (param, moments)) in params.iter_mut().zip(&mut self.moments).enumerate() {
                let Some(grad) = grads.get(param) else {
                    continue;
                };
                let (m, v) = match moments.take() {
                    Some((m, v)) if m.shape() == param.shape() => {
                        (m.to_device(param.device())?, v.to_device(param.device())?)
                    }
                    Some((m, _)) => {
                        return Err(Error::shape(
                            "Adam::step",
                            format!(
                                "parameter {slot} has shape {:?} but its moments {:?}",
                                param.shape(),
                                m.shape()
                            ),
                        ))
                    }
                    None => (param.zeros_like()?, param.zeros_like()?),
                };
                let (p, m, v) = Tensor::adam_step(param, grad, &m, &v, &spec)?;
                *param = p.into_var();
                *moments = Some((m, v));
            }
            Ok(())
        })
    }

    /// The state as named tensors: `adam.step` (f32 scalar) and `adam.m.{slot}`,
    /// `adam.v.{slot}` for every slot updated at least once.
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
        let first = self.moments.iter().flatten().next();
        let device = first
            .map(|(m, _)| m.device().clone())
            .unwrap_or_else(crate::Device::cpu);
        let mut out = vec![(
            STEP_NAME.to_string(),
            Tensor::scalar(self.step as f32, &device)?,
        )];
        for (slot, mv) in self.moments.iter().enumerate() {
            if let Some((m, v)) = mv {
                out.push((format!("adam.m.{slot}"), m.clone()));
                out.push((format!("adam.v.{slot}"), v.clone()));
            }
        }
        Ok(out)
    }

    /// Restores a state saved by [`Adam::state_tensors`] (tensors may come from any
    /// device; they are used where the parameters live at the next step).
    pub fn load_state(&mut self, named: &[(String, Tensor)]) -> Result<()> {
        const OP: &str = "Adam::load_state";
        let mut step = None;
        let mut moments: Vec<(Option<Tensor>, Option<Tensor>)> = Vec::new();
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
                continue;
            }
            let parse = |prefix: &str| -> Option<usize> { name.strip_prefix(prefix)?.parse().ok() };
            let (slot, is_m) = match (parse("adam.m."), parse("adam.v.")) {
                (Some(s), _) => (s, true),
                (_, Some(s)) => (s, false),
                _ => return Err(Error::invalid(OP, format!("unknown state tensor {name:?}"))),
            };
            if moments.len() <= slot {
                moments.resize(slot + 1, (None, None));
            }
            let entry = &mut moments[slot];
            if is_m {
                entry.0 = Some(t.detach());
            } else {
                entry.1 = Some(t.detach());
            }
        }
        let step = step.ok_or_else(|| Error::invalid(OP, format!("no {STEP_NAME} tensor")))?;
        let mut restored = Vec::with_capacity(moments.len());
        for (slot, entry) in moments.into_iter().enumerate() {
            restored.push(match entry {
                (Some(m), Some(v)) if m.shape() == v.shape() => Some((m, v)),
                (None, None) => None,
                _ => {
                    return Err(Error::invalid(
                        OP,
                        format!(
                            "slot {slot} needs both adam.m.{slot} and adam.v.{slot} of one shape"
                        ),
                    ))
                }
            });
        }
        self.step = step;
        self.moments = restored;
        Ok(())
    }
}
