//! Fused causal attention, full and against a key/value cache.

use super::backprop::Op;
use super::Tensor;
use crate::backend::AttentionSpec;
use crate::backend::Storage;
use crate::error::{Error, Result};

impl Tensor {
    /// `softmax(q k^T scale + causal mask) v` for `q`, `k`, `v` of shape
    /// `[batch, heads, time, head_dim]`, in one fused kernel that never forms the
    /// `[time, time]` scores (see [`crate::backend::cpu`] and `shaders/attention.wgsl`).
    pub fn causal_attention(&self, k: &Tensor, v: &Tensor, scale: f32) -> Result<Tensor> {
        const OP: &str = "causal_attention";
        let spec = self.attention_spec(OP, k, v, scale, 0)?;
        if spec.q_len != spec.kv_len {
            return Err(Error::shape(
                OP,
                format!(
                    "q {:?} and k {:?} need the same time axis (use attention_with_cache for a KV cache)",
                    self.shape(),
                    k.shape()
                ),
            ));
        }
        self.attention_op(k, v, spec)
    }

    /// Causal self-attention over a packed projection: `self` is `[batch, time, 3 *
    /// heads * head_dim]`, each step's queries, keys and values side by side with the
    /// heads contiguous inside each (what one product with a fused QKV weight gives), and
    /// the result is `[batch, time, heads * head_dim]`, heads side by side (what the
    /// output projection takes). Equal to splitting the three, moving heads to
    /// `[batch, heads, time, head_dim]`, [`Tensor::causal_attention`] and merging back.
    /// One kernel reads the projection in place and writes its gradient in the same
    /// layout, so none of those per-head copies is made.
    pub fn causal_attention_packed(&self, heads: usize, scale: f32) -> Result<Tensor> {
        const OP: &str = "causal_attention_packed";
        let s = self.shape();
        if s.len() != 3 || heads == 0 || !s[2].is_multiple_of(3 * heads) {
            return Err(Error::shape(
                OP,
                format!("need [batch, time, 3 * heads * head_dim] with {heads} heads, got {s:?}"),
            ));
        }
        if !scale.is_finite() {
            return Err(Error::invalid(OP, format!("scale {scale} is not finite")));
        }
        let (b, t, width) = (s[0], s[1], s[2] / 3);
        let d = width / heads;
        let spec = AttentionSpec {
            batch_heads: b * heads,
            q_len: t,
            kv_len: t,
            head_dim: d,
            scale,
            query_offset: 0,
            kv_stride: t,
        };
        let (out, lse) = Storage::attention_packed_forward(self.storage(), heads, &spec)?;
        let lse = Tensor::from_storage(lse, vec![b * heads, t], self.device().clone(), None);
        Ok(Tensor::derived(
            out,
            vec![b, t, width],
            self.device(),
            &[self],
            || Op::AttentionPacked {
                qkv: self.clone(),
                lse,
                heads,
                spec,
            },
        ))
    }

    /// The packed projection's gradient for [`Tensor::causal_attention_packed`].
    pub(crate) fn attention_packed_backward(
        qkv: &Tensor,
        out: &Tensor,
        lse: &Tensor,
        d_out: &Tensor,
        heads: usize,
        spec: &AttentionSpec,
    ) -> Result<Tensor> {
        let d_qkv = Storage::attention_packed_backward(
            qkv.storage(),
            out.storage(),
            lse.storage(),
            d_out.storage(),
            heads,
            spec,
        )?;
        Ok(Tensor::from_storage(
            d_qkv,
            qkv.shape().to_vec(),
            qkv.device().clone(),
            None,
        ))
    }

    /// Attention of new query rows `[batch, heads, t_new, head_dim]` against a key/value
    /// cache `[batch, heads, t_total, head_dim]`: query row `i` sees keys
    /// `0..=query_offset + i`. With `query_offset = t_total - t_new` this equals the last
    /// `t_new` rows of [`Tensor::causal_attention`] over the whole sequence.
    pub fn attention_with_cache(
        &self,
        k_cache: &Tensor,
        v_cache: &Tensor,
        scale: f32,
        query_offset: usize,
    ) -> Result<Tensor> {
        const OP: &str = "attention_with_cache";
        let spec = self.attention_spec(OP, k_cache, v_cache, scale, query_offset)?;
        if query_offset + spec.q_len > spec.kv_len {
            return Err(Error::shape(
                OP,
                format!(
                    "query rows {query_offset}..{} reach past the {} cached keys of {:?}",
                    query_offset + spec.q_len,
                    spec.kv_len,
                    k_cache.shape()
                ),
            ));
        }
        self.attention_op(k_cache, v_cache, spec)
    }

    /// [`Tensor::attention_with_cache`] against cache buffers with spare rows:
    /// `k_buf`, `v_buf` are `[batch, heads, capacity, head_dim]` of which the first
    /// `kv_len` rows of each head are the cached keys and values (the rest is ignored).
    /// This lets a cache grow in place instead of being copied per step.
    pub fn attention_with_cache_rows(
        &self,
        k_buf: &Tensor,
        v_buf: &Tensor,
        kv_len: usize,
        scale: f32,
        query_offset: usize,
    ) -> Result<Tensor> {
        const OP: &str = "attention_with_cache_rows";
        let mut spec = self.attention_spec(OP, k_buf, v_buf, scale, query_offset)?;
        if kv_len > spec.kv_stride || query_offset + spec.q_len > kv_len {
            return Err(Error::shape(
                OP,
                format!(
                    "query rows {query_offset}..{} and {kv_len} cached keys do not fit buffers {:?}",
                    query_offset + spec.q_len,
                    k_buf.shape()
                ),
            ));
        }
        spec.kv_len = kv_len;
        self.attention_op(k_buf, v_buf, spec)
    }

    fn attention_spec(
        &self,
        op: &'static str,
        k: &Tensor,
        v: &Tensor,
        scale: f32,
        query_offset: usize,
    ) -> Result<AttentionSpec> {
        self.same_device(op, k)?;
        self.same_device(op, v)?;
        let (qs, ks, vs) = (self.shape(), k.shape(), v.shape());
        if qs.len() != 4 || ks.len() != 4 || ks != vs || qs[0] != ks[0] || qs[1] != ks[1] {
            return Err(Error::shape(
                op,
                format!(
                    "need q [batch, heads, t_q, d] and k = v [batch, heads, t_kv, d], got q {qs:?}, k {ks:?}, v {vs:?}"
                ),
            ));
        }
        if qs[3] != ks[3] {
            return Err(Error::shape(
                op,
                format!("head_dim of q {qs:?} and k {ks:?} differ"),
            ));
        }
        if !scale.is_finite() {
            return Err(Error::invalid(op, format!("scale {scale} is not finite")));
        }
        Ok(AttentionSpec {
            batch_heads: qs[0] * qs[1],
            q_len: qs[2],
            kv_len: ks[2],
            head_dim: qs[3],
            scale,
            query_offset,
            kv_stride: ks[2],
        })
    }

    fn attention_op(&self, k: &Tensor, v: &Tensor, spec: AttentionSpec) -> Result<Tensor> {
        let (out, lse) =
            Storage::attention_forward(self.storage(), k.storage(), v.storage(), &spec)?;
        let lse = Tensor::from_storage(
            lse,
            vec![spec.batch_heads, spec.q_len],
            self.device().clone(),
            None,
        );
        Ok(Tensor::derived(
            out,
            self.shape().to_vec(),
            self.device(),
            &[self, k, v],
            || Op::Attention {
                q: self.clone(),
                k: k.clone(),
                v: v.clone(),
                lse,
                spec,
            },
        ))
    }

    /// (dq, dk, dv) of attention `out` given its saved log-sum-exp and output gradient.
    pub(crate) fn attention_backward(
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        out: &Tensor,
        lse: &Tensor,
        d_out: &Tensor,
        spec: &AttentionSpec,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let (dq, dk, dv) = Storage::attention_backward(
            q.storage(),
            k.storage(),
            v.storage(),
            out.storage(),
            lse.storage(),
            d_out.storage(),
            spec,
        )?;
        let plain = |s: Storage, like: &Tensor| {
            Tensor::from_storage(s, like.shape().to_vec(), like.device().clone(), None)
        };
        Ok((plain(dq, q), plain(dk, k), plain(dv, v)))
    }
}
