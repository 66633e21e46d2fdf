//! Gradient clipping by global norm.

use crate::error::Result;
use crate::nn::Param;
use crate::tensor::{no_grad, Grads, Tensor};

/// The L2 norm of all gradients of `params` together (one read-back).
pub fn global_grad_norm(params: &[Param], grads: &Grads) -> Result<f32> {
    no_grad(|| {
        let mut total: Option<Tensor> = None;
        for p in params {
            if let Some(g) = grads.get(&p.get()) {
                let sq = g.square()?.sum_all()?;
                total = Some(match total {
                    Some(t) => t.add(&sq)?,
                    None => sq,
                });
            }
        }
        match total {
            Some(t) => Ok(t.item()?.sqrt()),
            None => Ok(0.0),
        }
    })
}

/// Scales the gradients so their global norm is at most `max_norm`; returns the norm
/// before clipping.
pub fn clip_grad_norm(params: &[Param], grads: &mut Grads, max_norm: f32) -> Result<f32> {
    let norm = global_grad_norm(params, grads)?;
    if norm.is_finite() && norm > max_norm {
        let scale = max_norm / norm;
        no_grad(|| -> Result<()> {
            for p in params {
                let v = p.get();
                if let Some(g) = grads.get(&v) {
                    let scaled = g.mul_scalar(scale)?;
                    grads.insert(&v, scaled);
                }
            }
            Ok(())
        })?;
    }
    Ok(norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::Device;

    #[test]
    fn clipping_scales_to_the_max_norm() {
        let dev = Device::cpu();
        let a = Param::new("a", Tensor::from_vec(vec![1.0, 2.0], &[2], &dev).unwrap());
        let b = Param::new("b", Tensor::from_vec(vec![3.0], &[1], &dev).unwrap());
        // loss = 3 a0 + 4 b0  => grads (3, 0) and (4): global norm 5.
        let loss = a
            .get()
            .narrow(0, 0, 1)
            .unwrap()
            .mul_scalar(3.0)
            .unwrap()
            .add(&b.get().mul_scalar(4.0).unwrap())
            .unwrap()
            .sum_all()
            .unwrap();
        let mut grads = loss.backward().unwrap();
        let params = [a.clone(), b.clone()];
        assert!((global_grad_norm(&params, &grads).unwrap() - 5.0).abs() < 1e-6);
        let before = clip_grad_norm(&params, &mut grads, 1.0).unwrap();
        assert!((before - 5.0).abs() < 1e-6);
        assert!((global_grad_norm(&params, &grads).unwrap() - 1.0).abs() < 1e-6);
        assert_eq!(grads.get(&b.get()).unwrap().to_vec().unwrap(), vec![0.8]);
    }
}
