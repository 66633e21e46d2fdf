//! Trainable parameters: a named, replaceable tensor.
//!
//! Tensors are immutable values, so a parameter is a slot holding the current value (a
//! var). A forward pass reads it with [`Param::get`]; the optimiser writes the updated
//! value with [`Param::set`]. Gradients are looked up by the value read, so read once per
//! step (cloning a [`Tensor`] is cheap and keeps its identity).

use crate::error::{Error, Result};
use crate::tensor::Tensor;
use std::sync::{Arc, RwLock};

/// A named trainable tensor shared between a layer and its optimiser.
#[derive(Clone, Debug)]
pub struct Param {
    name: Arc<str>,
    value: Arc<RwLock<Tensor>>,
}

impl Param {
    /// A parameter called `name` starting at `value` (made a var if it is not one).
    pub fn new(name: impl Into<String>, value: Tensor) -> Param {
        let value = if value.is_var() {
            value
        } else {
            value.detach().into_var()
        };
        Param {
            name: Arc::from(name.into()),
            value: Arc::new(RwLock::new(value)),
        }
    }

    /// The parameter's name, e.g. `encoder_h.layer0.weight`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The current value (a var: gradients flow to it).
    pub fn get(&self) -> Tensor {
        // A poisoned lock only means another thread panicked mid-`set`; the stored tensor
        // is still a whole value, so keep using it.
        match self.value.read() {
            Ok(v) => v.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// Replaces the value; the shape must stay the same.
    pub fn set(&self, value: Tensor) -> Result<()> {
        let mut slot = match self.value.write() {
            Ok(v) => v,
            Err(p) => p.into_inner(),
        };
        if slot.shape() != value.shape() {
            return Err(Error::shape(
                "Param::set",
                format!(
                    "{}: new value {:?} differs from {:?}",
                    self.name,
                    value.shape(),
                    slot.shape()
                ),
            ));
        }
        *slot = if value.is_var() {
            value
        } else {
            value.detach().into_var()
        };
        Ok(())
    }

    /// The parameter's shape.
    pub fn shape(&self) -> Vec<usize> {
        self.get().shape().to_vec()
    }
}
