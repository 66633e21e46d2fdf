//! Counter-based random tensors and the reparameterisation trick.

use super::backprop::Op;
use super::{shape, Device, Tensor};
use crate::backend::SampleSpec;
use crate::backend::Storage;
use crate::error::{Error, Result};

/// Largest number of values one stream can give: block indices are 32-bit on the GPU.
const MAX_STREAM_LEN: usize = 1 << 34;

fn check_stream_len(op: &'static str, shape: &[usize]) -> Result<()> {
    check_stream_slice(op, shape, 0)
}

/// Checks that elements `start..start + numel(shape)` lie inside one stream.
fn check_stream_slice(op: &'static str, shape: &[usize], start: u64) -> Result<()> {
    let end = start.checked_add(shape::numel(shape) as u64);
    if end.is_none_or(|end| end > MAX_STREAM_LEN as u64) {
        return Err(Error::shape(
            op,
            format!(
                "{shape:?} from element {start} reaches past 2^34 elements, the length of one random stream"
            ),
        ));
    }
    Ok(())
}

impl Tensor {
    /// Standard normals of the Philox stream `(seed, offset)`: element `i` (row-major) is
    /// a function of `(seed, offset, i)` only, bit-identical on every device.
    pub fn randn(shape: &[usize], seed: u64, offset: u64, device: &Device) -> Result<Tensor> {
        Tensor::randn_from(shape, seed, offset, 0, device)
    }

    /// Elements `start..` of the Philox stream `(seed, offset)` as a tensor of `shape`
    /// (element `i` is stream element `start + i`): equal to the same span of a longer
    /// [`Tensor::randn`], at the cost of this span only.
    pub fn randn_from(
        shape: &[usize],
        seed: u64,
        offset: u64,
        start: u64,
        device: &Device,
    ) -> Result<Tensor> {
        check_stream_slice("randn", shape, start)?;
        let sample = SampleSpec {
            seed,
            offset,
            start,
        };
        let storage = Storage::randn(shape::numel(shape), sample, device)?;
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
        let sample = SampleSpec {
            seed,
            offset,
            start: 0,
        };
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
