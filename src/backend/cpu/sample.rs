//! Counter-based normal draws and the fused reparameterisation on the CPU.

use super::{pool, CpuStorage, PARALLEL_THRESHOLD};
use crate::backend::fused::SampleSpec;
use crate::backend::philox::normals_block;
use rayon::prelude::*;

/// Blocks of four values handed to one rayon task.
const BLOCKS_PER_TASK: usize = 1024;

/// Fills `out` with elements `start..start + out.len()` of the normal stream `sample`.
pub(super) fn fill_normals(out: &mut [f32], sample: SampleSpec) {
    let fill = |(task, chunk): (usize, &mut [f32])| {
        // Stream element of chunk[0], and the Philox block and lane it sits in.
        let first = sample.start + (task * 4 * BLOCKS_PER_TASK) as u64;
        let mut block = first / 4;
        let mut lane = (first % 4) as usize;
        let mut rest = chunk;
        while !rest.is_empty() {
            let n = normals_block(sample.seed, sample.offset, block);
            let take = (4 - lane).min(rest.len());
            let (dst, tail) = rest.split_at_mut(take);
            dst.copy_from_slice(&n[lane..lane + take]);
            rest = tail;
            block += 1;
            lane = 0;
        }
    };
    if out.len() >= PARALLEL_THRESHOLD {
        out.par_chunks_mut(4 * BLOCKS_PER_TASK)
            .enumerate()
            .for_each(fill);
    } else {
        out.chunks_mut(4 * BLOCKS_PER_TASK)
            .enumerate()
            .for_each(fill);
    }
}

impl CpuStorage {
    /// `len` standard normals of stream `sample` (element i from Philox block i / 4).
    pub fn randn(len: usize, sample: SampleSpec) -> CpuStorage {
        let mut out = pool::buffer(len);
        fill_normals(&mut out, sample);
        CpuStorage::from_vec(out)
    }

    /// `mu + exp(0.5 logvar) * eps` element-wise, eps drawn from stream `sample`.
    pub fn reparameterize(mu: &CpuStorage, logvar: &CpuStorage, sample: SampleSpec) -> CpuStorage {
        let mut out = pool::buffer(mu.len());
        fill_normals(&mut out, sample);
        let apply = |(z, (&m, &lv)): (&mut f32, (&f32, &f32))| {
            *z = m + (0.5 * lv).exp() * *z;
        };
        let (mu, lv) = (mu.as_slice(), logvar.as_slice());
        if out.len() >= PARALLEL_THRESHOLD {
            out.par_iter_mut()
                .zip(mu.par_iter().zip(lv.par_iter()))
                .for_each(apply);
        } else {
            out.iter_mut().zip(mu.iter().zip(lv)).for_each(apply);
        }
        CpuStorage::from_vec(out)
    }
}
