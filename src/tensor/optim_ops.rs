//! The fused optimiser update as a tensor op (used by [`crate::nn::Adam`]).

use super::Tensor;
use crate::backend::AdamStepSpec;
use crate::backend::Storage;
use crate::error::{Error, Result};

impl Tensor {
    /// One fused Adam/AdamW update of `param` with `grad` and moments `m`, `v` (all the
    /// same shape and device): returns the new (param, m, v), none of them recorded.
    /// The moments are consumed: when nothing else holds them, their buffers are updated
    /// in place (pass clones to keep the old values).
    pub fn adam_step(
        param: &Tensor,
        grad: &Tensor,
        m: Tensor,
        v: Tensor,
        spec: &AdamStepSpec,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        const OP: &str = "adam_step";
        for t in [grad, &m, &v] {
            param.same_device(OP, t)?;
            if t.shape() != param.shape() {
                return Err(Error::shape(
                    OP,
                    format!(
                        "param {:?}, grad {:?}, m {:?}, v {:?} must all have one shape",
                        param.shape(),
                        grad.shape(),
                        m.shape(),
                        v.shape()
                    ),
                ));
            }
        }
        let (p, m2, v2) = Storage::adam_step(
            param.storage(),
            grad.storage(),
            m.into_storage()?,
            v.into_storage()?,
            spec,
        )?;
        let plain =
            |s| Tensor::from_storage(s, param.shape().to_vec(), param.device().clone(), None);
        Ok((plain(p), plain(m2), plain(v2)))
    }
}
