//! WGSL sources and their specialisation: constants prepended, `//#if` blocks selected.
//!
//! WGSL has no preprocessor, and override-sized workgroup arrays are not portable, so a
//! kernel variant (tile sizes, transposition, vec4 loads) is made by text: a header of
//! `const` declarations and a tiny line-based conditional (`//#if FLAG`, `//#else`,
//! `//#endif`, nestable) evaluated on boolean flags.

use crate::error::{Error, Result};

/// A kernel family: one WGSL file under `shaders/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Shader {
    /// Unary, broadcast binary and fill kernels.
    Elementwise,
    /// Axis reductions.
    Reduce,
    /// Row softmax and log-softmax.
    Softmax,
    /// Row layer normalisation.
    LayerNorm,
    /// Tiled batched matrix products.
    Matmul,
    /// Strided gathers and column concatenation.
    Copy,
    /// Fused causal attention, forward and backward.
    Attention,
    /// Philox normals and the reparameterisation.
    Sample,
    /// Batched Jacobi eigen-decomposition.
    Eigh,
    /// The fused Adam update.
    Adam,
}

impl Shader {
    /// The WGSL template text of this family.
    pub fn template(self) -> &'static str {
        match self {
            Shader::Elementwise => include_str!("../../../shaders/elementwise.wgsl"),
            Shader::Reduce => include_str!("../../../shaders/reduce.wgsl"),
            Shader::Softmax => include_str!("../../../shaders/softmax.wgsl"),
            Shader::LayerNorm => include_str!("../../../shaders/layer_norm.wgsl"),
            Shader::Matmul => include_str!("../../../shaders/matmul.wgsl"),
            Shader::Copy => include_str!("../../../shaders/copy.wgsl"),
            Shader::Attention => include_str!("../../../shaders/attention.wgsl"),
            Shader::Sample => include_str!("../../../shaders/sample.wgsl"),
            Shader::Eigh => include_str!("../../../shaders/eigh.wgsl"),
            Shader::Adam => include_str!("../../../shaders/adam.wgsl"),
        }
    }

    /// File name, for error messages.
    pub fn file_name(self) -> &'static str {
        match self {
            Shader::Elementwise => "elementwise.wgsl",
            Shader::Reduce => "reduce.wgsl",
            Shader::Softmax => "softmax.wgsl",
            Shader::LayerNorm => "layer_norm.wgsl",
            Shader::Matmul => "matmul.wgsl",
            Shader::Copy => "copy.wgsl",
            Shader::Attention => "attention.wgsl",
            Shader::Sample => "sample.wgsl",
            Shader::Eigh => "eigh.wgsl",
            Shader::Adam => "adam.wgsl",
        }
    }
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
