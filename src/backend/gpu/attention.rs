//! Launchers of shaders/attention.wgsl: the fused causal attention forward (saving the
//! log-sum-exp) and its backward (row corrections, dq, then dk and dv), over dense
//! tensors, KV caches with spare rows, and packed QKV projections read in place (each an
//! [`AttentionLayout`], the same the CPU kernels take).

use super::context::grid_2d;
use super::params::{word, AttentionParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::backend::cpu::CpuStorage;
use crate::backend::fused::{AttentionLayout, AttentionSpec, HeadRows};
use crate::error::{Error, Result};

/// Threads (query or key rows) per workgroup.
const ROWS_PER_GROUP: usize = 64;

/// Largest head_dim the kernels hold in registers.
pub const MAX_GPU_HEAD_DIM: usize = 128;

/// Rows per K/V (or Q/dO) tile: two tiles of `tile x head_dim` floats stay within 12 KiB
/// of workgroup memory (the WebGPU default limit is 16 KiB).
fn tile_rows(head_dim: usize) -> u32 {
    (1536 / head_dim).clamp(1, 64) as u32
}

fn key(entry: &'static str, flag: &'static str, spec: &AttentionSpec) -> KernelKey {
    let mut s = Specialisation::none()
        .constant("D", spec.head_dim as u32)
        .constant("BR", ROWS_PER_GROUP as u32)
        .constant("BC", tile_rows(spec.head_dim));
    for f in ["FORWARD", "DELTA", "DQ", "DKV"] {
        s = s.flag(f, f == flag);
    }
    KernelKey {
        shader: Shader::Attention,
        entry,
        spec: s,
    }
}

fn params(spec: &AttentionSpec, layout: &AttentionLayout) -> Result<AttentionParams> {
    let rows = |r: &HeadRows, what: &str| -> Result<[u32; 5]> {
        Ok([
            word(what, r.heads)?,
            word(what, r.batch_stride)?,
            word(what, r.head_stride)?,
            word(what, r.row_stride)?,
            word(what, r.offset)?,
        ])
    };
    let [q_heads, q_batch, q_head, q_row, q_off] = rows(&layout.q, "q layout")?;
    let [k_heads, k_batch, k_head, k_row, k_off] = rows(&layout.k, "k layout")?;
    let [v_heads, v_batch, v_head, v_row, v_off] = rows(&layout.v, "v layout")?;
    let [o_heads, o_batch, o_head, o_row, o_off] = rows(&layout.out, "output layout")?;
    Ok(AttentionParams {
        bh: word("batch_heads", spec.batch_heads)?,
        q_len: word("q_len", spec.q_len)?,
        kv_len: word("kv_len", spec.kv_len)?,
        offset: word("query_offset", spec.query_offset)?,
        scale: spec.scale,
        rows: word("rows", spec.batch_heads * spec.q_len)?,
        q_heads,
        q_batch,
        q_head,
        q_row,
        q_off,
        k_heads,
        k_batch,
        k_head,
        k_row,
        k_off,
        v_heads,
        v_batch,
        v_head,
        v_row,
        v_off,
        o_heads,
        o_batch,
        o_head,
        o_row,
        o_off,
        ..Default::default()
    })
}

/// One past the last value `rows` rows of every head of `layout` reach (0 when empty).
fn extent(layout: &HeadRows, spec: &AttentionSpec, rows: usize) -> usize {
    if spec.batch_heads == 0 || rows == 0 || spec.head_dim == 0 {
        0
    } else {
        // Strides are non-negative, so the last row of the last head is the furthest.
        layout.at(spec.batch_heads - 1, rows - 1) + spec.head_dim
    }
}

/// Fails unless the kernel can run `spec` and every buffer holds what `layout` addresses.
fn check(
    op: &'static str,
    spec: &AttentionSpec,
    layout: &AttentionLayout,
    [q, k, v]: [&GpuStorage; 3],
) -> Result<()> {
    if spec.head_dim > MAX_GPU_HEAD_DIM {
        return Err(Error::invalid(
            op,
            format!(
                "head_dim {} exceeds {MAX_GPU_HEAD_DIM}, the largest the GPU kernel supports",
                spec.head_dim
            ),
        ));
    }
    if spec.kv_len > spec.kv_stride {
        return Err(Error::invalid(
            op,
            format!(
                "{} keys do not fit {} rows per head",
                spec.kv_len, spec.kv_stride
            ),
        ));
    }
    for (name, buf, rows, lay) in [
        ("q", q, spec.q_len, &layout.q),
        ("k", k, spec.kv_len, &layout.k),
        ("v", v, spec.kv_len, &layout.v),
    ] {
        let need = extent(lay, spec, rows);
        if need > buf.len() {
            return Err(Error::invalid(
                op,
                format!(
                    "{spec:?} reads {need} values of {name}, which holds {}",
                    buf.len()
                ),
            ));
        }
    }
    Ok(())
}

/// Workgroups for `rows` rows per head.
fn groups(spec: &AttentionSpec, rows: usize) -> Result<[u32; 3]> {
    grid_2d(spec.batch_heads * rows.div_ceil(ROWS_PER_GROUP))
}

/// The degenerate cases (no rows, no features) through the CPU reference.
fn degenerate(spec: &AttentionSpec) -> bool {
    spec.batch_heads * spec.q_len == 0 || spec.head_dim == 0
}

impl GpuStorage {
    /// Output `[bh, q_len, d]` and log-sum-exp `[bh, q_len]` of causal attention over
    /// dense q and k, v `[bh, kv_stride, d]` (of which the first `kv_len` rows per head
    /// are read).
    pub fn attention_forward(
        q: &GpuStorage,
        k: &GpuStorage,
        v: &GpuStorage,
        spec: &AttentionSpec,
    ) -> Result<(GpuStorage, GpuStorage)> {
        const OP: &str = "causal_attention";
        q.same_context(k, OP)?;
        q.same_context(v, OP)?;
        let layout = AttentionLayout::dense(spec);
        check(OP, spec, &layout, [q, k, v])?;
        let out_len = spec.batch_heads * spec.q_len * spec.head_dim;
        if degenerate(spec) {
            let (o, l) = CpuStorage::attention_forward(
                &CpuStorage::from_vec(q.to_vec()?),
                &CpuStorage::from_vec(k.to_vec()?),
                &CpuStorage::from_vec(v.to_vec()?),
                spec,
            );
            return upload_pair(q.context(), o, l);
        }
        Self::forward_at([q, k, v], spec, &layout, out_len)
    }

    /// Output `[batch, time, heads * d]` and log-sum-exp `[batch * heads, time]` of causal
    /// self-attention over a packed projection `[batch, time, 3 * heads * d]`, read in place.
    pub fn attention_packed_forward(
        qkv: &GpuStorage,
        heads: usize,
        spec: &AttentionSpec,
    ) -> Result<(GpuStorage, GpuStorage)> {
        const OP: &str = "causal_attention_packed";
        let layout = AttentionLayout::packed(heads, spec);
        check(OP, spec, &layout, [qkv, qkv, qkv])?;
        if degenerate(spec) {
            let (o, l) = CpuStorage::attention_packed_forward(
                &CpuStorage::from_vec(qkv.to_vec()?),
                heads,
                spec,
            );
            return upload_pair(qkv.context(), o, l);
        }
        let out_len = spec.batch_heads * spec.q_len * spec.head_dim;
        Self::forward_at([qkv, qkv, qkv], spec, &layout, out_len)
    }

    fn forward_at(
        [q, k, v]: [&GpuStorage; 3],
        spec: &AttentionSpec,
        layout: &AttentionLayout,
        out_len: usize,
    ) -> Result<(GpuStorage, GpuStorage)> {
        let ctx = q.context();
        let out = GpuStorage::uninit(ctx, out_len)?;
        let lse = GpuStorage::uninit(ctx, spec.batch_heads * spec.q_len)?;
        ctx.dispatch(
            &key("attention_forward", "FORWARD", spec),
            &params(spec, layout)?,
            &[
                q.buffer(),
                k.buffer(),
                v.buffer(),
                out.buffer(),
                lse.buffer(),
            ],
            groups(spec, spec.q_len)?,
        )?;
        Ok((out, lse))
    }

    /// (dq, dk, dv) of causal attention from the saved output and log-sum-exp, in the
    /// layouts of q, k and v.
    #[allow(clippy::too_many_arguments)]
    pub fn attention_backward(
        q: &GpuStorage,
        k: &GpuStorage,
        v: &GpuStorage,
        out: &GpuStorage,
        lse: &GpuStorage,
        d_out: &GpuStorage,
        spec: &AttentionSpec,
    ) -> Result<(GpuStorage, GpuStorage, GpuStorage)> {
        const OP: &str = "causal_attention backward";
        for other in [k, v, out, lse, d_out] {
            q.same_context(other, OP)?;
        }
        let layout = AttentionLayout::dense(spec);
        check(OP, spec, &layout, [q, k, v])?;
        let ctx = q.context();
        // Every row the layouts address is written; spare cache rows (kv_stride > kv_len)
        // and degenerate calls get zeros.
        let dense = spec.kv_stride == spec.kv_len && !degenerate(spec);
        let buffer = |n: usize| {
            if dense {
                GpuStorage::uninit(ctx, n)
            } else {
                GpuStorage::full(ctx, n, 0.0)
            }
        };
        let (dq, dk, dv) = (buffer(q.len())?, buffer(k.len())?, buffer(v.len())?);
        if !degenerate(spec) {
            Self::backward_at([q, k, v, out, lse, d_out], [&dq, &dk, &dv], spec, &layout)?;
        }
        Ok((dq, dk, dv))
    }

    /// The packed projection's gradient `[batch, time, 3 * heads * d]` for
    /// [`GpuStorage::attention_packed_forward`]: dq, dk and dv written in place into one
    /// buffer in the projection's layout.
    pub fn attention_packed_backward(
        qkv: &GpuStorage,
        out: &GpuStorage,
        lse: &GpuStorage,
        d_out: &GpuStorage,
        heads: usize,
        spec: &AttentionSpec,
    ) -> Result<GpuStorage> {
        const OP: &str = "causal_attention_packed backward";
        for other in [out, lse, d_out] {
            qkv.same_context(other, OP)?;
        }
        let layout = AttentionLayout::packed(heads, spec);
        check(OP, spec, &layout, [qkv, qkv, qkv])?;
        let tiled = 3 * spec.batch_heads * spec.q_len * spec.head_dim;
        if spec.q_len != spec.kv_len || qkv.len() != tiled {
            return Err(Error::invalid(
                OP,
                format!(
                    "{spec:?} over {heads} heads is not self-attention over a projection of {} values",
                    qkv.len()
                ),
            ));
        }
        // The q, k and v layouts tile the projection, so the kernels write every value;
        // only a degenerate call (nothing to attend) needs the zeros written here.
        if degenerate(spec) {
            return GpuStorage::full(qkv.context(), qkv.len(), 0.0);
        }
        let d_qkv = GpuStorage::uninit(qkv.context(), qkv.len())?;
        Self::backward_at(
            [qkv, qkv, qkv, out, lse, d_out],
            [&d_qkv, &d_qkv, &d_qkv],
            spec,
            &layout,
        )?;
        Ok(d_qkv)
    }

    fn backward_at(
        [q, k, v, out, lse, d_out]: [&GpuStorage; 6],
        [dq, dk, dv]: [&GpuStorage; 3],
        spec: &AttentionSpec,
        layout: &AttentionLayout,
    ) -> Result<()> {
        let ctx = q.context();
        let rows = spec.batch_heads * spec.q_len;
        let p = params(spec, layout)?;
        let delta = GpuStorage::uninit(ctx, rows)?;
        ctx.dispatch(
            &key("attention_delta", "DELTA", spec),
            &p,
            &[out.buffer(), d_out.buffer(), delta.buffer()],
            grid_2d(rows.div_ceil(ROWS_PER_GROUP))?,
        )?;
        ctx.dispatch(
            &key("attention_dq", "DQ", spec),
            &p,
            &[
                q.buffer(),
                k.buffer(),
                v.buffer(),
                d_out.buffer(),
                lse.buffer(),
                delta.buffer(),
                dq.buffer(),
            ],
            groups(spec, spec.q_len)?,
        )?;
        ctx.dispatch(
            &key("attention_dkv", "DKV", spec),
            &p,
            &[
                q.buffer(),
                k.buffer(),
                v.buffer(),
                d_out.buffer(),
                lse.buffer(),
                delta.buffer(),
                dk.buffer(),
                dv.buffer(),
            ],
            groups(spec, spec.kv_len)?,
        )?;
        Ok(())
    }
}

/// A CPU result pair uploaded to `ctx`.
fn upload_pair(
    ctx: &std::sync::Arc<super::context::GpuContext>,
    a: CpuStorage,
    b: CpuStorage,
) -> Result<(GpuStorage, GpuStorage)> {
    Ok((
        GpuStorage::from_slice(ctx, a.as_slice())?,
        GpuStorage::from_slice(ctx, b.as_slice())?,
    ))
}
