//! Counter-based random tensors and the reparameterisation trick.

use super::backprop::Op;
use super::{shape, Device, Tensor};
use crate::backend::SampleSpec;
use crate::backend::Storage;
use crate::error::{Error, Result};

/// Largest number of values one stream can give: block indices are 32-bit on the GPU.
const MAX_STREAM_LEN: usize = 1 << 34;

fn check_stream_len(op: &'static str, shape: &[usize]) -> Result<()> {
    if shape::numel(shape) > MAX_STREAM_LEN {
        return Err(Error::shape(
            op,
            format!("{shape:?} has more than 2^34 elements, the length of one random stream"),
        ));
    }
    Ok(())
}

impl Tensor {
    /// Standard normals of the Philox stream `(seed, offset)`: element `i` (row-major) is
    /// a function of `(seed, offset, i)` only, bit-identical on every device.
    pub fn randn(shape: &[usize], seed: u64, offset: u64, device: &Device) -> Result<Tensor> {
        check_stream_len("randn", shape)?;
        let storage = Storage::randn(shape::numel(shape), SampleSpec { seed, offset }, device)?;
        Ok(Tensor::from_storage(
            storage,
            shape.to_vec(),
            device.clone(),
            None,
        ))
    }

    /// `z = mu + exp(0.5 logvar) * eps` with `eps = Tensor::randn(shape, seed, offset)`,
    /// in one kernel; backward regenerates eps from the counter instead of storing it.
    pub fn reparameterize(mu: &Tensor, logvar: &Tensor, seed: u64, offset: u64) -> Result<Tensor> {
        const OP: &str = "reparameterize";
        mu.same_device(OP, logvar)?;
        if mu.shape() != logvar.shape() {
            return Err(Error::shape(
                OP,
                format!("mu {:?} and logvar {:?} differ", mu.shape(), logvar.shape()),
            ));
        }
        check_stream_len(OP, mu.shape())?;
        let sample = SampleSpec { seed, offset };
        let storage = Storage::reparameterize(mu.storage(), logvar.storage(), sample)?;
        Ok(Tensor::derived(
            storage,
            mu.shape().to_vec(),
            mu.device(),
            &[mu, logvar],
            || Op::Reparameterize {
                mu: mu.clone(),
                logvar: logvar.clone(),
                sample,
            },
        ))
    }
}
