//! Pinned output bits of every CPU element-wise op on fixed inputs, through every layout
//! path of the kernels (dense, the three row forms of a broadcast, the strided walk; small
//! and above the parallel threshold).
//!
//! The CPU backend is the default device, so a refactor of the element-wise code must not
//! move a single bit of its results. Each (op, path) is hashed (FNV-1a over the f32 bits,
//! every NaN counted as one value: NaN payloads and signs are not part of the contract)
//! and compared with the hash recorded when the test was written. An intended change of
//! results updates the table in the same commit and says why.

use super::CpuStorage;
use crate::backend::ops::{BinaryOp, BroadcastLayout, UnaryOp};
use crate::rng::Rng;

/// FNV-1a of the values' bits, NaNs canonicalised.
fn hash(values: &[f32]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        let bits = if v.is_nan() { 0x7fc0_0000 } else { v.to_bits() };
        for byte in bits.to_le_bytes() {
            h ^= byte as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// `n` inputs: seeded uniforms over [-12, 12] led by the values where ops have edges.
fn inputs(n: usize, seed: u64) -> Vec<f32> {
    let special = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.5,
        -0.5,
        1e-8,
        -1e-8,
        1e-30,
        80.0,
        -80.0,
        90.0,
        -90.0,
        1e30,
        -1e30,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        f32::MIN_POSITIVE,
        f32::MAX,
    ];
    let mut rng = Rng::new(seed);
    special
        .iter()
        .copied()
        .chain((0..).map(|_| rng.range(-12.0, 12.0) as f32))
        .take(n)
        .collect()
}

/// The unary ops that existed when the bits were pinned, with the parameters pinned.
fn unary_ops() -> Vec<(&'static str, UnaryOp)> {
    vec![
        ("neg", UnaryOp::Neg),
        ("exp", UnaryOp::Exp),
        ("log", UnaryOp::Log),
        ("sqrt", UnaryOp::Sqrt),
        ("tanh", UnaryOp::Tanh),
        ("sigmoid", UnaryOp::Sigmoid),
        ("relu", UnaryOp::Relu),
        ("gelu", UnaryOp::Gelu),
        ("gelu_grad", UnaryOp::GeluGrad),
        ("step", UnaryOp::Step),
        ("recip", UnaryOp::Recip),
        ("square", UnaryOp::Square),
        ("abs", UnaryOp::Abs),
        ("sign", UnaryOp::Sign),
        ("powf 2.5", UnaryOp::Powf(2.5)),
        ("powf -3", UnaryOp::Powf(-3.0)),
        ("add_scalar 1.75", UnaryOp::AddScalar(1.75)),
        ("mul_scalar -0.5", UnaryOp::MulScalar(-0.5)),
    ]
}

/// The binary ops that existed when the bits were pinned.
fn binary_ops() -> Vec<(&'static str, BinaryOp)> {
    vec![
        ("add", BinaryOp::Add),
        ("sub", BinaryOp::Sub),
        ("mul", BinaryOp::Mul),
        ("div", BinaryOp::Div),
        ("maximum", BinaryOp::Maximum),
        ("minimum", BinaryOp::Minimum),
        ("eq", BinaryOp::Eq),
        ("gelu_backward", BinaryOp::GeluBackward),
    ]
}

/// Layouts of `[k, m]` outputs reaching each path of `CpuStorage::binary`: (name, layout,
/// lhs length, rhs length).
fn binary_layouts(k: usize, m: usize) -> Vec<(&'static str, BroadcastLayout, usize, usize)> {
    let layout = |lhs: [usize; 2], rhs: [usize; 2]| BroadcastLayout {
        out_shape: vec![k, m],
        lhs_strides: lhs.to_vec(),
        rhs_strides: rhs.to_vec(),
    };
    vec![
        ("dense", layout([m, 1], [m, 1]), k * m, k * m),
        // A row repeated down the lhs: both rows contiguous.
        ("rows", layout([0, 1], [m, 1]), m, k * m),
        // A column broadcast along each row: one rhs value per row.
        ("rhs column", layout([m, 1], [1, 0]), k * m, k),
        ("lhs column", layout([1, 0], [m, 1]), k, k * m),
        // The rhs read transposed: no contiguous axis.
        ("strided", layout([m, 1], [1, k]), k * m, k * m),
    ]
}

/// Every (label, hash) of the current code.
fn current() -> Vec<(String, u64)> {
    let mut out = Vec::new();
    for n in [37usize, 70_001] {
        let x = CpuStorage::from_vec(inputs(n, 1));
        for (name, op) in unary_ops() {
            out.push((format!("{name} [{n}]"), hash(x.unary(op).as_slice())));
        }
    }
    for (k, m) in [(7usize, 13usize), (64, 1031)] {
        for (path, layout, na, nb) in binary_layouts(k, m) {
            let a = inputs(na, 2);
            let mut b = inputs(nb, 3);
            // Shared values at the same flat positions, so Eq, maximum and minimum meet
            // ties (the leading specials already coincide).
            for i in (0..na.min(nb)).step_by(5) {
                b[i] = a[i];
            }
            let (a, b) = (CpuStorage::from_vec(a), CpuStorage::from_vec(b));
            for (name, op) in binary_ops() {
                let got = a.binary(&b, op, &layout);
                out.push((format!("{name} {path} [{k}, {m}]"), hash(got.as_slice())));
            }
        }
    }
    out
}

/// The hashes recorded before the op table replaced the hand-written kernels.
///
/// One intended change since: gelu_backward off the dense and row paths (a column
/// broadcast or a strided operand) evaluated gelu' in the libm tanh form of the old
/// scalar reference, while its dense paths used the vectorised form; every path now
/// evaluates the table's one definition (the vectorised form). GELU's backward always
/// has same-shaped operands, so models never took those paths.
const PINNED: &[(&str, u64)] = &[
    ("neg [37]", 0x470e68a90ef663ed),
    ("exp [37]", 0xce8a75d72f0c9801),
    ("log [37]", 0x66005ac3dfa93fad),
    ("sqrt [37]", 0x8680b077ffeb62f8),
    ("tanh [37]", 0x8d165a000f96611c),
    ("sigmoid [37]", 0x7e0649a7c973fd60),
    ("relu [37]", 0x0e319d9d45b6a4c1),
    ("gelu [37]", 0x7b3742f754d1ef67),
    ("gelu_grad [37]", 0xf1c382e82daa9c2e),
    ("step [37]", 0xea8e318900659c95),
    ("recip [37]", 0xd7dc35df70684bc9),
    ("square [37]", 0x764ef1ce06964073),
    ("abs [37]", 0xf3404d7921fb426d),
    ("sign [37]", 0x8d477ba95f024695),
    ("powf 2.5 [37]", 0x398119ce2e4ab076),
    ("powf -3 [37]", 0xdfcbacd4050373f7),
    ("add_scalar 1.75 [37]", 0x9527047e5e3f2341),
    ("mul_scalar -0.5 [37]", 0x5a4f9a6da63c019b),
    ("neg [70001]", 0x3974e7cb65e0d651),
    ("exp [70001]", 0xdd1a3c88f817a08e),
    ("log [70001]", 0xb77268cf91e52539),
    ("sqrt [70001]", 0xd0137bead338a02f),
    ("tanh [70001]", 0x9c140e8ae8da446e),
    ("sigmoid [70001]", 0x676cb04a650a66b3),
    ("relu [70001]", 0x360400e673d94290),
    ("gelu [70001]", 0xdbd7b9dfa1bded67),
    ("gelu_grad [70001]", 0xa3b28b8589799cf6),
    ("step [70001]", 0x1f4caa741b0a6e78),
    ("recip [70001]", 0x0c4f4217615ad3c2),
    ("square [70001]", 0x1671801bb7b8bfbe),
    ("abs [70001]", 0x0fb5d02e6ae14751),
    ("sign [70001]", 0x889498819a651bf5),
    ("powf 2.5 [70001]", 0x0cccdb11a6d973d4),
    ("powf -3 [70001]", 0xae5cb5e63235885b),
    ("add_scalar 1.75 [70001]", 0x1eaa9ad31d035fc6),
    ("mul_scalar -0.5 [70001]", 0x86313185d7886564),
    ("add dense [7, 13]", 0xbf0ce9fcc1663907),
    ("sub dense [7, 13]", 0x5fe8473ccae39c70),
    ("mul dense [7, 13]", 0xb46ced83e8e6f4ad),
    ("div dense [7, 13]", 0x98ab8d8cf6473929),
    ("maximum dense [7, 13]", 0x8f1f916def952805),
    ("minimum dense [7, 13]", 0x1fccec8d078df108),
    ("eq dense [7, 13]", 0xf54e6868d7d5a9b5),
    ("gelu_backward dense [7, 13]", 0xcec590bcfc7fd3d9),
    ("add rows [7, 13]", 0x235fc014874901f0),
    ("sub rows [7, 13]", 0x46cc178ca1a3b984),
    ("mul rows [7, 13]", 0x0cd03ee57deae7d8),
    ("div rows [7, 13]", 0x4b71df7bcaa1e2d1),
    ("maximum rows [7, 13]", 0x8db173a628ad9e85),
    ("minimum rows [7, 13]", 0xb29c8983440aea83),
    ("eq rows [7, 13]", 0xb81a296b67b57638),
    ("gelu_backward rows [7, 13]", 0x8bc840515053df08),
    ("add rhs column [7, 13]", 0xef9ea4352ff694f8),
    ("sub rhs column [7, 13]", 0xdcb6f287791d596e),
    ("mul rhs column [7, 13]", 0xbe6f483876e64ebe),
    ("div rhs column [7, 13]", 0xcf52e15311fe330c),
    ("maximum rhs column [7, 13]", 0x047466830df14a49),
    ("minimum rhs column [7, 13]", 0x60f5bbc0dd1881d5),
    ("eq rhs column [7, 13]", 0xb9fc3320b6a032c5),
    // Changed by the op table: was the libm tanh form (see PINNED).
    ("gelu_backward rhs column [7, 13]", 0x367868f7cbed0da0),
    ("add lhs column [7, 13]", 0xdd075606f9aadf1c),
    ("sub lhs column [7, 13]", 0xf0d1eec146728cf4),
    ("mul lhs column [7, 13]", 0x4a04c2742a5dc162),
    ("div lhs column [7, 13]", 0x8edbeeea6f90ba53),
    ("maximum lhs column [7, 13]", 0xc603053f15c48171),
    ("minimum lhs column [7, 13]", 0xe9df54d110115cc3),
    ("eq lhs column [7, 13]", 0xb9fc3320b6a032c5),
    // Changed by the op table: was the libm tanh form (see PINNED).
    ("gelu_backward lhs column [7, 13]", 0x2acda55de6a4bdcc),
    ("add strided [7, 13]", 0x7e3188620f26303e),
    ("sub strided [7, 13]", 0x74b2140cb713e488),
    ("mul strided [7, 13]", 0xa0dcf930067301ec),
    ("div strided [7, 13]", 0x1816713f573b1491),
    ("maximum strided [7, 13]", 0x975598eabef49458),
    ("minimum strided [7, 13]", 0x14bbb2aa314eab3f),
    ("eq strided [7, 13]", 0x892a27d5f4b5fc08),
    // Changed by the op table: was the libm tanh form (see PINNED).
    ("gelu_backward strided [7, 13]", 0xed4df4885186d268),
    ("add dense [64, 1031]", 0xbb682babd01e9fdf),
    ("sub dense [64, 1031]", 0xd1ce1cc4e6a0f0b4),
    ("mul dense [64, 1031]", 0xa7362c1029a59381),
    ("div dense [64, 1031]", 0xa608ef01ca75d21a),
    ("maximum dense [64, 1031]", 0x8370d90caf320de3),
    ("minimum dense [64, 1031]", 0x61c20b9d8ebc26b9),
    ("eq dense [64, 1031]", 0x01dcbaaa15308f75),
    ("gelu_backward dense [64, 1031]", 0xdef6a882a3940741),
    ("add rows [64, 1031]", 0xa151118e1a7b0e64),
    ("sub rows [64, 1031]", 0x838333698b141afd),
    ("mul rows [64, 1031]", 0x5800f708ea23f34c),
    ("div rows [64, 1031]", 0x64b787858e86720c),
    ("maximum rows [64, 1031]", 0x8ed3f18fb49aeadd),
    ("minimum rows [64, 1031]", 0xa3f86a47902f7a35),
    ("eq rows [64, 1031]", 0x2407d000fb821de5),
    ("gelu_backward rows [64, 1031]", 0x96ec10ed796876b8),
    ("add rhs column [64, 1031]", 0x3d37832eb8587c85),
    ("sub rhs column [64, 1031]", 0x73c0c95cf9ea143c),
    ("mul rhs column [64, 1031]", 0xe818b6079d9e1695),
    ("div rhs column [64, 1031]", 0x5f5f4dcf38a57c1e),
    ("maximum rhs column [64, 1031]", 0x9c1ac72218eddc97),
    ("minimum rhs column [64, 1031]", 0x784e285ba12986fa),
    ("eq rhs column [64, 1031]", 0xa5a7e6bd927c98d5),
    // Changed by the op table: was the libm tanh form (see PINNED).
    ("gelu_backward rhs column [64, 1031]", 0x0bd9a458c07ceb67),
    ("add lhs column [64, 1031]", 0x79f69160a2b57575),
    ("sub lhs column [64, 1031]", 0x7ce535e5687b86d5),
    ("mul lhs column [64, 1031]", 0x45a5d64b06097bee),
    ("div lhs column [64, 1031]", 0x49f1b274d8bf017f),
    ("maximum lhs column [64, 1031]", 0xa32405fbb5bf3754),
    ("minimum lhs column [64, 1031]", 0x06e54dcb963de294),
    ("eq lhs column [64, 1031]", 0xa5a7e6bd927c98d5),
    // Changed by the op table: was the libm tanh form (see PINNED).
    ("gelu_backward lhs column [64, 1031]", 0x2d2f251ef0402295),
    ("add strided [64, 1031]", 0x0ff859558a9a93ae),
    ("sub strided [64, 1031]", 0x225d24a380efdf13),
    ("mul strided [64, 1031]", 0x9ed0f69b362088d7),
    ("div strided [64, 1031]", 0x12b0c771233fce76),
    ("maximum strided [64, 1031]", 0xa1302621a6e5f6f1),
    ("minimum strided [64, 1031]", 0x7602e14437bdfc6f),
    ("eq strided [64, 1031]", 0x2c8e6ab79f960218),
    // Changed by the op table: was the libm tanh form (see PINNED).
    ("gelu_backward strided [64, 1031]", 0x46aa56c5664d7dc4),
];

/// Every unary kernel gives, element for element, the bits of the op's scalar definition.
#[test]
fn every_unary_kernel_computes_the_scalar_definition() {
    let x = inputs(70_001, 6);
    let cx = CpuStorage::from_vec(x.clone());
    for &op in UnaryOp::ALL {
        let got = cx.unary(op);
        for (i, (g, &xi)) in got.as_slice().iter().zip(&x).enumerate() {
            let want = op.eval(xi);
            assert!(
                g.to_bits() == want.to_bits() || (g.is_nan() && want.is_nan()),
                "{op:?} element {i} (x = {xi}): {g} vs {want}"
            );
        }
    }
}

/// Every binary layout path gives, element for element, the bits of the op's scalar
/// definition at the broadcast operands.
#[test]
fn every_binary_path_computes_the_scalar_definition() {
    for (k, m) in [(7usize, 13usize), (64, 1031)] {
        for (path, layout, na, nb) in binary_layouts(k, m) {
            let (a, b) = (inputs(na, 4), inputs(nb, 5));
            let (ca, cb) = (
                CpuStorage::from_vec(a.clone()),
                CpuStorage::from_vec(b.clone()),
            );
            for &op in BinaryOp::ALL {
                let got = ca.binary(&cb, op, &layout);
                for (i, g) in got.as_slice().iter().enumerate() {
                    let (r, c) = (i / m, i % m);
                    let ia = r * layout.lhs_strides[0] + c * layout.lhs_strides[1];
                    let ib = r * layout.rhs_strides[0] + c * layout.rhs_strides[1];
                    let want = op.eval(a[ia], b[ib]);
                    assert!(
                        g.to_bits() == want.to_bits() || (g.is_nan() && want.is_nan()),
                        "{op:?} {path} [{k}, {m}] element {i}: {g} vs {want}"
                    );
                }
            }
        }
    }
}

#[test]
fn cpu_elementwise_results_keep_their_bits() {
    let now = current();
    let report: String = now
        .iter()
        .map(|(label, h)| format!("    (\"{label}\", 0x{h:016x}),\n"))
        .collect();
    assert_eq!(
        now.len(),
        PINNED.len(),
        "pinned table out of date; current hashes:\n{report}"
    );
    let changed: Vec<String> = now
        .iter()
        .zip(PINNED)
        .filter(|((label, h), (pl, ph))| label != pl || h != ph)
        .map(|((label, h), (_, ph))| format!("{label}: 0x{h:016x}, pinned 0x{ph:016x}"))
        .collect();
    assert!(
        changed.is_empty(),
        "CPU element-wise bits changed:\n{}\ncurrent hashes:\n{report}",
        changed.join("\n")
    );
}
