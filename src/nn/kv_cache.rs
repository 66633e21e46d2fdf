//! The key/value cache of one attention layer for incremental (autoregressive) decoding.
//!
//! The cache is a buffer `[batch, heads, capacity, head_dim]` on the model's device whose
//! first `len` rows per head are filled: an append writes the new rows in place (one
//! block copy) and the capacity doubles when full, so appends cost amortised O(new rows)
//! instead of copying the whole cache every step, and attention reads the filled prefix
//! directly (see [`Tensor::attention_with_cache_rows`]).

use crate::backend::BlockCopy;
use crate::error::{Error, Result};
use crate::tensor::Tensor;

/// Smallest capacity (rows per head) a cache starts with.
const MIN_CAPACITY: usize = 16;

/// Keys and values of the positions one attention layer has seen so far, `[batch, heads,
/// capacity, head_dim]` each, of which the first `len` rows per head are filled; empty
/// before the first call.
#[derive(Clone, Debug, Default)]
pub struct KvCache {
    keys: Option<Tensor>,
    values: Option<Tensor>,
    len: usize,
    /// Rows per head the first buffer is allocated with (at least [`MIN_CAPACITY`]).
    reserve: usize,
}

impl KvCache {
    /// An empty cache.
    pub fn new() -> KvCache {
        KvCache::default()
    }

    /// An empty cache whose first append allocates room for `rows` positions per head,
    /// so a decode of at most `rows` positions never regrows (a model knows its context).
    pub fn with_capacity(rows: usize) -> KvCache {
        KvCache {
            reserve: rows,
            ..KvCache::default()
        }
    }

    /// Number of cached positions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is cached yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Batch size of the cached rows, if any.
    pub(crate) fn batch(&self) -> Option<usize> {
        self.keys.as_ref().map(|k| k.shape()[0])
    }

    /// Appends the keys and values `[batch, heads, t_new, head_dim]` of new positions and
    /// returns the key and value buffers, whose first [`len`](Self::len) rows per head are
    /// the whole cache.
    pub(crate) fn append(&mut self, k: &Tensor, v: &Tensor) -> Result<(Tensor, Tensor)> {
        if k.rank() != 4 || k.shape() != v.shape() {
            return Err(Error::shape(
                "KvCache::append",
                format!(
                    "keys {:?} and values {:?} must be one [batch, heads, time, head_dim] shape",
                    k.shape(),
                    v.shape()
                ),
            ));
        }
        let added = k.shape()[2];
        let keys = append_rows(self.keys.take(), self.len, self.reserve, k)?;
        let values = append_rows(self.values.take(), self.len, self.reserve, v)?;
        self.len += added;
        self.keys = Some(keys.clone());
        self.values = Some(values.clone());
        Ok((keys, values))
    }
}

/// The block copy of `rows_per_head` rows of every one of `heads` heads, from a buffer of
/// `src_cap` rows per head (row `src_row` on) to one of `dst_cap` (row `dst_row` on).
fn head_rows(
    heads: usize,
    rows_per_head: usize,
    d: usize,
    (src_cap, src_row): (usize, usize),
    (dst_cap, dst_row): (usize, usize),
) -> BlockCopy {
    BlockCopy {
        rows: heads,
        cols: rows_per_head * d,
        src_offset: src_row * d,
        src_stride: src_cap * d,
        dst_offset: dst_row * d,
        dst_stride: dst_cap * d,
        add: false,
    }
}

/// `buf` (`len` filled rows per head, or none) with the rows of `new` written after
/// them: in place when `buf` has room and nothing else holds it, else in a new buffer of
/// doubled capacity (the first one of `reserve` rows when they suffice).
fn append_rows(buf: Option<Tensor>, len: usize, reserve: usize, new: &Tensor) -> Result<Tensor> {
    const OP: &str = "KvCache::append";
    let (b, h, n, d) = (
        new.shape()[0],
        new.shape()[1],
        new.shape()[2],
        new.shape()[3],
    );
    let need = len + n;
    let fits = |t: &Tensor| t.shape()[..2] == [b, h] && t.shape()[3] == d && t.shape()[2] >= need;
    let mut buf = match buf {
        Some(t) if fits(&t) => t,
        Some(t) if t.shape()[..2] != [b, h] || t.shape()[3] != d => {
            return Err(Error::shape(
                OP,
                format!(
                    "new rows {:?} against a cache of {:?}",
                    new.shape(),
                    t.shape()
                ),
            ))
        }
        old => {
            let grown = old.as_ref().map_or(reserve, |t| 2 * t.shape()[2]);
            let cap = need.max(grown).max(MIN_CAPACITY);
            regrow(old.as_ref(), len, cap, [b, h, d], new)?
        }
    };
    if buf.storage_mut().is_none() {
        // Shared (a clone of the cache, or a recorded graph holds it): copy on write.
        let cap = buf.shape()[2];
        buf = regrow(Some(&buf), len, cap, [b, h, d], new)?;
    }
    let cap = buf.shape()[2];
    let dst = buf
        .storage_mut()
        .ok_or_else(|| Error::invalid(OP, "cache buffer is not writable"))?;
    dst.copy_block_into(new.storage(), &head_rows(b * h, n, d, (n, 0), (cap, len)))?;
    Ok(buf)
}

/// A fresh zeroed `[b, h, cap, d]` buffer on `like`'s device holding the first `len`
/// rows per head of `old`.
fn regrow(
    old: Option<&Tensor>,
    len: usize,
    cap: usize,
    [b, h, d]: [usize; 3],
    like: &Tensor,
) -> Result<Tensor> {
    let mut buf = Tensor::zeros(&[b, h, cap, d], like.device())?;
    if let Some(old) = old {
        let old_cap = old.shape()[2];
        let dst = buf
            .storage_mut()
            .ok_or_else(|| Error::invalid("KvCache::append", "a fresh buffer is shared"))?;
        dst.copy_block_into(
            old.storage(),
            &head_rows(b * h, len, d, (old_cap, 0), (cap, 0)),
        )?;
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::Device;

    /// `[1, 2, n, 1]` rows numbered from `first`: head 0 gets first.., head 1 gets 100 + first...
    fn rows(first: usize, n: usize) -> Tensor {
        let v: Vec<f32> = (0..2)
            .flat_map(|h| (0..n).map(move |i| (100 * h + first + i) as f32))
            .collect();
        Tensor::from_vec(v, &[1, 2, n, 1], &Device::cpu()).unwrap()
    }

    #[test]
    fn appends_in_place_and_doubles_capacity_keeping_every_row() {
        let mut cache = KvCache::new();
        let mut seen_caps = Vec::new();
        for step in 0..40 {
            let (k, _) = cache.append(&rows(step, 1), &rows(step, 1)).unwrap();
            seen_caps.push(k.shape()[2]);
        }
        assert_eq!(cache.len(), 40);
        // 16 rows, then 32, then 64: three buffers for 40 appends.
        assert_eq!(seen_caps[0], 16);
        assert_eq!(seen_caps[16], 32);
        assert_eq!(seen_caps[39], 64);
        let k = cache.keys.clone().unwrap().to_vec().unwrap();
        for h in 0..2 {
            for i in 0..40 {
                assert_eq!(k[h * 64 + i], (100 * h + i) as f32);
            }
        }
        // A cache reserved for the whole decode allocates once.
        let mut reserved = KvCache::with_capacity(40);
        for step in 0..40 {
            let (k, _) = reserved.append(&rows(step, 1), &rows(step, 1)).unwrap();
            assert_eq!(k.shape()[2], 40, "step {step}");
        }
        // A clone shares the buffer: appending to it copies, the original is unchanged.
        let mut other = cache.clone();
        other.append(&rows(1000, 1), &rows(1000, 1)).unwrap();
        assert_eq!(cache.keys.clone().unwrap().to_vec().unwrap()[40], 0.0);
        assert_eq!(other.keys.clone().unwrap().to_vec().unwrap()[40], 1000.0);
        assert!(cache
            .append(
                &rows(0, 1).reshape(&[2, 1, 1, 1]).unwrap(),
                &rows(0, 1).reshape(&[2, 1, 1, 1]).unwrap()
            )
            .is_err());
    }
}
