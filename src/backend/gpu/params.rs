//! The uniform parameter block of every kernel, as `#[repr(C)]` Pod structs that mirror
//! the WGSL structs field for field.
//!
//! Each block is declared once below, naming the shader that declares its WGSL twin (of
//! the same name). [`GpuContext::dispatch`](super::context::GpuContext::dispatch) takes
//! the struct, refuses one of another shader, and uploads its bytes unchanged; the test
//! at the bottom reflects every WGSL struct with naga and compares field names, order,
//! types, offsets and the total size, so the two sides cannot drift apart.

use super::shader_source::Shader;
use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};

/// Axes the N-d kernels accept after merging (the four `vec4<u32>` of an [`Axes`] field).
pub(crate) const MAX_KERNEL_RANK: usize = 16;

/// Up to [`MAX_KERNEL_RANK`] per-axis values as WGSL's `array<vec4<u32>, 4>`.
pub(crate) type Axes = [[u32; 4]; 4];

/// A kernel's uniform block: plain bytes whose layout matches the WGSL struct.
pub(crate) trait Uniform: Pod {
    /// The shader that declares the WGSL struct of this block.
    const SHADER: Shader;
    /// The WGSL struct's name (also the Rust name).
    const NAME: &'static str;
}

/// The WGSL spelling of a field type, for the layout test.
#[cfg(test)]
trait WgslType {
    const WGSL: &'static str;
}

#[cfg(test)]
impl WgslType for u32 {
    const WGSL: &'static str = "u32";
}

#[cfg(test)]
impl WgslType for f32 {
    const WGSL: &'static str = "f32";
}

#[cfg(test)]
impl WgslType for Axes {
    const WGSL: &'static str = "array<vec4<u32>, 4>";
}

/// `value` as a kernel's u32, failing when it does not fit (buffers hold at most 2^32
/// floats, so a length that does not fit is already an error).
pub(crate) fn word(what: &str, value: usize) -> Result<u32> {
    u32::try_from(value)
        .map_err(|_| Error::Gpu(format!("{what} = {value} does not fit the kernel's u32")))
}

/// `values` (at most [`MAX_KERNEL_RANK`]) as an [`Axes`] field; unused axes are 1, so a
/// shape's padding divides nothing away.
pub(crate) fn axes(what: &str, values: &[usize]) -> Result<Axes> {
    if values.len() > MAX_KERNEL_RANK {
        return Err(Error::Gpu(format!(
            "{what}: {} axes, the kernels take at most {MAX_KERNEL_RANK}",
            values.len()
        )));
    }
    let mut out = [[1u32; 4]; 4];
    for (i, &v) in values.iter().enumerate() {
        out[i / 4][i % 4] = word(what, v)?;
    }
    Ok(out)
}

/// One declared block's layout as the Rust compiler laid it out (for the test).
#[cfg(test)]
struct RustLayout {
    name: &'static str,
    shader: Shader,
    size: usize,
    /// (name, byte offset, byte size, WGSL type) per field, in declaration order.
    fields: Vec<(&'static str, usize, usize, &'static str)>,
}

/// Declares each block as a Pod struct with its [`Uniform`] impl, and lists them all for
/// the layout test.
macro_rules! uniforms {
    ($(
        $(#[doc = $doc:literal])*
        $name:ident in $shader:ident {
            $( $field:ident: $ty:ty ),* $(,)?
        }
    )*) => {
        $(
            $(#[doc = $doc])*
            #[repr(C)]
            #[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
            pub(crate) struct $name {
                $( pub $field: $ty, )*
            }

            impl Uniform for $name {
                const SHADER: Shader = Shader::$shader;
                const NAME: &'static str = stringify!($name);
            }
        )*

        /// Every declared block.
        #[cfg(test)]
        fn rust_layouts() -> Vec<RustLayout> {
            vec![$(
                RustLayout {
                    name: stringify!($name),
                    shader: Shader::$shader,
                    size: std::mem::size_of::<$name>(),
                    fields: vec![$((
                        stringify!($field),
                        std::mem::offset_of!($name, $field),
                        std::mem::size_of::<$ty>(),
                        <$ty as WgslType>::WGSL,
                    )),*],
                }
            ),*]
        }
    };
}

uniforms! {
    /// `unary_op`: `out[i] = unary(op, x[i], c)` for `i < len`.
    UnaryParams in Elementwise { len: u32, op: u32, c: f32, pad: u32 }
    /// `binary_dense`: operands and output all of `len` elements.
    DenseParams in Elementwise { len: u32, op: u32, pad0: u32, pad1: u32 }
    /// `binary_bcast`: the output's merged shape and both operands' element strides.
    BcastParams in Elementwise {
        len: u32, op: u32, rank: u32, pad: u32,
        shape: Axes, sa: Axes, sb: Axes,
    }
    /// `fill`: `len` copies of `value`.
    FillParams in Elementwise { len: u32, value: f32, pad0: u32, pad1: u32 }
    /// `reduce_rows` / `reduce_cols` of `[outer, len, inner]`, rows split in `segs`
    /// segments of `seg_len`.
    ReduceParams in Reduce {
        outer: u32, len: u32, inner: u32, op: u32,
        seg_len: u32, segs: u32, pad0: u32, pad1: u32,
    }
    /// `softmax_rows` of `[rows, cols]`.
    SoftmaxParams in Softmax { rows: u32, cols: u32, pad0: u32, pad1: u32 }
    /// `layer_norm_rows` of `[rows, cols]`.
    LayerNormParams in LayerNorm { rows: u32, cols: u32, eps: f32, pad: u32 }
    /// `matmul`: one launch of batches from `batch_base`, operands `a_stride` and
    /// `b_stride` elements apart.
    MatmulParams in Matmul {
        m: u32, n: u32, k: u32, batch_base: u32,
        a_stride: u32, b_stride: u32, pad0: u32, pad1: u32,
    }
    /// `gather`: a strided view of `rank` merged axes from element `offset`.
    GatherParams in Copy {
        len: u32, rank: u32, offset: u32, pad: u32,
        shape: Axes, strides: Axes,
    }
    /// `copy_block`: a [`BlockCopy`](crate::backend::ops::BlockCopy).
    BlockParams in Copy {
        rows: u32, cols: u32, src_offset: u32, src_stride: u32,
        dst_offset: u32, dst_stride: u32, pad0: u32, pad1: u32,
    }
    /// Every attention kernel: `bh` heads of `q_len` queries over `kv_len` keys, the
    /// first query at position `offset`; `rows` = bh * q_len; then the
    /// [`HeadRows`](crate::backend::fused::HeadRows) of q, k, v and the output.
    AttentionParams in Attention {
        bh: u32, q_len: u32, kv_len: u32, offset: u32,
        scale: f32, rows: u32, pad0: u32, pad1: u32,
        q_heads: u32, q_batch: u32, q_head: u32, q_row: u32, q_off: u32,
        k_heads: u32, k_batch: u32, k_head: u32, k_row: u32, k_off: u32,
        v_heads: u32, v_batch: u32, v_head: u32, v_row: u32, v_off: u32,
        o_heads: u32, o_batch: u32, o_head: u32, o_row: u32, o_off: u32,
    }
    /// `normals`: `len` values of the Philox stream (seed, offset) in 32-bit halves, from
    /// lane `skip` of block `first_block` on; `zero` must be 0 (the shader xors products
    /// with it to stop fma contraction).
    SampleParams in Sample {
        len: u32, seed_lo: u32, seed_hi: u32, off_lo: u32,
        off_hi: u32, zero: u32, first_block: u32, skip: u32,
    }
    /// Every eigh kernel: `batch` matrices of order `n`, `sweeps` per dispatch, rotation
    /// threshold `tol`.
    EighParams in Eigh {
        batch: u32, n: u32, sweeps: u32, pad0: u32,
        tol: f32, pad1: f32, pad2: f32, pad3: f32,
    }
    /// `adam_step` on `len` elements (`decoupled` = 1 for AdamW).
    AdamParams in Adam {
        len: u32, decoupled: u32, pad0: u32, pad1: u32,
        lr: f32, beta1: f32, beta2: f32, eps: f32,
        weight_decay: f32, bias_correction1: f32, bias_correction2: f32, pad2: f32,
    }
    /// `fma_peak`: `threads` threads of `rounds` rounds of `x = fma(x, a, b)`.
    FmaPeakParams in FmaPeak {
        threads: u32, rounds: u32, a: f32, b: f32,
    }
}

#[cfg(test)]
mod tests {
    //! naga, wgpu's own shader compiler (re-exported as `wgpu::naga`), reflects the WGSL
    //! side: it applies WGSL's real layout rules (alignment of vectors and arrays, struct
    //! rounding), where a hand-written parser of the struct text would have to restate
    //! them and could share a mistake with the Rust side.

    use super::*;
    use wgpu::naga;

    /// The text of `struct name { ... }` in `source`.
    fn struct_text<'a>(source: &'a str, name: &str) -> Option<&'a str> {
        let start = source.find(&format!("struct {name} {{"))?;
        let end = start + source[start..].find('}')?;
        Some(&source[start..=end])
    }

    /// The WGSL spelling of a naga type (the few kinds a uniform block uses).
    fn wgsl_name(module: &naga::Module, ty: naga::Handle<naga::Type>) -> String {
        use naga::{ArraySize, ScalarKind, TypeInner};
        let scalar = |s: naga::Scalar| match (s.kind, s.width) {
            (ScalarKind::Uint, 4) => "u32".to_string(),
            (ScalarKind::Sint, 4) => "i32".to_string(),
            (ScalarKind::Float, 4) => "f32".to_string(),
            other => format!("{other:?}"),
        };
        match &module.types[ty].inner {
            TypeInner::Scalar(s) => scalar(*s),
            TypeInner::Vector { size, scalar: s } => format!("vec{}<{}>", *size as u8, scalar(*s)),
            TypeInner::Array {
                base,
                size: ArraySize::Constant(n),
                ..
            } => format!("array<{}, {n}>", wgsl_name(module, *base)),
            other => format!("{other:?}"),
        }
    }

    /// (size, fields as in [`RustLayout`]) of WGSL struct `name` in `shader`.
    fn wgsl_layout(shader: Shader, name: &str) -> (usize, Vec<(String, usize, usize, String)>) {
        let source = shader.template();
        let text = struct_text(source, name)
            .unwrap_or_else(|| panic!("{}: no struct {name}", shader.file_name()));
        let module = naga::front::wgsl::parse_str(text)
            .unwrap_or_else(|e| panic!("{}: struct {name}: {e}", shader.file_name()));
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (handle, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("{name} not in naga's module"));
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{name} is not a struct");
        };
        assert_eq!(layouter[handle].size, *span);
        let fields = members
            .iter()
            .map(|m| {
                (
                    m.name.clone().unwrap_or_default(),
                    m.offset as usize,
                    layouter[m.ty].size as usize,
                    wgsl_name(&module, m.ty),
                )
            })
            .collect();
        (*span as usize, fields)
    }

    #[test]
    fn every_uniform_struct_matches_its_wgsl_layout() {
        let layouts = rust_layouts();
        assert!(layouts.len() >= 14, "blocks missing from the list");
        for rust in &layouts {
            let (size, fields) = wgsl_layout(rust.shader, rust.name);
            let want: Vec<(String, usize, usize, String)> = rust
                .fields
                .iter()
                .map(|&(n, o, s, t)| (n.to_string(), o, s, t.to_string()))
                .collect();
            assert_eq!(
                fields, want,
                "{}: fields (name, offset, size, type)",
                rust.name
            );
            assert_eq!(size, rust.size, "{}: struct size", rust.name);
            // Uniform blocks are bound in 16-byte units.
            assert_eq!(
                size % 16,
                0,
                "{}: size {size} not a multiple of 16",
                rust.name
            );
            // The block is what the shader binds as its uniform.
            let binds = |l: &str| {
                l.contains("var<uniform>") && l.trim_end().ends_with(&format!(": {};", rust.name))
            };
            assert!(
                rust.shader.template().lines().any(binds),
                "{}: no var<uniform> of type {}",
                rust.shader.file_name(),
                rust.name
            );
        }
    }

    #[test]
    fn every_wgsl_uniform_struct_has_a_rust_block() {
        let declared: Vec<(Shader, &str)> =
            rust_layouts().iter().map(|l| (l.shader, l.name)).collect();
        for &shader in Shader::ALL {
            for line in shader.template().lines() {
                let Some(rest) = line.split("var<uniform>").nth(1) else {
                    continue;
                };
                let ty = rest
                    .rsplit(':')
                    .next()
                    .map(|t| t.trim().trim_end_matches(';').trim())
                    .unwrap_or_default();
                assert!(
                    declared.contains(&(shader, ty)),
                    "{}: uniform struct {ty} has no Rust block in params.rs",
                    shader.file_name()
                );
            }
        }
    }

    #[test]
    fn axes_pad_with_ones_and_refuse_too_many() {
        let a = axes("shape", &[2, 3, 5, 7, 11]).unwrap();
        assert_eq!(a[0], [2, 3, 5, 7]);
        assert_eq!(a[1], [11, 1, 1, 1]);
        assert_eq!(a[3], [1, 1, 1, 1]);
        assert!(axes("shape", &[1; 17]).is_err());
        assert!(word("len", 1 << 33).is_err());
    }
}
