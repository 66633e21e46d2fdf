//! Launchers of shaders/attention.wgsl: the fused causal attention forward (saving the
//! log-sum-exp) and its backward (row corrections, dq, then dk and dv).

use super::context::grid_2d;
use super::params::{word, AttentionParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::backend::cpu::CpuStorage;
use crate::backend::fused::AttentionSpec;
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

fn params(spec: &AttentionSpec) -> Result<AttentionParams> {
    Ok(AttentionParams {
        bh: word("batch_heads", spec.batch_heads)?,
        q_len: word("q_len", spec.q_len)?,
        kv_len: word("kv_len", spec.kv_len)?,
        offset: word("query_offset", spec.query_offset)?,
        scale: spec.scale,
        rows: word("rows", spec.batch_heads * spec.q_len)?,
        ..Default::default()
    })
}

fn check(spec: &AttentionSpec, q: &GpuStorage, k: &GpuStorage, v: &GpuStorage) -> Result<()> {
    if spec.head_dim > MAX_GPU_HEAD_DIM {
        return Err(Error::invalid(
            "causal_attention",
            format!(
                "head_dim {} exceeds {MAX_GPU_HEAD_DIM}, the largest the GPU kernel supports",
                spec.head_dim
            ),
        ));
    }
    if spec.kv_stride != spec.kv_len {
        return Err(Error::invalid(
            "causal_attention",
            format!(
                "the GPU kernel needs dense keys and values, got {} rows per head for {} keys",
                spec.kv_stride, spec.kv_len
            ),
        ));
    }
    let q_need = spec.batch_heads * spec.q_len * spec.head_dim;
    let kv_need = spec.batch_heads * spec.kv_len * spec.head_dim;
    if q.len() != q_need || k.len() != kv_need || v.len() != kv_need {
        return Err(Error::invalid(
            "causal_attention",
            format!(
                "{spec:?} does not match buffers of {}, {}, {} floats",
                q.len(),
                k.len(),
                v.len()
            ),
        ));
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
    /// Output `[bh, q_len, d]` and log-sum-exp `[bh, q_len]` of causal attention.
    pub fn attention_forward(
        q: &GpuStorage,
        k: &GpuStorage,
        v: &GpuStorage,
        spec: &AttentionSpec,
    ) -> Result<(GpuStorage, GpuStorage)> {
        q.same_context(k, "causal_attention")?;
        q.same_context(v, "causal_attention")?;
        check(spec, q, k, v)?;
        let ctx = q.context();
        if degenerate(spec) {
            let empty = CpuStorage::from_vec(Vec::new());
            let kv = CpuStorage::from_vec(vec![0.0; k.len()]);
            let (o, l) = CpuStorage::attention_forward(&empty, &kv, &kv, spec);
            return Ok((
                GpuStorage::from_slice(ctx, o.as_slice())?,
                GpuStorage::from_slice(ctx, l.as_slice())?,
            ));
        }
        let out = GpuStorage::uninit(ctx, q.len())?;
        let lse = GpuStorage::uninit(ctx, spec.batch_heads * spec.q_len)?;
        ctx.dispatch(
            &key("attention_forward", "FORWARD", spec),
            &params(spec)?,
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

    /// (dq, dk, dv) of causal attention from the saved output and log-sum-exp.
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
        for other in [k, v, out, lse, d_out] {
            q.same_context(other, "causal_attention backward")?;
        }
        check(spec, q, k, v)?;
        let ctx = q.context();
        if degenerate(spec) {
            let zeros = |n: usize| GpuStorage::full(ctx, n, 0.0);
            return Ok((zeros(q.len())?, zeros(k.len())?, zeros(v.len())?));
        }
        let rows = spec.batch_heads * spec.q_len;
        let p = params(spec)?;
        let delta = GpuStorage::uninit(ctx, rows)?;
        ctx.dispatch(
            &key("attention_delta", "DELTA", spec),
            &p,
            &[out.buffer(), d_out.buffer(), delta.buffer()],
            grid_2d(rows.div_ceil(ROWS_PER_GROUP))?,
        )?;
        let dq = GpuStorage::uninit(ctx, q.len())?;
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
        let dk = GpuStorage::uninit(ctx, k.len())?;
        let dv = GpuStorage::uninit(ctx, v.len())?;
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
        Ok((dq, dk, dv))
    }
}
