//! Multi-head causal self-attention with a fused query/key/value projection, run through
//! the fused packed-attention kernel, and its incremental form over a key/value cache.

pub use super::kv_cache::KvCache;
use super::linear::Linear;
use super::param::Param;
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::tensor::{Device, Tensor};

/// `heads`-head causal self-attention over `[batch, time, width]`: one `[width, 3 width]`
/// projection gives queries, keys and values, an output projection mixes the heads.
#[derive(Clone, Debug)]
pub struct CausalSelfAttention {
    /// Fused query/key/value projection `[width, 3 width]` (columns: q, then k, then v;
    /// head `h` owns columns `h * head_dim..(h + 1) * head_dim` of each third).
    pub qkv: Linear,
    /// Output projection `[width, width]`.
    pub proj: Linear,
    /// Number of heads.
    pub heads: usize,
}

impl CausalSelfAttention {
    /// A layer named `name` of `width` features split over `heads` heads.
    pub fn new(
        name: &str,
        width: usize,
        heads: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<CausalSelfAttention> {
        if heads == 0 || !width.is_multiple_of(heads) {
            return Err(Error::invalid(
                format!("CausalSelfAttention {name}"),
                format!("width {width} is not a positive multiple of {heads} heads"),
            ));
        }
        Ok(CausalSelfAttention {
            qkv: Linear::new(&format!("{name}.qkv"), width, 3 * width, rng, device)?,
            proj: Linear::new(&format!("{name}.proj"), width, width, rng, device)?,
            heads,
        })
    }

    /// Feature width.
    pub fn width(&self) -> usize {
        self.proj.outputs()
    }

    /// Width of one head.
    pub fn head_dim(&self) -> usize {
        self.width() / self.heads
    }

    /// The softmax temperature 1/sqrt(head_dim) of scaled dot-product attention.
    fn scale(&self) -> f32 {
        1.0 / (self.head_dim() as f32).sqrt()
    }

    /// Queries, keys and values `[batch, heads, time, head_dim]` of `x` `[batch, time, width]`.
    fn project(&self, x: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        let (b, t) = self.check_input(x)?;
        let (h, d, width) = (self.heads, self.head_dim(), self.width());
        let rows = x.reshape(&[b * t, width])?;
        let (w, bias) = (self.qkv.weight.get(), self.qkv.bias.get());
        // One product per third of the fused weight rather than one product and three
        // narrows of its output: narrowing the [b, 3h, t, d] output would copy it and, in
        // backward, pad each third back to the full size and sum the three. Without
        // gradients the thirds are read in place (no copy of the weight per decode step).
        let part = |i: usize| -> Result<Tensor> {
            rows.matmul_bias_columns(&w, &bias, i * width, width)?
                .reshape(&[b, t, h, d])?
                .transpose(1, 2)
        };
        Ok((part(0)?, part(1)?, part(2)?))
    }

    /// Merges heads `[batch, heads, time, head_dim]` back to `[batch, time, width]` and
    /// applies the output projection.
    fn merge(&self, y: &Tensor) -> Result<Tensor> {
        let (b, t) = (y.shape()[0], y.shape()[2]);
        self.proj
            .forward(&y.transpose(1, 2)?.reshape(&[b, t, self.width()])?)
    }

    fn check_input(&self, x: &Tensor) -> Result<(usize, usize)> {
        if x.rank() != 3 || x.shape()[2] != self.width() {
            return Err(Error::shape(
                "CausalSelfAttention",
                format!(
                    "{}: input {:?} is not [batch, time, {}]",
                    self.qkv.weight.name(),
                    x.shape(),
                    self.width()
                ),
            ));
        }
        Ok((x.shape()[0], x.shape()[1]))
    }

    /// Attention of every position over itself and the positions before it.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, t) = self.check_input(x)?;
        // One product with the fused weight, attended in place (no per-head copies of
        // queries, keys, values or output on the CPU, see Tensor::causal_attention_packed).
        let qkv = self
            .qkv
            .forward(&x.reshape(&[b * t, self.width()])?)?
            .reshape(&[b, t, 3 * self.width()])?;
        self.proj
            .forward(&qkv.causal_attention_packed(self.heads, self.scale())?)
    }

    /// The outputs of new positions `x` `[batch, t_new, width]` that follow the
    /// `cache.len()` positions already in `cache` (which gains their keys and values);
    /// equal to the last `t_new` rows of [`forward`](Self::forward) on the whole sequence.
    pub fn forward_cached(&self, x: &Tensor, cache: &mut KvCache) -> Result<Tensor> {
        let (q, k, v) = self.project(x)?;
        let offset = cache.len();
        if let Some(batch) = cache.batch() {
            if batch != q.shape()[0] {
                return Err(Error::shape(
                    "CausalSelfAttention::forward_cached",
                    format!(
                        "batch of {} new rows against a cache of batch {batch}",
                        q.shape()[0]
                    ),
                ));
            }
        }
        let (k_buf, v_buf) = cache.append(&k, &v)?;
        let y = q.attention_with_cache_rows(&k_buf, &v_buf, cache.len(), self.scale(), offset)?;
        self.merge(&y)
    }

    /// The layer's parameters.
    pub fn params(&self) -> Vec<Param> {
        let mut p = self.qkv.params();
        p.extend(self.proj.params());
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Head `h` of `x @ w` columns `base + h d .. base + (h + 1) d`, as `[t, d]` rows.
    fn head_cols(m: &[f32], t: usize, cols: usize, start: usize, d: usize) -> Vec<Vec<f32>> {
        (0..t)
            .map(|i| m[i * cols + start..i * cols + start + d].to_vec())
            .collect()
    }

    #[test]
    fn matches_a_per_head_loop_and_the_cached_form_matches_the_full_one() {
        let dev = Device::cpu();
        let (b, t, width, heads) = (2, 5, 8, 2);
        let d = width / heads;
        let attn = CausalSelfAttention::new("a", width, heads, &mut Rng::new(1), &dev).unwrap();
        let mut rng = Rng::new(2);
        let xv: Vec<f32> = (0..b * t * width)
            .map(|_| rng.range(-1.0, 1.0) as f32)
            .collect();
        let x = Tensor::from_vec(xv, &[b, t, width], &dev).unwrap();
        let got = attn.forward(&x).unwrap().to_vec().unwrap();

        // Reference: plain loops over batch, head, query and key, then the projection.
        let qkv = attn.qkv.forward(&x).unwrap().to_vec().unwrap();
        let w = attn.proj.weight.get().to_vec().unwrap();
        let bias = attn.proj.bias.get().to_vec().unwrap();
        let scale = 1.0 / (d as f32).sqrt();
        let mut want = vec![0.0f32; b * t * width];
        for bi in 0..b {
            let rows = &qkv[bi * t * 3 * width..(bi + 1) * t * 3 * width];
            let mut merged = vec![0.0f32; t * width];
            for h in 0..heads {
                let q = head_cols(rows, t, 3 * width, h * d, d);
                let k = head_cols(rows, t, 3 * width, width + h * d, d);
                let v = head_cols(rows, t, 3 * width, 2 * width + h * d, d);
                for i in 0..t {
                    let s: Vec<f32> = (0..=i)
                        .map(|j| scale * q[i].iter().zip(&k[j]).map(|(a, c)| a * c).sum::<f32>())
                        .collect();
                    let m = s.iter().copied().fold(f32::MIN, f32::max);
                    let e: Vec<f32> = s.iter().map(|x| (x - m).exp()).collect();
                    let z: f32 = e.iter().sum();
                    for c in 0..d {
                        merged[i * width + h * d + c] =
                            (0..=i).map(|j| e[j] / z * v[j][c]).sum::<f32>();
                    }
                }
            }
            for i in 0..t {
                for o in 0..width {
                    want[(bi * t + i) * width + o] = bias[o]
                        + (0..width)
                            .map(|c| merged[i * width + c] * w[c * width + o])
                            .sum::<f32>();
                }
            }
        }
        let diff = got
            .iter()
            .zip(&want)
            .map(|(a, c)| (a - c).abs())
            .fold(0.0, f32::max);
        assert!(diff < 1e-5, "fused vs loop: {diff}");

        // Two new positions after three cached ones equal the last rows of the full pass.
        let mut cache = KvCache::new();
        let first = attn
            .forward_cached(&x.narrow(1, 0, 3).unwrap(), &mut cache)
            .unwrap();
        assert_eq!(cache.len(), 3);
        let rest = attn
            .forward_cached(&x.narrow(1, 3, 2).unwrap(), &mut cache)
            .unwrap();
        assert_eq!(cache.len(), 5);
        let joined = Tensor::cat(&[&first, &rest], 1).unwrap().to_vec().unwrap();
        let diff = joined
            .iter()
            .zip(&got)
            .map(|(a, c)| (a - c).abs())
            .fold(0.0, f32::max);
        assert!(diff < 1e-5, "cached vs full: {diff}");
        assert!(CausalSelfAttention::new("bad", 10, 3, &mut Rng::new(0), &dev).is_err());
    }
}
