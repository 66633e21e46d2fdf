//! A pool of device buffers by size class, safe against the write-before-commands hazard.
//!
//! `queue.write_buffer` is executed at the next submit *before* the commands of the
//! encoder being recorded. A buffer released while unsubmitted commands still read it
//! therefore must not be handed out for an upload until that encoder is submitted: such
//! buffers wait in `pending` and become `free` at the next flush. A pending buffer may
//! still be reused as a kernel *output* in the same encoder, because commands within one
//! encoder run in recording order (wgpu inserts the barriers).

use std::collections::HashMap;

/// Smallest buffer handed out, in bytes (also a multiple of 16 for vec4 bindings).
const MIN_CLASS_BYTES: u64 = 256;

/// Above this many cached (idle) bytes, released buffers are destroyed instead of kept.
const MAX_CACHED_BYTES: u64 = 1 << 30;

/// What a buffer is for; buffers of different kinds have different usage flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BufferKind {
    /// Kernel input/output: STORAGE | COPY_SRC | COPY_DST.
    Storage,
    /// Host readback: MAP_READ | COPY_DST.
    Readback,
}

impl BufferKind {
    /// The wgpu usage flags of this kind.
    pub fn usage(self) -> wgpu::BufferUsages {
        match self {
            BufferKind::Storage => {
                wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST
            }
            BufferKind::Readback => wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        }
    }
}

/// How a taken buffer will first be written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FirstWrite {
    /// By a kernel or copy recorded in the pending encoder (pending buffers are fine).
    Command,
    /// By `queue.write_buffer` (only buffers free of unsubmitted readers).
    Upload,
}

/// The size class (bytes) for a request of `bytes`: four classes per octave, so at most
/// 25% is wasted; never below [`MIN_CLASS_BYTES`].
pub fn size_class(bytes: u64) -> u64 {
    if bytes <= MIN_CLASS_BYTES {
        return MIN_CLASS_BYTES;
    }
    let top = bytes.next_power_of_two();
    let step = top / 8;
    bytes.div_ceil(step) * step
}

/// Idle buffers by (kind, class).
#[derive(Default)]
pub struct BufferPool {
    free: HashMap<(BufferKind, u64), Vec<wgpu::Buffer>>,
    pending: HashMap<(BufferKind, u64), Vec<wgpu::Buffer>>,
    cached_bytes: u64,
    /// Buffers created so far (for tests and benches: reuse shows as a flat count).
    pub created: u64,
}

impl BufferPool {
    /// An idle buffer of exactly `class` bytes, if one is safe for `first_write`.
    pub fn take(
        &mut self,
        kind: BufferKind,
        class: u64,
        first_write: FirstWrite,
    ) -> Option<wgpu::Buffer> {
        let key = (kind, class);
        let found = match first_write {
            FirstWrite::Command => self
                .pending
                .get_mut(&key)
                .and_then(Vec::pop)
                .or_else(|| self.free.get_mut(&key).and_then(Vec::pop)),
            FirstWrite::Upload => self.free.get_mut(&key).and_then(Vec::pop),
        };
        if found.is_some() {
            self.cached_bytes -= class;
        }
        found
    }

    /// Returns a buffer that unsubmitted commands may still reference.
    pub fn release(&mut self, kind: BufferKind, buffer: wgpu::Buffer) {
        let class = buffer.size();
        if self.cached_bytes + class > MAX_CACHED_BYTES {
            // Dropping is safe: wgpu keeps the buffer alive while commands use it.
            return;
        }
        self.cached_bytes += class;
        self.pending.entry((kind, class)).or_default().push(buffer);
    }

    /// Returns a buffer no command references any more (e.g. after a completed readback).
    pub fn release_idle(&mut self, kind: BufferKind, buffer: wgpu::Buffer) {
        let class = buffer.size();
        if self.cached_bytes + class > MAX_CACHED_BYTES {
            return;
        }
        self.cached_bytes += class;
        self.free.entry((kind, class)).or_default().push(buffer);
    }

    /// Called after the encoder is submitted: every pending buffer is now safe to upload to.
    pub fn on_submitted(&mut self) {
        for (key, mut list) in self.pending.drain() {
            self.free.entry(key).or_default().append(&mut list);
        }
    }

    /// Frees every idle buffer that no command can still reference (the pending ones
    /// stay until their encoder is submitted) and returns the bytes freed.
    pub fn release_free(&mut self) -> u64 {
        let bytes: u64 = self.free.values().flatten().map(|b| b.size()).sum();
        self.free.clear();
        self.cached_bytes -= bytes;
        bytes
    }

    /// Idle bytes held.
    pub fn cached_bytes(&self) -> u64 {
        self.cached_bytes
    }
}

#[cfg(test)]
mod tests {
    use super::size_class;

    #[test]
    fn size_classes_waste_at_most_a_quarter() {
        assert_eq!(size_class(0), 256);
        assert_eq!(size_class(256), 256);
        assert_eq!(size_class(257), 320);
        assert_eq!(size_class(4000), 4096);
        assert_eq!(size_class(4097), 5120);
        for bytes in (1..200_000u64).step_by(37) {
            let c = size_class(bytes);
            assert!(c >= bytes && c.is_multiple_of(16), "{bytes} -> {c}");
            assert!(
                c <= 256 || (c as f64) < bytes as f64 * 1.25 + 1.0,
                "{bytes} -> {c}"
            );
        }
    }
}
