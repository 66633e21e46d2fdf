//! Maximum mean discrepancy between two point sets with a Gaussian kernel.

use crate::error::{Error, Result};

/// The MMD estimate and the kernel bandwidth it used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mmd {
    /// Biased (V-statistic) estimate of MMD^2 = E k(x,x') + E k(y,y') - 2 E k(x,y).
    pub mmd2: f64,
    /// Kernel bandwidth sigma in k(a, b) = exp(-|a-b|^2 / (2 sigma^2)).
    pub bandwidth: f64,
}

fn sq_dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum()
}

/// The median heuristic: sigma = sqrt(median / 2) of the pairwise squared distances of the
/// pooled sample (Gretton et al. 2012), so that median pairs have kernel value e^-1.
pub fn median_bandwidth(x: &[Vec<f32>], y: &[Vec<f32>]) -> Result<f64> {
    let pooled: Vec<&Vec<f32>> = x.iter().chain(y).collect();
    let mut d = Vec::with_capacity(pooled.len() * (pooled.len() - 1) / 2);
    for i in 0..pooled.len() {
        for j in i + 1..pooled.len() {
            d.push(sq_dist(pooled[i], pooled[j]));
        }
    }
    let median = super::metrics::median(&d)
        .ok_or_else(|| Error::invalid("median_bandwidth", "needs at least 2 points"))?;
    if median <= 0.0 {
        return Err(Error::invalid("median_bandwidth", "all points coincide"));
    }
    Ok((median / 2.0).sqrt())
}

/// MMD^2 between samples `x` and `y` (rows of equal width), Gaussian kernel with the
/// median-heuristic bandwidth of the pooled sample unless `bandwidth` is given.
pub fn mmd(x: &[Vec<f32>], y: &[Vec<f32>], bandwidth: Option<f64>) -> Result<Mmd> {
    if x.is_empty() || y.is_empty() {
        return Err(Error::invalid("mmd", "both samples need points"));
    }
    let width = x[0].len();
    if x.iter().chain(y).any(|r| r.len() != width) {
        return Err(Error::shape("mmd", "rows of different widths"));
    }
    let sigma = match bandwidth {
        Some(b) => b,
        None => median_bandwidth(x, y)?,
    };
    let k = |a: &[f32], b: &[f32]| (-sq_dist(a, b) / (2.0 * sigma * sigma)).exp();
    let mean_k = |p: &[Vec<f32>], q: &[Vec<f32>]| -> f64 {
        let s: f64 = p
            .iter()
            .map(|a| q.iter().map(|b| k(a, b)).sum::<f64>())
            .sum();
        s / (p.len() * q.len()) as f64
    };
    Ok(Mmd {
        mmd2: mean_k(x, x) + mean_k(y, y) - 2.0 * mean_k(x, y),
        bandwidth: sigma,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mmd_is_zero_for_equal_samples_and_matches_a_two_point_closed_form() {
        let x = vec![vec![0.0f32, 0.0], vec![1.0, 0.0]];
        assert!(mmd(&x, &x, Some(1.0)).unwrap().mmd2.abs() < 1e-12);
        // x = {0}, y = {d}: MMD^2 = 1 + 1 - 2 exp(-d^2 / 2 s^2).
        let (a, b) = (vec![vec![0.0f32]], vec![vec![2.0f32]]);
        let m = mmd(&a, &b, Some(1.0)).unwrap();
        assert!((m.mmd2 - (2.0 - 2.0 * (-2.0f64).exp())).abs() < 1e-12);
        // Median heuristic on {0, 2}: one pair, squared distance 4, sigma = sqrt(2).
        assert!((mmd(&a, &b, None).unwrap().bandwidth - 2f64.sqrt()).abs() < 1e-12);
        assert!(mmd(&a, &[], None).is_err());
    }
}
