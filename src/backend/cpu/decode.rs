//! [`Storage::decode_rollout`](crate::backend::Storage::decode_rollout) on the CPU: one
//! sequence decoded over buffers allocated once per rollout, with the row kernels the
//! tensor path reaches at batch 1 (`vecmat`, the layer-norm rows, the decode attention
//! rows, the element-wise maps), so each value has that path's bits.

use super::attention::decode_attention;
use super::fast_math;
use super::layer_norm::forward_rows_dispatch;
use super::lockstep::{self, Abandoned, Finish, Member, PhaseBuffer};
use super::row_independent::matmul_bias_by_depth_slices;
use super::sample::fill_normals;
use super::simd::{apply_serial, map2_serial, update1_serial};
use super::team_backoff::Backoff;
use super::vecmat::{vecmat, SINGLE_BLOCK_DEPTH};
use crate::backend::decode::{
    DecoderShape, DecoderWeights, FrameDraw, LinearWeights, NormWeights, RolloutSpec,
};
use crate::backend::{SampleSpec, Storage};
use std::ops::Range;
use std::time::Duration;

/// The host values of a storage the caller checked to be on the CPU.
fn host(s: &Storage) -> &[f32] {
    match s {
        Storage::Cpu(c) => c.as_slice(),
        // Invariant: decode_rollout dispatches here only when every weight is on the CPU.
        Storage::Gpu(_) => unreachable!("a GPU weight in the CPU rollout"),
    }
}

/// A linear layer's host values and sizes.
#[derive(Clone, Copy)]
struct Linear<'a> {
    w: &'a [f32],
    b: &'a [f32],
    inputs: usize,
    outputs: usize,
}

impl<'a> Linear<'a> {
    fn new(l: &LinearWeights<'a>, inputs: usize, outputs: usize) -> Self {
        Linear {
            w: host(l.weight),
            b: host(l.bias),
            inputs,
            outputs,
        }
    }

    /// Columns `cols` of `row @ w + b` into `dst` (`cols.len()` values): the arithmetic
    /// of the tensor path's linear layer for any number of rows (one FMA chain per output
    /// up to gemm's single block; depth slices summed in order beyond, as in
    /// row-independent mode, which generation runs in), so an output's bits do not depend
    /// on which columns are computed with it.
    fn columns_into(&self, row: &[f32], cols: Range<usize>, dst: &mut [f32]) {
        let (k, n) = (self.inputs, self.outputs);
        let (w, b) = (&self.w[cols.start..], &self.b[cols]);
        if k <= SINGLE_BLOCK_DEPTH {
            vecmat(row, w, n, Some(b), dst);
        } else {
            matmul_bias_by_depth_slices(row, (1, dst.len(), k), (w, n), b, 1, dst);
        }
    }

    /// All columns of `x @ w + b` for each of the rows of `x`, into the rows of `out`.
    fn rows_into(&self, x: &[f32], out: &mut [f32]) {
        let (k, n) = (self.inputs, self.outputs);
        for (row, dst) in x.chunks_exact(k).zip(out.chunks_exact_mut(n)) {
            self.columns_into(row, 0..n, dst);
        }
    }

    /// Columns `cols` of `x @ w + b` for each of the rows of `x` (`rows` of them) into the
    /// same columns of the rows of `out`, a buffer whose other columns the team's other
    /// members write meanwhile.
    ///
    /// # Safety
    /// Until the next barrier no other member touches these columns of `out`'s first
    /// `rows` rows.
    unsafe fn shared_columns_into(
        &self,
        x: &[f32],
        rows: usize,
        cols: Range<usize>,
        out: &PhaseBuffer,
    ) {
        let (k, n) = (self.inputs, self.outputs);
        for (r, row) in x.chunks_exact(k).take(rows).enumerate() {
            // SAFETY: forwarded to the caller.
            let dst = unsafe { out.part_mut(r * n + cols.start, cols.len()) };
            self.columns_into(row, cols.clone(), dst);
        }
    }
}

/// A layer norm's host values.
#[derive(Clone, Copy)]
struct Norm<'a> {
    w: &'a [f32],
    b: &'a [f32],
    eps: f32,
}

impl<'a> Norm<'a> {
    fn new(n: &NormWeights<'a>) -> Self {
        Norm {
            w: host(n.weight),
            b: host(n.bias),
            eps: n.eps,
        }
    }

    fn rows_into(&self, x: &[f32], out: &mut [f32]) {
        forward_rows_dispatch(x, self.w, self.b, self.eps, out);
    }
}

/// One block's host weights.
#[derive(Clone, Copy)]
struct Block<'a> {
    ln1: Norm<'a>,
    qkv: Linear<'a>,
    proj: Linear<'a>,
    ln2: Norm<'a>,
    fc1: Linear<'a>,
    fc2: Linear<'a>,
}

/// The model's host weights and the rollout's sizes, shared by the team.
struct Model<'a> {
    shape: DecoderShape,
    input: Linear<'a>,
    position: &'a [f32],
    blocks: Vec<Block<'a>>,
    final_norm: Norm<'a>,
    head: Linear<'a>,
    /// Prefix frames.
    p: usize,
    /// Cached positions per head: the prefix and every generated frame but the last.
    cap: usize,
}

/// The buffers the team writes column by column and reads whole (`p` rows each, the
/// most new positions of a step).
struct Exchange {
    /// The heads' outputs side by side, `[p, width]`.
    attended: PhaseBuffer,
    /// A residual branch (attention projection, then MLP output), `[p, width]`.
    branch: PhaseBuffer,
    /// The MLP's hidden activations after GELU, `[p, mlp_width]`.
    hidden: PhaseBuffer,
}

/// The part of every step one member computes: its heads, and its columns of the
/// products whose outputs are exchanged.
struct Share {
    heads: Range<usize>,
    /// Columns of the attention projection and of the MLP output (`width` wide).
    width_cols: Range<usize>,
    /// Columns of the MLP's first layer (`mlp_width` wide).
    mlp_cols: Range<usize>,
}

/// Member `i` of `n`'s contiguous part of `0..len`, cut at multiples of 16 (a vector
/// register of columns) where the length allows.
fn part(len: usize, i: usize, n: usize) -> Range<usize> {
    let cut = |j: usize| {
        let at = len * j / n;
        if len >= 16 * n {
            (at + 8) / 16 * 16
        } else {
            at
        }
        .min(len)
    };
    cut(i)..cut(i + 1)
}

/// Threads the rollout of a model with `heads` heads runs on: two (each with its half of
/// the heads and of every product's columns) when the caller is not itself one of
/// rayon's workers and rayon has two threads, else one. At batch 1 every step streams the
/// whole 3 MiB of matrices from the last-level cache, and two cores stream it in about
/// half the time (the behavior bench prints both reads); inside a parallel region the
/// other cores are already busy, and spinning partners would only steal from them. A
/// partner that stalls (descheduled, on the caller's core, late to start) costs at most
/// about one rollout alone: the caller then gives up on it and redoes the rollout alone.
fn team_size(heads: usize) -> usize {
    if heads >= 2 && rayon::current_num_threads() >= 2 && rayon::current_thread_index().is_none() {
        2
    } else {
        1
    }
}

/// The rollout of [`Storage::decode_rollout`] on host weights (already checked).
pub(crate) fn rollout(weights: &DecoderWeights, spec: &RolloutSpec, prefix: &[f32]) -> Vec<f32> {
    let wanted = team_size(spec.shape.heads);
    let team = wanted > 1 && TEAM_BACKOFF.try_team();
    let threads = if team { wanted } else { 1 };
    let (frames, together) = rollout_on(weights, spec, prefix, threads, lockstep::WAIT_ALLOWANCE);
    if team {
        TEAM_BACKOFF.record(together);
    }
    frames
}

/// When batch-1 rollouts try two threads again after a partner stalled: under load that
/// keeps partners from their cores, trying at every rollout costs many of them a false
/// start (with another process spinning on one of two cores, 300 rollouts' max fell from
/// 24-48 ms to 16-22 ms with this backoff; see README, Benchmarks).
static TEAM_BACKOFF: Backoff = Backoff::new();

/// [`rollout`] on `threads` threads (at most the model's heads), the calling one going on
/// alone when it has waited for the others `allowance` longer than it worked; the frames
/// do not depend on how many threads, nor on giving up. Also says whether the team
/// finished together.
fn rollout_on(
    weights: &DecoderWeights,
    spec: &RolloutSpec,
    prefix: &[f32],
    threads: usize,
    allowance: Duration,
) -> (Vec<f32>, bool) {
    let shape = spec.shape;
    let (f, w, m) = (shape.frame, shape.width, shape.mlp_width);
    let p = prefix.len() / f;
    let model = Model {
        shape,
        input: Linear::new(&weights.input, f, w),
        position: host(weights.position),
        blocks: weights
            .blocks
            .iter()
            .map(|b| Block {
                ln1: Norm::new(&b.ln1),
                qkv: Linear::new(&b.qkv, w, 3 * w),
                proj: Linear::new(&b.proj, w, w),
                ln2: Norm::new(&b.ln2),
                fc1: Linear::new(&b.fc1, w, m),
                fc2: Linear::new(&b.fc2, m, w),
            })
            .collect(),
        final_norm: Norm::new(&weights.final_norm),
        head: Linear::new(&weights.head, w, 2 * f),
        p,
        cap: p + spec.steps - 1,
    };
    let exchange = || Exchange {
        attended: PhaseBuffer::new(p * w),
        branch: PhaseBuffer::new(p * w),
        hidden: PhaseBuffer::new(p * m),
    };
    let shared = exchange();
    let finish = lockstep::run(
        threads.clamp(1, shape.heads),
        allowance,
        |member| member_rollout(&model, spec, prefix, &shared, member),
        // Fresh buffers: a partner that has not yet seen the leader give up may still
        // write the shared ones.
        || lockstep::solo(|member| member_rollout(&model, spec, prefix, &exchange(), member)),
    );
    match finish {
        // Every member computed the same frames (the head and the draw run on each).
        Finish::Together(mut frames) => (frames.swap_remove(0), true),
        Finish::Alone(frames) => (frames, false),
    }
}

/// One member's rollout: the whole residual stream, the norms, the head and the draw
/// (cheap, and the same bits on every member), and its share of the heads and of the
/// products' columns, exchanged through `ex` at four barriers per block.
fn member_rollout(
    model: &Model,
    spec: &RolloutSpec,
    prefix: &[f32],
    ex: &Exchange,
    mut member: Member,
) -> Result<Vec<f32>, Abandoned> {
    let shape = model.shape;
    let DecoderShape {
        frame: f,
        width: w,
        heads,
        mlp_width: m,
        ..
    } = shape;
    let (d, p, cap) = (shape.head_dim(), model.p, model.cap);
    let (me, team) = (member.index(), member.count());
    let share = Share {
        heads: part(heads, me, team),
        width_cols: part(w, me, team),
        mlp_cols: part(m, me, team),
    };
    let my_heads = share.heads.len();
    let my_width = my_heads * d;
    let mut scratch = MemberScratch {
        normed: vec![0.0; p * w],
        qkv: vec![0.0; p * 3 * my_width],
        attended: vec![0.0; p * my_width],
        lse: vec![0.0; my_heads * p],
        caches: (0..model.blocks.len())
            .map(|_| (vec![0.0; my_heads * cap * d], vec![0.0; my_heads * cap * d]))
            .collect(),
    };
    let mut h = vec![0.0f32; p * w];
    let mut out = vec![0.0f32; 2 * f];
    let mut noise = vec![0.0f32; f];
    let mut next = vec![0.0f32; f];
    let mut frames = Vec::with_capacity((p + spec.steps) * f);
    frames.extend_from_slice(prefix);
    let (mut first, mut rows, mut len) = (0, p, 0);
    for j in 0..spec.steps {
        let x = &frames[first * f..(first + rows) * f];
        let h = &mut h[..rows * w];
        model.input.rows_into(x, h);
        add_into(h, &model.position[len * w..(len + rows) * w]);
        for (b, cache) in model.blocks.iter().zip(&mut scratch.caches) {
            let (keys, values) = (&mut cache.0[..], &mut cache.1[..]);
            block_rows(
                b,
                model,
                (&share, &mut member),
                (rows, len),
                h,
                (keys, values),
                (&mut scratch.normed, &mut scratch.qkv),
                (&mut scratch.attended, &mut scratch.lse),
                ex,
            )?;
        }
        len += rows;
        // The next-frame Gaussian of the last row.
        let normed = &mut scratch.normed[..w];
        model.final_norm.rows_into(&h[(rows - 1) * w..], normed);
        model.head.rows_into(normed, &mut out);
        let last = &frames[(first + rows - 1) * f..(first + rows) * f];
        let (delta, raw) = out.split_at_mut(f);
        let bound = spec.logvar;
        let (inv, half, center) = (1.0 / bound.half_range, bound.half_range, bound.center);
        // The log-variance, each op rounded as the tensor path's separate element-wise ops.
        apply_serial(raw, |r| fast_math::tanh(r * inv) * half + center);
        map2_serial(&mut next, last, delta, |x, dx| x + dx);
        if let FrameDraw::Temperature {
            temperature,
            seed,
            start,
        } = spec.draw
        {
            fill_normals(
                &mut noise,
                SampleSpec {
                    seed,
                    offset: j as u64,
                    start,
                },
            );
            for ((y, &lv), &e) in next.iter_mut().zip(raw.iter()).zip(&noise) {
                // The tensor path adds the mean last (`+` commutes, so the same bits).
                *y += fast_math::exp(lv * 0.5) * e * temperature;
            }
        }
        first += rows;
        rows = 1;
        frames.extend_from_slice(&next);
    }
    Ok(frames)
}

/// A member's own buffers: full-width norm rows, and its heads' projections, outputs,
/// log-sum-exps and key/value caches (`[my heads, cap, head_dim]` per block).
struct MemberScratch {
    normed: Vec<f32>,
    qkv: Vec<f32>,
    attended: Vec<f32>,
    lse: Vec<f32>,
    caches: Vec<(Vec<f32>, Vec<f32>)>,
}

/// One block over `rows` new positions at `len..` (their features `h`, updated in place
/// on every member), appending the member's heads' keys and values to its caches.
#[allow(clippy::too_many_arguments)]
fn block_rows(
    b: &Block,
    model: &Model,
    (share, member): (&Share, &mut Member),
    (rows, len): (usize, usize),
    h: &mut [f32],
    (keys, values): (&mut [f32], &mut [f32]),
    (normed, qkv): (&mut [f32], &mut [f32]),
    (attended, lse): (&mut [f32], &mut [f32]),
    ex: &Exchange,
) -> Result<(), Abandoned> {
    let shape = &model.shape;
    let (w, m, cap) = (shape.width, shape.mlp_width, model.cap);
    let d = shape.head_dim();
    let my_heads = share.heads.len();
    let my_width = my_heads * d;
    let my_cols = share.heads.start * d..share.heads.end * d;
    let normed = &mut normed[..rows * w];
    let qkv = &mut qkv[..rows * 3 * my_width];
    b.ln1.rows_into(h, normed);
    // This member's heads' queries, keys and values, packed as a [rows, 3 my_width]
    // projection of its own (the q, k and v thirds of its heads' columns).
    for (row, dst) in normed
        .chunks_exact(w)
        .zip(qkv.chunks_exact_mut(3 * my_width))
    {
        for (third, dst) in dst.chunks_exact_mut(my_width).enumerate() {
            let cols = third * w + my_cols.start..third * w + my_cols.end;
            b.qkv.columns_into(row, cols, dst);
        }
    }
    for (r, row) in qkv.chunks_exact(3 * my_width).enumerate() {
        for head in 0..my_heads {
            let at = (head * cap + len + r) * d;
            keys[at..at + d].copy_from_slice(&row[my_width + head * d..][..d]);
            values[at..at + d].copy_from_slice(&row[2 * my_width + head * d..][..d]);
        }
    }
    let attended = &mut attended[..rows * my_width];
    decode_attention(
        qkv,
        (keys, values, cap),
        (rows, len, my_heads, d),
        shape.scale(),
        (attended, lse),
    );
    for (r, row) in attended.chunks_exact(my_width).enumerate() {
        // SAFETY: this member's heads' columns are its alone until the barrier.
        unsafe { ex.attended.part_mut(r * w + my_cols.start, my_width) }.copy_from_slice(row);
    }
    member.wait()?;
    // SAFETY (the reads and writes below): each phase between two barriers reads one
    // buffer whole, written in the phase before, and writes this member's columns of
    // another, which no member reads in that phase.
    let all_attended = unsafe { ex.attended.read(rows * w) };
    unsafe {
        b.proj
            .shared_columns_into(all_attended, rows, share.width_cols.clone(), &ex.branch)
    };
    member.wait()?;
    add_into(h, unsafe { ex.branch.read(rows * w) });
    b.ln2.rows_into(h, normed);
    for r in 0..rows {
        let row = &normed[r * w..(r + 1) * w];
        let cols = share.mlp_cols.clone();
        // SAFETY: as above.
        let dst = unsafe { ex.hidden.part_mut(r * m + cols.start, cols.len()) };
        b.fc1.columns_into(row, cols, dst);
        apply_serial(dst, fast_math::gelu);
    }
    member.wait()?;
    let all_hidden = unsafe { ex.hidden.read(rows * m) };
    unsafe {
        b.fc2
            .shared_columns_into(all_hidden, rows, share.width_cols.clone(), &ex.branch)
    };
    member.wait()?;
    add_into(h, unsafe { ex.branch.read(rows * w) });
    Ok(())
}

/// `acc[i] = acc[i] + a[i]`: the tensor path's residual addition.
fn add_into(acc: &mut [f32], a: &[f32]) {
    update1_serial(acc, a, |x, y| x + y);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::cpu::CpuStorage;
    use crate::backend::decode::{BlockWeights, LogVarBound};

    /// Values in [-scale, scale) from a small LCG, so tests need no RNG crate.
    fn values(n: usize, seed: u64, scale: f32) -> Storage {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let v = (0..n)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
            })
            .collect();
        Storage::Cpu(CpuStorage::from_vec(v))
    }

    #[test]
    fn the_frames_do_not_depend_on_how_many_threads_share_the_steps() {
        // Widths below and above a vector register of columns per thread, a head count
        // that does not halve, and an MLP deeper than gemm's single block (depth slices).
        for (width, heads, mlp_width, p) in [(24, 3, 40, 3), (16, 2, 600, 1), (128, 4, 512, 2)] {
            let frame = 7;
            let shape = DecoderShape {
                frame,
                width,
                heads,
                mlp_width,
                context: 20,
            };
            let mut seed = 0;
            let mut next = |n: usize, scale: f32| {
                seed += 1;
                values(n, seed, scale)
            };
            let linear = |next: &mut dyn FnMut(usize, f32) -> Storage, k: usize, n: usize| {
                (next(k * n, 1.0 / (k as f32).sqrt()), next(n, 0.1))
            };
            let input = linear(&mut next, frame, width);
            let position = next(20 * width, 0.1);
            let blocks: Vec<_> = (0..2)
                .map(|_| {
                    [
                        (next(width, 1.0), next(width, 0.1)),
                        linear(&mut next, width, 3 * width),
                        linear(&mut next, width, width),
                        (next(width, 1.0), next(width, 0.1)),
                        linear(&mut next, width, mlp_width),
                        linear(&mut next, mlp_width, width),
                    ]
                })
                .collect();
            let final_norm = (next(width, 1.0), next(width, 0.1));
            let head = linear(&mut next, width, 2 * frame);
            fn lw((w, b): &(Storage, Storage)) -> LinearWeights<'_> {
                LinearWeights { weight: w, bias: b }
            }
            fn nw((w, b): &(Storage, Storage)) -> NormWeights<'_> {
                NormWeights {
                    weight: w,
                    bias: b,
                    eps: 1e-5,
                }
            }
            let weights = DecoderWeights {
                input: lw(&input),
                position: &position,
                blocks: blocks
                    .iter()
                    .map(|b| BlockWeights {
                        ln1: nw(&b[0]),
                        qkv: lw(&b[1]),
                        proj: lw(&b[2]),
                        ln2: nw(&b[3]),
                        fc1: lw(&b[4]),
                        fc2: lw(&b[5]),
                    })
                    .collect(),
                final_norm: nw(&final_norm),
                head: lw(&head),
            };
            let spec = RolloutSpec {
                shape,
                logvar: LogVarBound {
                    half_range: 4.0,
                    center: -2.0,
                },
                draw: FrameDraw::Temperature {
                    temperature: 1.0,
                    seed: 9,
                    start: 0,
                },
                steps: 20 - p + 1,
            };
            let prefix = match next(p * frame, 1.0) {
                Storage::Cpu(c) => c.as_slice().to_vec(),
                Storage::Gpu(_) => unreachable!(),
            };
            let forever = Duration::from_secs(3600);
            let (alone, _) = rollout_on(&weights, &spec, &prefix, 1, forever);
            assert_eq!(alone.len(), (p + spec.steps) * frame);
            assert!(alone.iter().all(|v| v.is_finite()));
            for threads in 2..=heads.min(3) {
                let (shared, together) = rollout_on(&weights, &spec, &prefix, threads, forever);
                assert!(together, "{threads} threads with no deadline gave up");
                // With no allowance the leader gives up at its first wait that is not
                // already over, and redoes the rollout alone.
                let (given_up, _) = rollout_on(&weights, &spec, &prefix, threads, Duration::ZERO);
                assert_eq!(given_up.len(), alone.len());
                let same = [&shared, &given_up].iter().all(|frames| {
                    alone
                        .iter()
                        .zip(frames.iter())
                        .all(|(a, b)| a.to_bits() == b.to_bits())
                });
                assert!(
                    same,
                    "width {width}, {heads} heads, MLP {mlp_width}: {threads} threads differ"
                );
            }
        }
    }
}
