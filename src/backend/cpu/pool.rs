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

use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;

/// Smallest buffer (elements, 64 KiB) worth pooling.
pub(crate) const MIN_POOLED: usize = 1 << 14;
/// Most elements (1 GiB of f32) the pool holds.
const MAX_POOLED: usize = 1 << 28;

/// Free buffers by exact length, each class oldest first, with a give-back stamp.
struct Pool {
    classes: HashMap<usize, VecDeque<(u64, Vec<f32>)>>,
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

    fn take(&mut self, len: usize) -> Option<Vec<f32>> {
        let class = self.classes.get_mut(&len)?;
        // The most recently given back is the likeliest to still be in cache.
        let (_, v) = class.pop_back()?;
        self.held -= len;
        Some(v)
    }

    fn give(&mut self, v: Vec<f32>) {
        let len = v.len();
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
            .push_back((self.clock, v));
    }

    /// Frees every buffer; returns the elements freed.
    fn clear(&mut self) -> usize {
        let held = self.held;
        self.classes.clear();
        self.held = 0;
        held
    }

    /// Frees the buffer given back longest ago; false when the pool is empty.
    fn evict_oldest(&mut self) -> bool {
        self.classes.retain(|_, c| !c.is_empty());
        let oldest = self
            .classes
            .iter()
            .filter_map(|(&len, c)| c.front().map(|(stamp, _)| (*stamp, len)))
            .min();
        let Some((_, len)) = oldest else {
            return false;
        };
        if let Some(class) = self.classes.get_mut(&len) {
            class.pop_front();
            self.held -= len;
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

    #[test]
    fn clear_frees_every_buffer() {
        // A pool of its own: the process-wide one is shared with concurrent tests.
        let mut pool = Pool::new(1 << 20);
        pool.give(vec![1.0; MIN_POOLED + 3]);
        pool.give(vec![1.0; MIN_POOLED]);
        assert_eq!(pool.clear(), 2 * MIN_POOLED + 3);
        assert_eq!(pool.held, 0);
        assert!(pool.take(MIN_POOLED).is_none());
    }

    #[test]
    fn evicts_the_oldest_buffers_beyond_the_cap() {
        let mut p = Pool::new(20);
        p.give(vec![1.0; 4]);
        p.give(vec![2.0; 8]);
        p.give(vec![3.0; 4]);
        assert_eq!(p.held, 16);
        // 10 more exceed the cap of 20: the oldest (the first 4) goes, then the 8.
        p.give(vec![4.0; 10]);
        assert_eq!(p.held, 14);
        assert!(p.take(8).is_none());
        assert_eq!(p.take(4).map(|v| v[0]), Some(3.0));
        assert!(p.take(4).is_none());
        assert_eq!(p.take(10).map(|v| v[0]), Some(4.0));
        assert_eq!(p.held, 0);
        assert!(!p.evict_oldest());
    }
}
