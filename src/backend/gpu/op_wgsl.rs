//! The WGSL generated from the op table: one function per element-wise op and the
//! switches on the op codes, prepended to `shaders/elementwise.wgsl`; and the reductions'
//! start values and fold steps from [`ReduceOp`], prepended to `shaders/reduce.wgsl`.
//!
//! The case labels are the ops' [`UnaryOp::code`] / [`BinaryOp::code`] and the bodies
//! their table snippets, so the shader has a case for every op the launcher can send and
//! the codes cannot drift from the Rust side. The GELU constants come from the Rust ones.

use crate::backend::ops::{BinaryOp, ReduceOp, UnaryOp, GELU_CUBIC, GELU_SQRT_2_OVER_PI};
use std::fmt::Write;

/// An f32 as a WGSL f32 literal that parses back to the same value (Rust's shortest
/// round-trip form, with the `f` suffix so no conversion from an abstract float rounds
/// twice).
fn wgsl_f32(x: f32) -> String {
    format!("{x:?}f")
}

/// `body` re-indented by four spaces per line, blank lines dropped.
fn indent(body: &str) -> String {
    body.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|l| format!("    {l}\n"))
        .collect()
}

/// The op functions and switches that `shaders/elementwise.wgsl` calls.
pub(crate) fn elementwise_prelude() -> String {
    let mut s = String::new();
    // Writing to a String cannot fail; the results are ignored for that reason.
    let _ = writeln!(s, "// Generated from src/backend/op_table.rs.");
    let _ = writeln!(s, "const GELU_A: f32 = {};", wgsl_f32(GELU_SQRT_2_OVER_PI));
    let _ = writeln!(s, "const GELU_B: f32 = {};", wgsl_f32(GELU_CUBIC));
    for op in UnaryOp::ALL {
        let _ = write!(
            s,
            "fn unary_{}(x: f32, c: f32) -> f32 {{\n{}}}\n",
            op.name(),
            indent(op.wgsl())
        );
    }
    for op in BinaryOp::ALL {
        let _ = write!(
            s,
            "fn binary_{}(a: f32, b: f32) -> f32 {{\n{}}}\n",
            op.name(),
            indent(op.wgsl())
        );
    }
    // WGSL needs a default; no code the launcher sends reaches it.
    s.push_str("fn unary(op: u32, x: f32, c: f32) -> f32 {\n    switch op {\n");
    for op in UnaryOp::ALL {
        let _ = writeln!(
            s,
            "        case {}u: {{ return unary_{}(x, c); }}",
            op.code(),
            op.name()
        );
    }
    s.push_str("        default: { return nan_f32(); }\n    }\n}\n");
    s.push_str("fn binary(op: u32, a: f32, b: f32) -> f32 {\n    switch op {\n");
    for op in BinaryOp::ALL {
        let _ = writeln!(
            s,
            "        case {}u: {{ return binary_{}(a, b); }}",
            op.code(),
            op.name()
        );
    }
    s.push_str("        default: { return nan_f32(); }\n    }\n}\n");
    s
}

/// `init(op)` and `combine(op, acc, x)`, which `shaders/reduce.wgsl` folds with, switched
/// on [`ReduceOp::code`].
pub(crate) fn reduce_prelude() -> String {
    let mut s = String::new();
    let _ = writeln!(s, "// Generated from ReduceOp in src/backend/ops.rs.");
    s.push_str(
        "fn is_nan(x: f32) -> bool { return (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u; }\n",
    );
    // WGSL needs a default; no code the launcher sends reaches it (NaN makes it loud).
    s.push_str("fn init(op: u32) -> f32 {\n    switch op {\n");
    for op in ReduceOp::ALL {
        let _ = writeln!(
            s,
            "        case {}u: {{ return {}; }}",
            op.code(),
            op.wgsl_init()
        );
    }
    s.push_str("        default: { return bitcast<f32>(0x7fc00000u); }\n    }\n}\n");
    s.push_str("fn combine(op: u32, acc: f32, x: f32) -> f32 {\n    switch op {\n");
    for op in ReduceOp::ALL {
        let _ = writeln!(
            s,
            "        case {}u: {{ return {}; }}",
            op.code(),
            op.wgsl_combine()
        );
    }
    s.push_str("        default: { return bitcast<f32>(0x7fc00000u); }\n    }\n}\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::gpu::shader_source::{specialise, Shader, Specialisation};
    use wgpu::naga;

    #[test]
    fn codes_are_distinct_and_dense() {
        let unary: Vec<u32> = UnaryOp::ALL.iter().map(|op| op.code()).collect();
        assert_eq!(unary, (0..UnaryOp::ALL.len() as u32).collect::<Vec<_>>());
        let binary: Vec<u32> = BinaryOp::ALL.iter().map(|op| op.code()).collect();
        assert_eq!(binary, (0..BinaryOp::ALL.len() as u32).collect::<Vec<_>>());
    }

    #[test]
    fn gelu_constants_round_trip() {
        for x in [GELU_SQRT_2_OVER_PI, GELU_CUBIC, 1e-7, 0.1, 3.0] {
            let text = wgsl_f32(x);
            let back: f32 = text.trim_end_matches('f').parse().unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{text}");
        }
    }

    /// Every kernel of elementwise.wgsl, with the generated functions, passes naga's
    /// parser and validator (the checks wgpu runs at pipeline creation), without a GPU.
    #[test]
    fn every_elementwise_kernel_validates() {
        let flags = ["UNARY", "BINARY_DENSE", "BINARY_BCAST", "FILL"];
        for on in flags {
            let mut spec = Specialisation::none();
            for f in flags {
                spec = spec.flag(f, f == on);
            }
            let source = specialise(Shader::Elementwise, &spec).unwrap();
            let module = naga::front::wgsl::parse_str(&source)
                .unwrap_or_else(|e| panic!("{on}: {}", e.emit_to_string(&source)));
            naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&module)
            .unwrap_or_else(|e| panic!("{on}: {e:?}"));
        }
        let prelude = elementwise_prelude();
        for op in UnaryOp::ALL {
            let case = format!(
                "case {}u: {{ return unary_{}(x, c); }}",
                op.code(),
                op.name()
            );
            assert!(prelude.contains(&case), "no case for {op:?}");
        }
        for op in BinaryOp::ALL {
            let case = format!(
                "case {}u: {{ return binary_{}(a, b); }}",
                op.code(),
                op.name()
            );
            assert!(prelude.contains(&case), "no case for {op:?}");
        }
    }

    /// Every reduce kernel, with the generated fold, validates, and has a case per op.
    #[test]
    fn every_reduce_kernel_validates_with_a_case_per_op() {
        let source_of = |rows: bool| {
            let spec = Specialisation::none()
                .flag("ROWS", rows)
                .flag("COLS", !rows);
            specialise(Shader::Reduce, &spec).unwrap()
        };
        for rows in [true, false] {
            let source = source_of(rows);
            let module = naga::front::wgsl::parse_str(&source)
                .unwrap_or_else(|e| panic!("rows {rows}: {}", e.emit_to_string(&source)));
            naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&module)
            .unwrap_or_else(|e| panic!("rows {rows}: {e:?}"));
        }
        let prelude = reduce_prelude();
        for (i, op) in ReduceOp::ALL.into_iter().enumerate() {
            assert_eq!(op.code() as usize, i);
            for body in [op.wgsl_init(), op.wgsl_combine()] {
                let case = format!("case {}u: {{ return {body}; }}", op.code());
                assert!(prelude.contains(&case), "no case for {op:?}");
            }
        }
    }
}
