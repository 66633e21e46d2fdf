//! Exact t-SNE (van der Maaten & Hinton, "Visualizing Data using t-SNE", JMLR 2008):
//! a 2-D embedding for pictures of latent spaces. O(n^2) per iteration, fine for the few
//! thousand points the reports draw.

use crate::error::{Error, Result};
use crate::rng::Rng;
use rayon::prelude::*;

/// t-SNE settings (defaults as the paper's reference implementation).
#[derive(Clone, Copy, Debug)]
pub struct TsneOptions {
    /// Target perplexity of each point's neighbour distribution.
    pub perplexity: f64,
    /// Gradient-descent iterations.
    pub iterations: usize,
    /// Step size; 0 picks max(n / early_exaggeration / 4, 50) (Belkina et al., Nature
    /// Communications 2019), which keeps small sets from scattering.
    pub learning_rate: f64,
    /// P is multiplied by this for the first `exaggeration_iters` iterations.
    pub early_exaggeration: f64,
    /// Length of the early-exaggeration phase.
    pub exaggeration_iters: usize,
    /// Seed of the initial layout.
    pub seed: u64,
}

impl Default for TsneOptions {
    fn default() -> Self {
        Self {
            perplexity: 30.0,
            iterations: 1000,
            learning_rate: 0.0,
            early_exaggeration: 12.0,
            exaggeration_iters: 250,
            seed: 0,
        }
    }
}

fn sq_dists(x: &[Vec<f32>]) -> Vec<f64> {
    let n = x.len();
    let mut d = vec![0.0; n * n];
    d.par_chunks_mut(n).enumerate().for_each(|(i, row)| {
        for (j, v) in row.iter_mut().enumerate() {
            *v = x[i]
                .iter()
                .zip(&x[j])
                .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
                .sum();
        }
    });
    d
}

/// Row i of P_{j|i}: a Gaussian over the other points whose entropy is log(perplexity),
/// its precision found by bisection.
fn conditional_row(d: &[f64], i: usize, perplexity: f64) -> Vec<f64> {
    let target = perplexity.ln();
    let (mut beta, mut lo, mut hi) = (1.0f64, 0.0f64, f64::INFINITY);
    let mut p = vec![0.0; d.len()];
    for _ in 0..64 {
        let mut sum = 0.0;
        for (j, pj) in p.iter_mut().enumerate() {
            *pj = if j == i { 0.0 } else { (-beta * d[j]).exp() };
            sum += *pj;
        }
        let sum = sum.max(1e-300);
        let mean_d: f64 = p.iter().zip(d).map(|(pj, dj)| pj * dj).sum::<f64>() / sum;
        let entropy = sum.ln() + beta * mean_d;
        p.iter_mut().for_each(|v| *v /= sum);
        if (entropy - target).abs() < 1e-5 {
            break;
        }
        if entropy > target {
            lo = beta;
            beta = if hi.is_finite() {
                0.5 * (beta + hi)
            } else {
                beta * 2.0
            };
        } else {
            hi = beta;
            beta = 0.5 * (beta + lo);
        }
    }
    p
}

/// A 2-D embedding of the rows of `x` (all of equal width).
pub fn tsne(x: &[Vec<f32>], options: &TsneOptions) -> Result<Vec<[f64; 2]>> {
    let n = x.len();
    if n < 4 {
        return Err(Error::invalid(
            "tsne",
            format!("needs at least 4 points, got {n}"),
        ));
    }
    if x.iter().any(|r| r.len() != x[0].len()) {
        return Err(Error::shape("tsne", "rows of different widths"));
    }
    let perplexity = options.perplexity.min((n - 1) as f64 / 3.0);
    let d = sq_dists(x);
    let rows: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| conditional_row(&d[i * n..(i + 1) * n], i, perplexity))
        .collect();
    // Symmetrised joint probabilities.
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            p[i * n + j] = ((rows[i][j] + rows[j][i]) / (2.0 * n as f64)).max(1e-12);
        }
    }
    let mut rng = Rng::new(options.seed);
    let mut y: Vec<[f64; 2]> = (0..n)
        .map(|_| [1e-4 * rng.normal(), 1e-4 * rng.normal()])
        .collect();
    let mut velocity = vec![[0.0f64; 2]; n];
    let learning_rate = if options.learning_rate > 0.0 {
        options.learning_rate
    } else {
        (n as f64 / options.early_exaggeration / 4.0).max(50.0)
    };
    let mut gains = vec![[1.0f64; 2]; n];
    for iter in 0..options.iterations {
        let exaggeration = if iter < options.exaggeration_iters {
            options.early_exaggeration
        } else {
            1.0
        };
        let momentum = if iter < 250 { 0.5 } else { 0.8 };
        // Student-t affinities q_ij = (1 + |yi - yj|^2)^-1 / Z.
        let num: Vec<f64> = (0..n * n)
            .into_par_iter()
            .map(|k| {
                let (i, j) = (k / n, k % n);
                if i == j {
                    0.0
                } else {
                    1.0 / (1.0 + (y[i][0] - y[j][0]).powi(2) + (y[i][1] - y[j][1]).powi(2))
                }
            })
            .collect();
        let z: f64 = num.iter().sum::<f64>().max(1e-300);
        let grad: Vec<[f64; 2]> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut g = [0.0; 2];
                for j in 0..n {
                    let w = num[i * n + j];
                    let coeff = 4.0 * (exaggeration * p[i * n + j] - w / z) * w;
                    g[0] += coeff * (y[i][0] - y[j][0]);
                    g[1] += coeff * (y[i][1] - y[j][1]);
                }
                g
            })
            .collect();
        for i in 0..n {
            for a in 0..2 {
                // Gains speed up directions whose gradient keeps its sign (Jacobs 1988).
                gains[i][a] = if (grad[i][a] > 0.0) != (velocity[i][a] > 0.0) {
                    gains[i][a] + 0.2
                } else {
                    (gains[i][a] * 0.8).max(0.01)
                };
                velocity[i][a] =
                    momentum * velocity[i][a] - learning_rate * gains[i][a] * grad[i][a];
                y[i][a] += velocity[i][a];
            }
        }
        let mean = [
            y.iter().map(|p| p[0]).sum::<f64>() / n as f64,
            y.iter().map(|p| p[1]).sum::<f64>() / n as f64,
        ];
        y.iter_mut().for_each(|p| {
            p[0] -= mean[0];
            p[1] -= mean[1];
        });
    }
    if y.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return Err(Error::NonFinite("t-SNE embedding diverged".into()));
    }
    Ok(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separated_clusters_stay_separated() {
        let mut rng = Rng::new(1);
        let mut x = Vec::new();
        for c in 0..2 {
            for _ in 0..30 {
                x.push(
                    (0..5)
                        .map(|_| (10.0 * c as f64 + 0.3 * rng.normal()) as f32)
                        .collect(),
                );
            }
        }
        let y = tsne(&x, &TsneOptions::default()).unwrap();
        let centre = |r: std::ops::Range<usize>| {
            let k = r.len() as f64;
            let s = r.fold([0.0, 0.0], |a, i| [a[0] + y[i][0], a[1] + y[i][1]]);
            [s[0] / k, s[1] / k]
        };
        let (a, b) = (centre(0..30), centre(30..60));
        let dist =
            |p: [f64; 2], c: [f64; 2]| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt();
        for (i, p) in y.iter().enumerate() {
            let (own, other) = if i < 30 { (a, b) } else { (b, a) };
            assert!(
                dist(*p, own) < dist(*p, other),
                "point {i} {p:?} sits with the other cluster (centres {a:?} {b:?})"
            );
        }
    }
}
