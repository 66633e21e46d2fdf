//! A 1-D convolution over time with "same" zero padding: `[batch, frames, in]` ->
//! `[batch, frames, out]`.
//!
//! Written as im2col on existing tensor ops (pad by concatenating zeros, stack the
//! `kernel` shifted windows along the channel axis, one matmul), so it differentiates and
//! runs on every backend without a kernel of its own. Kernels are small (3-7 taps), so the
//! `kernel`-times larger column matrix is cheap next to the matmul.

use super::linear::Linear;
use super::param::Param;
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// `y[b, t, o] = bias[o] + sum over taps i and channels c of
/// x[b, t + i - kernel / 2, c] * weight[i * in + c, o]` (zeros outside the sequence).
///
/// The weight is stored `[kernel * in, out]`; PyTorch's `nn.Conv1d` weight `[out, in,
/// kernel]` (on channel-first inputs) is `weight.reshape(kernel, in, out).permute(2, 1, 0)`.
#[derive(Clone, Debug)]
pub struct Conv1d {
    /// The taps as one fully connected layer over the stacked windows.
    pub taps: Linear,
    kernel: usize,
    inputs: usize,
}

impl Conv1d {
    /// A convolution named `name` with an odd `kernel` (PyTorch-default initialisation,
    /// fan-in `kernel * inputs`).
    pub fn new(
        name: &str,
        inputs: usize,
        outputs: usize,
        kernel: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Conv1d> {
        if kernel.is_multiple_of(2) || inputs == 0 || outputs == 0 {
            return Err(Error::invalid(
                format!("Conv1d {name}"),
                format!("needs an odd kernel and non-zero widths, got kernel {kernel}, {inputs} -> {outputs}"),
            ));
        }
        Ok(Conv1d {
            taps: Linear::new(name, kernel * inputs, outputs, rng, device)?,
            kernel,
            inputs,
        })
    }

    /// Number of taps.
    pub fn kernel(&self) -> usize {
        self.kernel
    }

    /// Output channels.
    pub fn outputs(&self) -> usize {
        self.taps.outputs()
    }

    /// Applies the convolution to `[batch, frames, in]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if x.rank() != 3 || x.shape()[2] != self.inputs {
            return Err(Error::shape(
                "Conv1d::forward",
                format!(
                    "{}: expected [batch, frames, {}], got {:?}",
                    self.taps.weight.name(),
                    self.inputs,
                    x.shape()
                ),
            ));
        }
        let (batch, frames) = (x.shape()[0], x.shape()[1]);
        let half = self.kernel / 2;
        let columns = if half == 0 {
            x.clone()
        } else {
            let zeros = Tensor::zeros(&[batch, half, self.inputs], x.device())?;
            let padded = Tensor::cat(&[&zeros, x, &zeros], 1)?;
            let windows = (0..self.kernel)
                .map(|i| padded.narrow(1, i, frames))
                .collect::<Result<Vec<_>>>()?;
            Tensor::cat(&windows.iter().collect::<Vec<_>>(), 2)?
        };
        self.taps.forward(&columns)
    }

    /// The convolution's parameters.
    pub fn params(&self) -> Vec<Param> {
        self.taps.params()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct evaluation of the documented formula.
    fn naive(conv: &Conv1d, x: &[f32], batch: usize, frames: usize) -> Vec<f32> {
        let w = conv.taps.weight.get().to_vec().unwrap();
        let b = conv.taps.bias.get().to_vec().unwrap();
        let (cin, cout, k) = (conv.inputs, conv.outputs(), conv.kernel);
        let mut y = vec![0f32; batch * frames * cout];
        for bi in 0..batch {
            for t in 0..frames {
                for o in 0..cout {
                    let mut acc = b[o] as f64;
                    for i in 0..k {
                        let src = t as isize + i as isize - (k / 2) as isize;
                        if src < 0 || src >= frames as isize {
                            continue;
                        }
                        for c in 0..cin {
                            acc += x[(bi * frames + src as usize) * cin + c] as f64
                                * w[(i * cin + c) * cout + o] as f64;
                        }
                    }
                    y[(bi * frames + t) * cout + o] = acc as f32;
                }
            }
        }
        y
    }

    #[test]
    fn matches_the_formula_on_ragged_shapes() {
        let device = Device::cpu();
        let mut rng = Rng::new(3);
        for (batch, frames, cin, cout, k) in [(2, 7, 3, 5, 3), (1, 5, 2, 1, 5), (3, 1, 4, 2, 3)] {
            let conv = Conv1d::new("c", cin, cout, k, &mut rng, &device).unwrap();
            let x: Vec<f32> = (0..batch * frames * cin)
                .map(|_| rng.range(-1.0, 1.0) as f32)
                .collect();
            let xt = Tensor::from_vec(x.clone(), &[batch, frames, cin], &device).unwrap();
            let y = conv.forward(&xt).unwrap();
            assert_eq!(y.shape(), &[batch, frames, cout]);
            for (a, b) in y
                .to_vec()
                .unwrap()
                .iter()
                .zip(naive(&conv, &x, batch, frames))
            {
                assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn rejects_even_kernels_and_wrong_channels() {
        let device = Device::cpu();
        let mut rng = Rng::new(0);
        assert!(Conv1d::new("c", 2, 2, 4, &mut rng, &device).is_err());
        let conv = Conv1d::new("c", 2, 2, 3, &mut rng, &device).unwrap();
        let x = Tensor::zeros(&[1, 4, 3], &device).unwrap();
        let err = conv.forward(&x).unwrap_err().to_string();
        assert!(err.contains("[batch, frames, 2]"), "{err}");
    }
}
