//! WGSL sources and their specialisation: constants prepended, `//#if` blocks selected.
//!
//! WGSL has no preprocessor, and override-sized workgroup arrays are not portable, so a
//! kernel variant (tile sizes, transposition, vec4 loads) is made by text: a header of
//! `const` declarations and a tiny line-based conditional (`//#if FLAG`, `//#else`,
//! `//#endif`, nestable) evaluated on boolean flags.

use crate::error::{Error, Result};

/// Declares [`Shader`] from one row per WGSL file, so each shader is named exactly once:
/// the variant, its file under `shaders/` (embedded with `include_str!`), the name used
/// in error messages and the generated WGSL prepended to it (`with` a function) all come
/// from that row.
macro_rules! shader_registry {
    ($( $(#[doc = $doc:literal])* $variant:ident => $file:literal $(with $prelude:path)?, )*) => {
        /// A kernel family: one WGSL file under `shaders/`.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum Shader {
            $( $(#[doc = $doc])* $variant, )*
        }

        impl Shader {
            /// Every shader, in registry order (the registry test walks it).
            #[cfg(test)]
            pub const ALL: &'static [Shader] = &[$(Shader::$variant),*];

            /// The WGSL template text of this family.
            pub fn template(self) -> &'static str {
                match self {
                    $( Shader::$variant => include_str!(concat!(
                        env!("CARGO_MANIFEST_DIR"),
                        "/shaders/",
                        $file
                    )), )*
                }
            }

            /// File name, for error messages.
            pub fn file_name(self) -> &'static str {
                match self {
                    $( Shader::$variant => $file, )*
                }
            }

            /// WGSL generated on the Rust side and prepended to the template.
            pub fn prelude(self) -> String {
                match self {
                    $( Shader::$variant => prelude_of!($($prelude)?), )*
                }
            }
        }
    };
}

/// The generated text of a registry row: its function's, or none.
macro_rules! prelude_of {
    () => {
        String::new()
    };
    ($prelude:path) => {
        $prelude()
    };
}

shader_registry! {
    /// Unary, broadcast binary and fill kernels (the op functions and switches are
    /// generated from the op table).
    Elementwise => "elementwise.wgsl" with super::op_wgsl::elementwise_prelude,
    /// Axis reductions (the fold of each op is generated from `ReduceOp`).
    Reduce => "reduce.wgsl" with super::op_wgsl::reduce_prelude,
    /// Row softmax and log-softmax.
    Softmax => "softmax.wgsl",
    /// Row layer normalisation, forward and backward.
    LayerNorm => "layer_norm.wgsl",
    /// Tiled batched matrix products.
    Matmul => "matmul.wgsl",
    /// Strided gathers and blocks written or added in place.
    Copy => "copy.wgsl",
    /// Fused causal attention, forward and backward.
    Attention => "attention.wgsl",
    /// Philox normals and the reparameterisation.
    Sample => "sample.wgsl",
    /// Batched Jacobi eigen-decomposition.
    Eigh => "eigh.wgsl",
    /// The fused Adam update.
    Adam => "adam.wgsl",
    /// A loop of independent FMAs: the adapter's measured fp32 throughput.
    FmaPeak => "fma_peak.wgsl",
}

/// Compile-time parameters of one kernel variant: `u32` constants and boolean flags.
///
/// Flags are both emitted as `const NAME: bool` and usable in `//#if NAME` lines.
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct Specialisation {
    /// `const NAME: u32 = value;` declarations.
    pub constants: Vec<(&'static str, u32)>,
    /// Boolean flags.
    pub flags: Vec<(&'static str, bool)>,
}

impl Specialisation {
    /// No constants, no flags.
    pub fn none() -> Self {
        Self::default()
    }

    /// Adds a `u32` constant.
    pub fn constant(mut self, name: &'static str, value: u32) -> Self {
        self.constants.push((name, value));
        self
    }

    /// Adds a boolean flag.
    pub fn flag(mut self, name: &'static str, value: bool) -> Self {
        self.flags.push((name, value));
        self
    }
}

/// The WGSL text of `shader` specialised by `spec`.
pub fn specialise(shader: Shader, spec: &Specialisation) -> Result<String> {
    let mut out = String::new();
    for (name, value) in &spec.constants {
        out.push_str(&format!("const {name}: u32 = {value}u;\n"));
    }
    for (name, value) in &spec.flags {
        out.push_str(&format!("const {name}: bool = {value};\n"));
    }
    out.push_str(&shader.prelude());
    // Stack of (this block is taken, the enclosing blocks are all taken).
    let mut stack: Vec<(bool, bool)> = Vec::new();
    let active = |stack: &[(bool, bool)]| stack.last().is_none_or(|&(taken, outer)| taken && outer);
    for (line_no, line) in shader.template().lines().enumerate() {
        let trimmed = line.trim_start();
        let bad =
            |reason: &str| Error::Gpu(format!("{}:{}: {reason}", shader.file_name(), line_no + 1));
        if let Some(rest) = trimmed.strip_prefix("//#if ") {
            let name = rest.trim();
            let value = spec
                .flags
                .iter()
                .find(|(n, _)| *n == name)
                .map(|&(_, v)| v)
                .ok_or_else(|| bad(&format!("flag {name} is not set by the launcher")))?;
            let outer = active(&stack);
            stack.push((value, outer));
        } else if trimmed.starts_with("//#else") {
            let top = stack
                .last_mut()
                .ok_or_else(|| bad("//#else without //#if"))?;
            top.0 = !top.0;
        } else if trimmed.starts_with("//#endif") {
            stack.pop().ok_or_else(|| bad("//#endif without //#if"))?;
        } else if active(&stack) {
            out.push_str(line);
            out.push('\n');
        }
    }
    if !stack.is_empty() {
        return Err(Error::Gpu(format!(
            "{}: unterminated //#if",
            shader.file_name()
        )));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::Shader;

    #[test]
    fn every_wgsl_file_is_registered_once() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders");
        let mut on_disk: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".wgsl"))
            .collect();
        on_disk.sort();
        let mut registered: Vec<String> = Shader::ALL
            .iter()
            .map(|s| s.file_name().to_owned())
            .collect();
        registered.sort();
        assert_eq!(registered, on_disk);
        for s in Shader::ALL {
            assert!(s.template().contains("@compute"), "{s:?}: no entry point");
        }
    }
}
