//! Element-wise loop drivers: split across rayon threads for large slices, and compiled
//! again for AVX-512 and for AVX2 (the widest the CPU has is chosen at run time).
//!
//! The crate is built for baseline x86-64 (SSE2), so a vectorised loop is 4 lanes wide
//! unless a function is compiled with wider target features. The loop bodies here are
//! generic over the per-element function and inlined into `#[target_feature]` copies;
//! without fast-math flags the compiler does not contract or reorder float operations,
//! so both copies give bit-identical results and only the speed differs.

use super::PARALLEL_THRESHOLD;
use rayon::prelude::*;

/// Elements per rayon task in element-wise loops.
const CHUNK: usize = 1 << 14;

#[inline(always)]
fn map1_body(dst: &mut [f32], a: &[f32], f: impl Fn(f32) -> f32) {
    for (d, &x) in dst.iter_mut().zip(a) {
        *d = f(x);
    }
}

#[inline(always)]
fn map2_body(dst: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
    for ((d, &x), &y) in dst.iter_mut().zip(a).zip(b) {
        *d = f(x, y);
    }
}

#[inline(always)]
fn update1_body(acc: &mut [f32], a: &[f32], f: impl Fn(f32, f32) -> f32) {
    for (d, &x) in acc.iter_mut().zip(a) {
        *d = f(*d, x);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn update1_avx512(acc: &mut [f32], a: &[f32], f: impl Fn(f32, f32) -> f32) {
    update1_body(acc, a, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update1_avx2(acc: &mut [f32], a: &[f32], f: impl Fn(f32, f32) -> f32) {
    update1_body(acc, a, f)
}

#[inline(always)]
fn apply_body(xs: &mut [f32], f: impl Fn(f32) -> f32) {
    for x in xs.iter_mut() {
        *x = f(*x);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn apply_avx512(xs: &mut [f32], f: impl Fn(f32) -> f32) {
    apply_body(xs, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn apply_avx2(xs: &mut [f32], f: impl Fn(f32) -> f32) {
    apply_body(xs, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn map1_avx512(dst: &mut [f32], a: &[f32], f: impl Fn(f32) -> f32) {
    map1_body(dst, a, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn map1_avx2(dst: &mut [f32], a: &[f32], f: impl Fn(f32) -> f32) {
    map1_body(dst, a, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn map2_avx512(dst: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
    map2_body(dst, a, b, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn map2_avx2(dst: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
    map2_body(dst, a, b, f)
}

/// Whether the AVX2 copies may run here (the detection result is cached by std). They
/// enable AVX2 without FMA: a fused multiply-add would round differently from the
/// baseline copy, and every copy must give the same bits.
#[inline]
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the AVX-512 copies may run here (the detection result is cached by std).
#[inline]
pub(crate) fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `dst[i] = f(a[i])` on the calling thread (`dst` and `a` of one length).
#[inline]
pub(crate) fn map1_serial(dst: &mut [f32], a: &[f32], f: impl Fn(f32) -> f32) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: the CPU supports every feature the copy was compiled for.
        unsafe { map1_avx512(dst, a, f) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2, the only feature the copy was compiled for.
        unsafe { map1_avx2(dst, a, f) };
        return;
    }
    map1_body(dst, a, f)
}

/// `dst[i] = f(a[i], b[i])` on the calling thread.
#[inline]
pub(crate) fn map2_serial(dst: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: as in map1_serial.
        unsafe { map2_avx512(dst, a, b, f) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2, the only feature the copy was compiled for.
        unsafe { map2_avx2(dst, a, b, f) };
        return;
    }
    map2_body(dst, a, b, f)
}

/// `xs[i] = f(xs[i])` in place on the calling thread.
#[inline]
pub(crate) fn apply_serial(xs: &mut [f32], f: impl Fn(f32) -> f32) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: as in map1_serial.
        unsafe { apply_avx512(xs, f) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2, the only feature the copy was compiled for.
        unsafe { apply_avx2(xs, f) };
        return;
    }
    apply_body(xs, f)
}

/// `acc[i] = f(acc[i], a[i])` on the calling thread.
#[inline]
pub(crate) fn update1_serial(acc: &mut [f32], a: &[f32], f: impl Fn(f32, f32) -> f32) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: as in map1_serial.
        unsafe { update1_avx512(acc, a, f) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2, the only feature the copy was compiled for.
        unsafe { update1_avx2(acc, a, f) };
        return;
    }
    update1_body(acc, a, f)
}

/// `dst[i] = f(a[i])`, in parallel chunks when large.
///
/// Each chunk gets a copy of `f` rather than `&f`: through a reference the loop calls
/// `<&F as Fn>::call`, a shim the inliner may leave out of line (one call per element).
pub(crate) fn map1(dst: &mut [f32], a: &[f32], f: impl Fn(f32) -> f32 + Sync + Copy) {
    if dst.len() >= PARALLEL_THRESHOLD {
        dst.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK))
            .for_each(|(d, x)| map1_serial(d, x, f));
    } else {
        map1_serial(dst, a, f);
    }
}

/// `dst[i] = f(a[i], b[i])`, in parallel chunks when large (`f` copied, as in [`map1`]).
pub(crate) fn map2(
    dst: &mut [f32],
    a: &[f32],
    b: &[f32],
    f: impl Fn(f32, f32) -> f32 + Sync + Copy,
) {
    if dst.len() >= PARALLEL_THRESHOLD {
        dst.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
            .for_each(|(d, (x, y))| map2_serial(d, x, y, f));
    } else {
        map2_serial(dst, a, b, f);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_copies_and_the_parallel_split_give_the_same_bits() {
        let n = 3 * CHUNK + 17;
        let a: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin() * 5.0).collect();
        let b: Vec<f32> = (0..n).map(|i| (i as f32 * 0.11).cos()).collect();
        let f = |x: f32, y: f32| super::super::fast_math::exp(x) * y + x / (1.0 + y * y);
        let mut plain = vec![0.0; n];
        map2_body(&mut plain, &a, &b, f);
        let mut fast = vec![0.0; n];
        map2(&mut fast, &a, &b, f);
        assert!(plain
            .iter()
            .zip(&fast)
            .all(|(p, q)| p.to_bits() == q.to_bits()));
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            let mut wide = vec![0.0; n];
            // SAFETY: the CPU has AVX2 (checked above).
            unsafe { map2_avx2(&mut wide, &a, &b, f) };
            assert!(plain
                .iter()
                .zip(&wide)
                .all(|(p, q)| p.to_bits() == q.to_bits()));
        }
        let mut one = vec![0.0; n];
        map1(&mut one, &a, super::super::fast_math::gelu);
        for (o, &x) in one.iter().zip(&a) {
            assert_eq!(o.to_bits(), super::super::fast_math::gelu(x).to_bits());
        }
    }
}
