//! Reverse-mode autograd: the recorded ops and their backward rules. The element-wise
//! rules are declared in the op table (`backend/op_table.rs`) and expanded here.
//!
//! Backward rules are written in tensor ops, so they run on the device of the forward
//! pass. They run under [`no_grad`]: gradients are values, not graphs.

use super::{no_grad, Tensor, TensorId};
use crate::backend::{AttentionSpec, SampleSpec};
use crate::backend::{BinaryOp, ReduceOp, UnaryOp};
use crate::error::{Error, Result};
use std::collections::{HashMap, HashSet};

/// How a tensor was computed: the op and the inputs its backward needs.
#[derive(Clone)]
pub(crate) enum Op {
    Unary(Tensor, UnaryOp),
    Binary(Tensor, Tensor, BinaryOp),
    /// Reduction of `axis`, kept as size 1.
    Reduce {
        input: Tensor,
        op: ReduceOp,
        axis: usize,
    },
    Matmul {
        lhs: Tensor,
        rhs: Tensor,
        lhs_transposed: bool,
        rhs_transposed: bool,
    },
    /// `x @ weight + bias` (rows), 2-D.
    MatmulBias {
        x: Tensor,
        weight: Tensor,
        bias: Tensor,
    },
    Reshape(Tensor),
    Transpose(Tensor, usize, usize),
    Narrow {
        input: Tensor,
        axis: usize,
        start: usize,
    },
    Cat {
        inputs: Vec<Tensor>,
        axis: usize,
    },
    BroadcastTo(Tensor),
    Softmax(Tensor),
    LogSoftmax(Tensor),
    LayerNorm {
        input: Tensor,
        weight: Tensor,
        bias: Tensor,
        eps: f32,
    },
    /// Fused causal attention; `lse` is the saved per-row log-sum-exp.
    Attention {
        q: Tensor,
        k: Tensor,
        v: Tensor,
        lse: Tensor,
        spec: AttentionSpec,
    },
    /// Fused causal self-attention over a packed projection `qkv` (CPU only).
    AttentionPacked {
        qkv: Tensor,
        lse: Tensor,
        heads: usize,
        spec: AttentionSpec,
    },
    /// `mu + exp(0.5 logvar) eps`, eps regenerated from `sample` in backward.
    Reparameterize {
        mu: Tensor,
        logvar: Tensor,
        sample: SampleSpec,
    },
    /// Eigenvalues of `a`; `vectors` are the (unrecorded) eigenvectors.
    EighValues {
        a: Tensor,
        vectors: Tensor,
    },
    /// Eigenvectors of `a`; `values` are the (unrecorded) eigenvalues.
    EighVectors {
        a: Tensor,
        values: Tensor,
    },
}

impl Op {
    fn inputs(&self) -> Vec<&Tensor> {
        match self {
            Op::Unary(x, _)
            | Op::Reshape(x)
            | Op::Transpose(x, _, _)
            | Op::BroadcastTo(x)
            | Op::Softmax(x)
            | Op::LogSoftmax(x) => vec![x],
            Op::Reduce { input, .. } | Op::Narrow { input, .. } => vec![input],
            Op::Binary(a, b, _) => vec![a, b],
            Op::Matmul { lhs, rhs, .. } => vec![lhs, rhs],
            Op::MatmulBias { x, weight, bias } => vec![x, weight, bias],
            Op::Cat { inputs, .. } => inputs.iter().collect(),
            Op::LayerNorm {
                input,
                weight,
                bias,
                ..
            } => vec![input, weight, bias],
            Op::Attention { q, k, v, .. } => vec![q, k, v],
            Op::AttentionPacked { qkv, .. } => vec![qkv],
            Op::Reparameterize { mu, logvar, .. } => vec![mu, logvar],
            Op::EighValues { a, .. } | Op::EighVectors { a, .. } => vec![a],
        }
    }
}

/// Gradients of one backward pass, by tensor.
#[derive(Default)]
pub struct Grads {
    map: HashMap<TensorId, Tensor>,
}

impl Grads {
    /// The gradient of the loss with respect to `t`, if `t` is a var the loss depends on.
    pub fn get(&self, t: &Tensor) -> Option<&Tensor> {
        self.map.get(&t.id())
    }

    /// Removes and returns the gradient of `t`.
    pub fn remove(&mut self, t: &Tensor) -> Option<Tensor> {
        self.map.remove(&t.id())
    }

    /// Sets (or replaces) the gradient of `t` (used by gradient clipping).
    pub fn insert(&mut self, t: &Tensor, grad: Tensor) {
        self.map.insert(t.id(), grad);
    }

    /// Number of gradients held.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    /// Whether no gradient is held.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

impl Tensor {
    /// Back-propagates from this tensor (seeded with ones) to every var it depends on.
    pub fn backward(&self) -> Result<Grads> {
        if !self.tracks_grad() {
            return Err(Error::invalid(
                "backward",
                format!(
                    "tensor {:?} does not depend on any var (made with Tensor::var)",
                    self.shape()
                ),
            ));
        }
        no_grad(|| {
            let order = topological_order(self);
            let mut pending: HashMap<TensorId, Tensor> = HashMap::new();
            pending.insert(self.id(), self.ones_like()?);
            let mut grads = Grads::default();
            for node in order.iter().rev() {
                let Some(g) = pending.remove(&node.id()) else {
                    continue;
                };
                match node.op() {
                    None => {
                        if node.is_var() {
                            grads.map.insert(node.id(), g);
                        }
                    }
                    Some(op) => {
                        for (input, grad) in input_grads(node, op, &g, &mut pending)? {
                            if !input.tracks_grad() {
                                continue;
                            }
                            let sum = match pending.remove(&input.id()) {
                                Some(prev) => prev.accumulate(&grad)?,
                                None => grad,
                            };
                            pending.insert(input.id(), sum);
                        }
                    }
                }
            }
            Ok(grads)
        })
    }
}

/// Nodes reachable from `root` through grad-tracking inputs, inputs before users.
fn topological_order(root: &Tensor) -> Vec<Tensor> {
    // Iterative DFS: recorded graphs of long sequence models are deep enough to overflow
    // the stack with recursion.
    let mut order = Vec::new();
    let mut seen: HashSet<TensorId> = HashSet::new();
    let mut stack: Vec<(Tensor, bool)> = vec![(root.clone(), false)];
    while let Some((node, expanded)) = stack.pop() {
        if expanded {
            order.push(node);
            continue;
        }
        if !seen.insert(node.id()) {
            continue;
        }
        stack.push((node.clone(), true));
        if let Some(op) = node.op() {
            for input in op.inputs() {
                if input.tracks_grad() && !seen.contains(&input.id()) {
                    stack.push((input.clone(), false));
                }
            }
        }
    }
    order
}

/// The gradient flowing to each input of `node` = op(inputs), given d loss / d node = `g`.
///
/// A linear layer's weight gradient is the exception that takes its input's running sum
/// out of `pending` and returns the sum with its own term added (gemm accumulates the
/// product onto it in place): a weight used twice in a step (an encoder on its own batch
/// and in a cycle) then costs no product-sized temporary and no separate add.
fn input_grads(
    node: &Tensor,
    op: &Op,
    g: &Tensor,
    pending: &mut HashMap<TensorId, Tensor>,
) -> Result<Vec<(Tensor, Tensor)>> {
    Ok(match op {
        Op::Unary(x, u) => vec![(x.clone(), unary_grad(*u, g, x, node)?)],
        Op::Binary(a, b, bop) => {
            let need = Need {
                lhs: a.tracks_grad(),
                rhs: b.tracks_grad(),
            };
            let (da, db) = binary_grad(*bop, g, a, b, node, need)?;
            // Only inputs that track a gradient get one (the rules skip the rest).
            let mut out = Vec::with_capacity(2);
            if let (true, Some(da)) = (need.lhs, da) {
                out.push((a.clone(), da.sum_to_shape(a.shape())?));
            }
            if let (true, Some(db)) = (need.rhs, db) {
                out.push((b.clone(), db.sum_to_shape(b.shape())?));
            }
            out
        }
        Op::Reduce {
            input,
            op: rop,
            axis,
        } => {
            let dx = match rop {
                ReduceOp::Sum => g.broadcast_to(input.shape())?,
                ReduceOp::Max | ReduceOp::Min => {
                    let mask = input.eq_mask(node)?;
                    let count = mask.sum(*axis, true)?;
                    mask.mul(&g.div(&count)?)?
                }
            };
            vec![(input.clone(), dx)]
        }
        Op::Matmul {
            lhs,
            rhs,
            lhs_transposed: ta,
            rhs_transposed: tb,
        } => {
            let (ta, tb) = (*ta, *tb);
            // C = op_a(A) op_b(B): d op_a(A) = dC op_b(B)^T, d op_b(B) = op_a(A)^T dC.
            // Each product is skipped when its operand needs no gradient (an input batch):
            // it costs as much as the forward product.
            let mut out = Vec::with_capacity(2);
            if lhs.tracks_grad() {
                let da = if ta {
                    rhs.matmul_ex(g, tb, true)?
                } else {
                    g.matmul_ex(rhs, false, !tb)?
                };
                out.push((lhs.clone(), da.sum_to_shape(lhs.shape())?));
            }
            if rhs.tracks_grad() {
                let db = if tb {
                    g.matmul_ex(lhs, true, ta)?
                } else {
                    lhs.matmul_ex(g, !ta, false)?
                };
                out.push((rhs.clone(), db.sum_to_shape(rhs.shape())?));
            }
            out
        }
        Op::MatmulBias { x, weight, bias } => {
            // As Matmul (untransposed) plus the bias's row sum; skipped products as there.
            let mut out = Vec::with_capacity(3);
            if x.tracks_grad() {
                out.push((x.clone(), g.matmul_ex(weight, false, true)?));
            }
            if weight.tracks_grad() {
                let dw = match pending.remove(&weight.id()) {
                    Some(sum) => sum.accumulate_transposed_product(x, g)?,
                    None => x.matmul_ex(g, true, false)?,
                };
                out.push((weight.clone(), dw));
            }
            if bias.tracks_grad() {
                out.push((bias.clone(), g.sum_to_shape(bias.shape())?));
            }
            out
        }
        Op::Reshape(x) => vec![(x.clone(), g.reshape(x.shape())?)],
        Op::Transpose(x, a, b) => vec![(x.clone(), g.transpose(*a, *b)?)],
        Op::Narrow { input, axis, start } => {
            let (axis, start) = (*axis, *start);
            let len = g.shape()[axis];
            let full = input.shape()[axis];
            let mut parts = Vec::new();
            let pad = |n: usize| -> Result<Tensor> {
                let mut s = input.shape().to_vec();
                s[axis] = n;
                Tensor::zeros(&s, g.device())
            };
            if start > 0 {
                parts.push(pad(start)?);
            }
            parts.push(g.clone());
            if start + len < full {
                parts.push(pad(full - start - len)?);
            }
            let refs: Vec<&Tensor> = parts.iter().collect();
            vec![(input.clone(), Tensor::cat(&refs, axis)?)]
        }
        Op::Cat { inputs, axis } => {
            let mut start = 0;
            let mut out = Vec::with_capacity(inputs.len());
            for x in inputs {
                let len = x.shape()[*axis];
                out.push((x.clone(), g.narrow(*axis, start, len)?));
                start += len;
            }
            out
        }
        Op::BroadcastTo(x) => vec![(x.clone(), g.sum_to_shape(x.shape())?)],
        Op::Softmax(x) => {
            // dx = y * (g - sum(g * y))
            let last = node.rank() - 1;
            let dot = g.mul(node)?.sum(last, true)?;
            vec![(x.clone(), node.mul(&g.sub(&dot)?)?)]
        }
        Op::LogSoftmax(x) => {
            // dx = g - softmax(x) * sum(g)
            let last = node.rank() - 1;
            let total = g.sum(last, true)?;
            vec![(x.clone(), g.sub(&node.exp()?.mul(&total)?)?)]
        }
        Op::LayerNorm {
            input,
            weight,
            bias,
            eps,
        } => {
            let (dx, dw, db) = Tensor::layer_norm_backward(input, weight, g, *eps)?;
            vec![
                (input.clone(), dx),
                (weight.clone(), dw),
                (bias.clone(), db),
            ]
        }
        Op::Attention { q, k, v, lse, spec } => {
            // Its own kernel: probabilities recomputed from the saved log-sum-exp.
            let (dq, dk, dv) = Tensor::attention_backward(q, k, v, node, lse, g, spec)?;
            vec![(q.clone(), dq), (k.clone(), dk), (v.clone(), dv)]
        }
        Op::AttentionPacked {
            qkv,
            lse,
            heads,
            spec,
        } => {
            let d_qkv = Tensor::attention_packed_backward(qkv, node, lse, g, *heads, spec)?;
            vec![(qkv.clone(), d_qkv)]
        }
        Op::Reparameterize { mu, logvar, sample } => {
            // dz/dmu = 1, dz/dlogvar = 0.5 exp(0.5 logvar) eps, eps regenerated.
            let eps = Tensor::randn(mu.shape(), sample.seed, sample.offset, mu.device())?;
            let dlogvar = g
                .mul(&logvar.mul_scalar(0.5)?.exp()?)?
                .mul(&eps)?
                .mul_scalar(0.5)?;
            vec![(mu.clone(), g.clone()), (logvar.clone(), dlogvar)]
        }
        Op::EighValues { a, vectors } => {
            // A_bar = V diag(l_bar) V^T.
            let last = vectors.rank() - 1;
            let scaled = vectors.mul(&g.unsqueeze(last - 1)?)?;
            vec![(a.clone(), scaled.matmul_ex(vectors, false, true)?)]
        }
        Op::EighVectors { a, values } => {
            // A_bar = V (F o (V^T V_bar)) V^T, symmetrised, F_ij = 1/(l_j - l_i) broadened
            // to d/(d^2 + eps^2) (see EIGH_GAP_REL), which is also 0 on the diagonal.
            let last = values.rank() - 1;
            // [.., 1, n] (l_j) minus [.., n, 1] (l_i): diff_ij = l_j - l_i.
            let diff = values.unsqueeze(last)?.sub(&values.unsqueeze(last + 1)?)?;
            let scale = values.abs()?.max(last, true)?.unsqueeze(last)?;
            let eps2 = scale
                .mul_scalar(super::EIGH_GAP_REL)?
                .square()?
                .add_scalar(1e-30)?;
            let f = diff.div(&diff.square()?.add(&eps2)?)?;
            let inner = f.mul(&node.matmul_ex(g, true, false)?)?;
            let abar = node.matmul(&inner)?.matmul_ex(node, false, true)?;
            let sym = abar.add(&abar.t()?)?.mul_scalar(0.5)?;
            vec![(a.clone(), sym)]
        }
    })
}

/// Which operands of a binary op need a gradient; a rule computes only those.
#[derive(Clone, Copy)]
struct Need {
    lhs: bool,
    rhs: bool,
}

impl Need {
    /// `f()` if the left operand needs a gradient.
    fn lhs(self, f: impl FnOnce() -> Result<Tensor>) -> Result<Option<Tensor>> {
        if self.lhs {
            f().map(Some)
        } else {
            Ok(None)
        }
    }

    /// `f()` if the right operand needs a gradient.
    fn rhs(self, f: impl FnOnce() -> Result<Tensor>) -> Result<Option<Tensor>> {
        if self.rhs {
            f().map(Some)
        } else {
            Ok(None)
        }
    }
}

/// `unary_grad`: the backward rules of the unary op table.
macro_rules! unary_backward {
    ($(
        $(#[doc = $doc:literal])*
        $op:ident $(($p:ident: $pty:ty = $example:literal))? => $name:ident {
            scalar: |$x:ident| $scalar:expr,
            wgsl: $wgsl:literal,
            backward: |$g:ident, $bx:ident, $by:ident| $backward:expr,
            derivative: $deriv:ident $(($at:literal))?,
            domain: $domain:expr,
            gpu_tolerance: $tol:expr,
        }
    )*) => {
        /// d loss / dx of `y = op(x)`, given `g` = d loss / dy.
        fn unary_grad(op: UnaryOp, g: &Tensor, x: &Tensor, y: &Tensor) -> Result<Tensor> {
            match op {
                $( UnaryOp::$op $(($p))? => {
                    // Rules that ignore the parameter still bind it.
                    $( let _ = $p; )?
                    let ($g, $bx, $by) = (g, x, y);
                    $backward
                } )*
            }
        }
    };
}

/// `binary_grad`: the backward rules of the binary op table.
macro_rules! binary_backward {
    ($(
        $(#[doc = $doc:literal])*
        $op:ident => $name:ident {
            scalar: |$a:ident, $b:ident| $scalar:expr,
            wgsl: $wgsl:literal,
            backward: |$g:ident, $ba:ident, $bb:ident, $by:ident, $need:ident| $backward:expr,
            derivative: $deriv:ident,
            domain: $domain:expr,
            gpu_tolerance: $tol:expr,
        }
    )*) => {
        /// (d loss / da, d loss / db) of `y = op(a, b)` in `y`'s shape, given `g`; `None`
        /// for an operand that `need` leaves out.
        fn binary_grad(
            op: BinaryOp,
            g: &Tensor,
            a: &Tensor,
            b: &Tensor,
            y: &Tensor,
            need: Need,
        ) -> Result<(Option<Tensor>, Option<Tensor>)> {
            match op {
                $( BinaryOp::$op => {
                    let ($g, $ba, $bb, $by, $need) = (g, a, b, y, need);
                    $backward
                } )*
            }
        }
    };
}

crate::backend::op_table::unary_op_table!(unary_backward);
crate::backend::op_table::binary_op_table!(binary_backward);
