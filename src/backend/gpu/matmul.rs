//! Launcher of shaders/matmul.wgsl: batched products tiled in workgroup memory, with the
//! tile configuration chosen by shape.

use super::context::MAX_GROUPS_PER_DIM;
use super::params::{word, MatmulParams};
use super::pipelines::KernelKey;
use super::shader_source::{Shader, Specialisation};
use super::storage::GpuStorage;
use crate::backend::ops::MatmulSpec;
use crate::error::{Error, Result};

/// One tiling of the product: a `bm x bn` output tile per workgroup, stepping `bk` along
/// the contraction, each thread holding a `tm x tn` register tile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TileConfig {
    /// Output rows per workgroup.
    pub bm: u32,
    /// Output columns per workgroup.
    pub bn: u32,
    /// Contraction step held in workgroup memory.
    pub bk: u32,
    /// Output rows per thread.
    pub tm: u32,
    /// Output columns per thread.
    pub tn: u32,
}

impl TileConfig {
    /// 32x32 tiles, 2x2 per thread: small or thin products.
    pub const SMALL: TileConfig = TileConfig {
        bm: 32,
        bn: 32,
        bk: 16,
        tm: 2,
        tn: 2,
    };
    /// 64x64 tiles, 4x4 per thread.
    pub const MEDIUM: TileConfig = TileConfig {
        bm: 64,
        bn: 64,
        bk: 16,
        tm: 4,
        tn: 4,
    };
    /// 128x128 tiles, 8x8 per thread: large products, where arithmetic intensity matters.
    pub const LARGE: TileConfig = TileConfig {
        bm: 128,
        bn: 128,
        bk: 8,
        tm: 8,
        tn: 8,
    };
    /// Every configuration (tests run each on ragged shapes).
    pub const ALL: [TileConfig; 3] = [Self::SMALL, Self::MEDIUM, Self::LARGE];

    /// Threads per workgroup.
    pub fn threads(&self) -> u32 {
        (self.bm / self.tm) * (self.bn / self.tn)
    }

    /// Workgroups needed for `spec`.
    fn groups(&self, spec: &MatmulSpec) -> usize {
        spec.m.div_ceil(self.bm as usize) * spec.n.div_ceil(self.bn as usize) * spec.batch
    }

    /// The configuration used for `spec`: the largest tile that still yields enough
    /// workgroups to fill a large GPU (thresholds to be tuned on real hardware).
    pub fn for_spec(spec: &MatmulSpec) -> TileConfig {
        if Self::LARGE.groups(spec) >= 128 {
            Self::LARGE
        } else if Self::MEDIUM.groups(spec) >= 32 {
            Self::MEDIUM
        } else {
            Self::SMALL
        }
    }
}

impl GpuStorage {
    /// `out[b] = op(self[b]) @ op(rhs[b])` as described by `spec`.
    pub fn matmul(&self, rhs: &GpuStorage, spec: &MatmulSpec) -> Result<GpuStorage> {
        self.matmul_with(rhs, spec, TileConfig::for_spec(spec))
    }

    /// [`GpuStorage::matmul`] with an explicit tile configuration (tests and benches).
    pub fn matmul_with(
        &self,
        rhs: &GpuStorage,
        spec: &MatmulSpec,
        tile: TileConfig,
    ) -> Result<GpuStorage> {
        let out = GpuStorage::uninit(self.context(), spec.batch * spec.m * spec.n)?;
        self.product_into(rhs, spec, tile, &out, Epilogue::Store)?;
        Ok(out)
    }

    /// `out = self @ rhs + bias` (bias `[n]` added to every row) for plain 2-D operands,
    /// the bias added as each product element is stored.
    pub fn matmul_bias(
        &self,
        rhs: &GpuStorage,
        bias: &GpuStorage,
        spec: &MatmulSpec,
    ) -> Result<GpuStorage> {
        plain_2d("matmul_bias", spec)?;
        if bias.len() != spec.n {
            return Err(Error::invalid(
                "matmul_bias",
                format!("bias holds {} values for {} columns", bias.len(), spec.n),
            ));
        }
        self.same_context(bias, "matmul_bias")?;
        let out = GpuStorage::uninit(self.context(), spec.m * spec.n)?;
        let tile = TileConfig::for_spec(spec);
        self.product_into(rhs, spec, tile, &out, Epilogue::Bias(bias))?;
        Ok(out)
    }

    /// `self += lhs^T @ rhs` in place for 2-D operands (`lhs` stored `[k, m]`, `rhs`
    /// `[k, n]`, `self` `[m, n]`): the product is added as it is stored, with no
    /// product-sized temporary.
    pub fn add_transposed_product(
        &mut self,
        lhs: &GpuStorage,
        rhs: &GpuStorage,
        (m, n, k): (usize, usize, usize),
    ) -> Result<()> {
        if self.len() != m * n {
            return Err(Error::invalid(
                "add_transposed_product",
                format!("the sum holds {} values, not {m} x {n}", self.len()),
            ));
        }
        self.same_context(lhs, "add_transposed_product")?;
        let spec = MatmulSpec {
            batch: 1,
            m,
            n,
            k,
            lhs_batch_stride: 0,
            rhs_batch_stride: 0,
            lhs_transposed: true,
            rhs_transposed: false,
        };
        let tile = TileConfig::for_spec(&spec);
        lhs.product_into(rhs, &spec, tile, self, Epilogue::Accumulate)
    }

    /// Runs the product of `spec` into `out` (which holds `batch * m * n` values), each
    /// element finished by `epilogue`.
    fn product_into(
        &self,
        rhs: &GpuStorage,
        spec: &MatmulSpec,
        tile: TileConfig,
        out: &GpuStorage,
        epilogue: Epilogue<'_>,
    ) -> Result<()> {
        self.same_context(rhs, "matmul")?;
        self.same_context(out, "matmul")?;
        let &MatmulSpec { batch, m, n, k, .. } = spec;
        for (name, held, stride, size) in [
            ("lhs", self.len(), spec.lhs_batch_stride, m * k),
            ("rhs", rhs.len(), spec.rhs_batch_stride, k * n),
        ] {
            let needed = if batch == 0 {
                0
            } else {
                (batch - 1) * stride + size
            };
            if needed > held {
                return Err(Error::invalid(
                    "matmul",
                    format!("{name} holds {held} values but {spec:?} reads {needed}"),
                ));
            }
        }
        if out.len() != batch * m * n {
            return Err(Error::invalid(
                "matmul",
                format!(
                    "output holds {} values but {spec:?} writes {}",
                    out.len(),
                    batch * m * n
                ),
            ));
        }
        if batch * m * n == 0 {
            return Ok(());
        }
        let limits = self.context().limits();
        let shared = (tile.bm + tile.bn) * tile.bk * 4;
        if tile.threads() > limits.max_compute_invocations_per_workgroup
            || shared > limits.max_compute_workgroup_storage_size
        {
            return Err(Error::Gpu(format!(
                "matmul tile {tile:?} needs {} threads and {shared} bytes of workgroup memory; the device allows {} and {}",
                tile.threads(),
                limits.max_compute_invocations_per_workgroup,
                limits.max_compute_workgroup_storage_size
            )));
        }
        // vec4 loads when the operand's contiguous extent and batch stride are multiples
        // of 4 (then every vec4 is aligned and wholly in or out of range).
        let lhs_contiguous = if spec.lhs_transposed { m } else { k };
        let rhs_contiguous = if spec.rhs_transposed { k } else { n };
        let vec_a = lhs_contiguous % 4 == 0 && spec.lhs_batch_stride.is_multiple_of(4);
        let vec_b = rhs_contiguous % 4 == 0 && spec.rhs_batch_stride.is_multiple_of(4);
        let key = KernelKey {
            shader: Shader::Matmul,
            entry: "matmul",
            spec: Specialisation::none()
                .constant("BM", tile.bm)
                .constant("BN", tile.bn)
                .constant("BK", tile.bk)
                .constant("TM", tile.tm)
                .constant("TN", tile.tn)
                .flag("TRANS_A", spec.lhs_transposed)
                .flag("TRANS_B", spec.rhs_transposed)
                .flag("VEC_A", vec_a)
                .flag("VEC_B", vec_b)
                .flag("BIAS", matches!(epilogue, Epilogue::Bias(_)))
                .flag("ACCUMULATE", matches!(epilogue, Epilogue::Accumulate)),
        };
        let gx = n.div_ceil(tile.bn as usize);
        let gy = m.div_ceil(tile.bm as usize);
        let max = MAX_GROUPS_PER_DIM as usize;
        if gx > max || gy > max {
            return Err(Error::invalid(
                "matmul",
                format!(
                    "{m} x {n} output needs a {gy} x {gx} grid of tiles; at most {max} per axis"
                ),
            ));
        }
        // Batches beyond one grid's z extent go in further launches.
        let mut base = 0;
        while base < batch {
            let count = (batch - base).min(max);
            let params = MatmulParams {
                m: word("m", m)?,
                n: word("n", n)?,
                k: word("k", k)?,
                batch_base: word("batch base", base)?,
                a_stride: word("lhs batch stride", spec.lhs_batch_stride)?,
                b_stride: word("rhs batch stride", spec.rhs_batch_stride)?,
                ..Default::default()
            };
            let buffers = [self.buffer(), rhs.buffer(), out.buffer()];
            let bias = match epilogue {
                Epilogue::Bias(bias) => Some(bias.buffer()),
                _ => None,
            };
            let bound: Vec<&wgpu::Buffer> = buffers.into_iter().chain(bias).collect();
            self.context()
                .dispatch(&key, &params, &bound, [gx as u32, gy as u32, count as u32])?;
            base += count;
        }
        Ok(())
    }
}

/// What the product kernel does with each finished element.
#[derive(Clone, Copy)]
enum Epilogue<'a> {
    /// Store it.
    Store,
    /// Add the bias value of its column, then store.
    Bias(&'a GpuStorage),
    /// Add it onto the value already in the output.
    Accumulate,
}

/// Fails unless `spec` is one untransposed 2-D product (the fused forms take no other).
fn plain_2d(op: &'static str, spec: &MatmulSpec) -> Result<()> {
    if spec.batch != 1 || spec.lhs_transposed || spec.rhs_transposed {
        return Err(Error::invalid(
            op,
            format!("needs one untransposed 2-D product, got {spec:?}"),
        ));
    }
    Ok(())
}
