//! A recycling pool of large host buffers: an op's output takes a buffer of the same
//! length that an earlier, dropped tensor gave back, instead of fresh pages.
//!
//! Why: a training step repeats the same shapes every step, and a fresh multi-megabyte
//! allocation is served by `mmap`, so every page is faulted in and zeroed by the kernel on
//! first touch (before this pool: ~18% of a behavior-transformer step in `clear_page`,
//! ~7% of a CycleVAE step). Buffers below [`MIN_POOLED`] elements are left to the system
//! allocator, which recycles small blocks cheaply itself.
//!
//! The pool keeps at most [`MAX_POOLED`] elements; past that the buffers given back
//! longest ago are freed first, so a change of workload (training, then generation of
//! other shapes) does not pin stale memory.
//!
//! A length's class keeps no more buffers than the pool has lent out of it: a tensor
//! made from a fresh `Vec` (a training batch, built every step) is freed when dropped,
//! not kept. Why: every such drop used to add a buffer that nothing took again, so the
//! pool grew by the batches' size each step until it reached its cap (measured: a
//! CycleVAE training holding 64 spare batch buffers of each embodiment after 60 steps,
//! and its process at 2.0 GiB after 300 steps at the paper's scale).

use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;

/// Smallest buffer (elements, 64 KiB) worth pooling.
pub(crate) const MIN_POOLED: usize = 1 << 14;
/// Most elements (1 GiB of f32) the pool holds.
const MAX_POOLED: usize = 1 << 28;

/// The buffers of one length.
#[derive(Default)]
struct Class {
    /// Free buffers, oldest first, each with its give-back stamp.
    free: VecDeque<(u64, Vec<f32>)>,
    /// Buffers handed out by [`buffer`] or [`zeroed`] (recycled or fresh) not given back
    /// yet: how many gives the class accepts.
    lent: usize,
}

/// Free buffers by exact length.
struct Pool {
    classes: HashMap<usize, Class>,
    /// Elements held.
    held: usize,
    /// Most elements held.
    cap: usize,
    clock: u64,
}

static POOL: Mutex<Option<Pool>> = Mutex::new(None);

/// Runs `f` on the pool (a poisoned lock only means a panic elsewhere mid-update; the
/// map is still consistent enough to reuse or drop buffers from).
fn with_pool<T>(f: impl FnOnce(&mut Pool) -> T) -> T {
    let mut guard = match POOL.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    };
    f(guard.get_or_insert_with(|| Pool::new(MAX_POOLED)))
}

/// A buffer of `len` elements with unspecified (but initialised) contents: the caller
/// must overwrite every element.
pub(crate) fn buffer(len: usize) -> Vec<f32> {
    if len >= MIN_POOLED {
        if let Some(v) = with_pool(|p| p.take(len)) {
            return v;
        }
    }
    // A fresh zeroed allocation: calloc maps zero pages lazily, so nothing is written twice.
    vec![0.0; len]
}

/// A buffer of `len` zeros.
pub(crate) fn zeroed(len: usize) -> Vec<f32> {
    if len >= MIN_POOLED {
        if let Some(mut v) = with_pool(|p| p.take(len)) {
            v.fill(0.0);
            return v;
        }
    }
    vec![0.0; len]
}

/// Frees every pooled buffer (the end of a stage: the next one has other shapes) and
/// returns the bytes freed.
pub(crate) fn release_all() -> usize {
    let freed = with_pool(Pool::clear) * std::mem::size_of::<f32>();
    return_free_heap_to_the_system();
    freed
}

/// Asks glibc to give the free parts of its heaps back to the kernel.
///
/// Why: glibc raises its mmap threshold after large frees (up to 32 MiB), so most pooled
/// buffers live in the heap, and freeing them there leaves the pages resident (measured:
/// a pipeline stage after a 1 GiB release still started at 860 MiB resident).
fn return_free_heap_to_the_system() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn malloc_trim(pad: usize) -> i32;
        }
        // SAFETY: malloc_trim(3) takes a byte count and only releases free memory; it is
        // thread-safe (it locks each arena).
        unsafe {
            malloc_trim(0);
        }
    }
}

/// Gives a buffer back for reuse (small ones are simply freed).
pub(crate) fn recycle(v: Vec<f32>) {
    if v.len() >= MIN_POOLED && v.len() <= MAX_POOLED {
        with_pool(|p| p.give(v));
    }
}

impl Pool {
    fn new(cap: usize) -> Pool {
        Pool {
            classes: HashMap::new(),
            held: 0,
            cap,
            clock: 0,
        }
    }

    /// A free buffer of `len` elements, if any; either way one more buffer of this
    /// length is out (the caller allocates a fresh one when none is free).
    fn take(&mut self, len: usize) -> Option<Vec<f32>> {
        let class = self.classes.entry(len).or_default();
        class.lent += 1;
        // The most recently given back is the likeliest to still be in cache.
        let (_, v) = class.free.pop_back()?;
        self.held -= len;
        Some(v)
    }

    /// Keeps `v` for reuse when its class has buffers out, else frees it.
    fn give(&mut self, v: Vec<f32>) {
        let len = v.len();
        match self.classes.get_mut(&len) {
            Some(class) if class.lent > 0 => class.lent -= 1,
            _ => return,
        }
        while self.held + len > self.cap {
            if !self.evict_oldest() {
                break;
            }
        }
        self.clock += 1;
        self.held += len;
        self.classes
            .entry(len)
            .or_default()
            .free
            .push_back((self.clock, v));
    }

    /// Frees every buffer; returns the elements freed.
    fn clear(&mut self) -> usize {
        let held = self.held;
        // The counts of buffers out stay: those come back after the clear.
        self.classes.retain(|_, c| {
            c.free.clear();
            c.lent > 0
        });
        self.held = 0;
        held
    }

    /// Frees the buffer given back longest ago; false when the pool is empty.
    fn evict_oldest(&mut self) -> bool {
        let oldest = self
            .classes
            .iter()
            .filter_map(|(&len, c)| c.free.front().map(|(stamp, _)| (*stamp, len)))
            .min();
        let Some((_, len)) = oldest else {
            return false;
        };
        if let Some(class) = self.classes.get_mut(&len) {
            class.free.pop_front();
            self.held -= len;
            // A class with nothing free and nothing out is forgotten, so the map stays
            // the size of the lengths in use (every length ever lent would stay otherwise).
            if class.free.is_empty() && class.lent == 0 {
                self.classes.remove(&len);
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reuses_a_given_back_buffer_of_the_same_length_and_zeroes_on_request() {
        // A length no other test uses, so parallel tests cannot take it in between.
        let len = MIN_POOLED + 12_345;
        let mut v = buffer(len);
        v.fill(7.0);
        let ptr = v.as_ptr();
        recycle(v);
        let again = buffer(len);
        assert_eq!(again.len(), len);
        assert_eq!(again.as_ptr(), ptr, "the same allocation comes back");
        recycle(again);
        let z = zeroed(len);
        assert_eq!(z.as_ptr(), ptr);
        assert!(z.iter().all(|&x| x == 0.0));
    }

    /// `len` elements taken from `pool` (fresh when none is free), as [`buffer`] does.
    fn lend(pool: &mut Pool, len: usize, value: f32) -> Vec<f32> {
        let mut v = pool.take(len).unwrap_or_else(|| vec![0.0; len]);
        v.fill(value);
        v
    }

    #[test]
    fn clear_frees_every_buffer() {
        // A pool of its own: the process-wide one is shared with concurrent tests.
        let mut pool = Pool::new(1 << 20);
        let (a, b) = (
            lend(&mut pool, MIN_POOLED + 3, 1.0),
            lend(&mut pool, MIN_POOLED, 1.0),
        );
        let out = lend(&mut pool, MIN_POOLED, 2.0);
        pool.give(a);
        pool.give(b);
        assert_eq!(pool.clear(), 2 * MIN_POOLED + 3);
        assert_eq!(pool.held, 0);
        assert!(pool.take(MIN_POOLED).is_none());
        // A buffer still out at the clear is kept when it comes back.
        pool.give(out);
        assert_eq!(pool.held, MIN_POOLED);
    }

    #[test]
    fn keeps_no_more_buffers_of_a_length_than_it_lent() {
        let mut pool = Pool::new(1 << 20);
        // A step: two buffers lent and given back, and a fresh one (a batch made from a
        // Vec) dropped beside them, step after step.
        for _ in 0..10 {
            let (a, b) = (lend(&mut pool, 100, 1.0), lend(&mut pool, 100, 2.0));
            pool.give(a);
            pool.give(vec![3.0; 100]);
            pool.give(b);
        }
        assert_eq!(pool.held, 200, "two buffers kept, not one more per step");
        // A length never lent is freed at once.
        pool.give(vec![4.0; 300]);
        assert_eq!(pool.held, 200);
        assert!(pool.take(300).is_none());
    }

    #[test]
    fn an_evicted_length_with_nothing_out_is_forgotten() {
        let mut p = Pool::new(10);
        let (a, b) = (lend(&mut p, 6, 1.0), lend(&mut p, 7, 2.0));
        p.give(a);
        // 7 more exceed the cap of 10: the 6 goes, and with none out its class too.
        p.give(b);
        assert_eq!(p.held, 7);
        assert!(!p.classes.contains_key(&6));
        assert_eq!(p.classes.len(), 1);
    }

    #[test]
    fn evicts_the_oldest_buffers_beyond_the_cap() {
        let mut p = Pool::new(20);
        let bufs = [(4, 1.0), (8, 2.0), (4, 3.0), (10, 4.0)].map(|(n, x)| lend(&mut p, n, x));
        let [a, b, c, d] = bufs;
        p.give(a);
        p.give(b);
        p.give(c);
        assert_eq!(p.held, 16);
        // 10 more exceed the cap of 20: the oldest (the first 4) goes, then the 8.
        p.give(d);
        assert_eq!(p.held, 14);
        assert!(p.take(8).is_none());
        assert_eq!(p.take(4).map(|v| v[0]), Some(3.0));
        assert!(p.take(4).is_none());
        assert_eq!(p.take(10).map(|v| v[0]), Some(4.0));
        assert_eq!(p.held, 0);
        assert!(!p.evict_oldest());
    }
}
