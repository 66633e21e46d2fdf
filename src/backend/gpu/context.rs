//! The wgpu context: adapter, device, queue, buffer pool, pipeline cache and the batch of
//! recorded-but-unsubmitted dispatches.
//!
//! Launchers call [`GpuContext::dispatch`], which records into the one open compute pass
//! of the one pending command encoder (a copy ends the pass); the encoder is submitted
//! when [`MAX_BATCH`] dispatches are pending or a value is read back. The host blocks
//! only in [`GpuContext::read`].

use super::params::Uniform;
use super::pipelines::{KernelKey, PipelineCache};
use super::pool::{size_class, BufferKind, BufferPool, FirstWrite};
use crate::error::{Error, Result};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

/// Dispatches recorded before the encoder is submitted.
const MAX_BATCH: usize = 128;

/// Submissions allowed in flight before recording waits for the oldest (bounds memory when
/// a loop never reads back).
const MAX_IN_FLIGHT: usize = 4;

/// Bytes reserved per dispatch in the parameter arena (before alignment).
const PARAM_SLOT_BYTES: u64 = 256;

/// Most workgroups per grid dimension that every WebGPU device accepts.
pub const MAX_GROUPS_PER_DIM: u32 = 65_535;

/// The recording state behind one lock.
struct Batch {
    /// The compute pass open on `encoder`, shared by consecutive dispatches (a pass per
    /// dispatch took about 1.3x the host time per op, `benches/gpu_matmul.rs`); ended
    /// before a copy is recorded and before the submit. Declared first so it also ends
    /// first on drop.
    pass: Option<wgpu::ComputePass<'static>>,
    encoder: Option<wgpu::CommandEncoder>,
    dispatches: usize,
    /// Host image of this batch's parameter slots, uploaded once at submit.
    params: Vec<u8>,
    in_flight: VecDeque<wgpu::SubmissionIndex>,
}

impl Batch {
    /// The pending encoder (begun if none is) with no pass open, for recording a copy.
    fn encoder(&mut self, device: &wgpu::Device) -> &mut wgpu::CommandEncoder {
        // Dropping the pass ends it: the encoder takes commands again.
        self.pass = None;
        self.encoder.get_or_insert_with(|| {
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
        })
    }

    /// The open compute pass, begun on the pending encoder if none is. WebGPU makes each
    /// dispatch its own usage scope, so wgpu still puts a barrier between a dispatch that
    /// writes a buffer and a later one that reads or writes it, as between passes.
    fn pass(&mut self, device: &wgpu::Device) -> &mut wgpu::ComputePass<'static> {
        let pass = match self.pass.take() {
            Some(pass) => pass,
            None => self
                .encoder(device)
                .begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: None,
                    timestamp_writes: None,
                })
                // The encoder stays beside the pass in this struct; `encoder()` and the
                // submit end the pass before they use the encoder again.
                .forget_lifetime(),
        };
        self.pass.insert(pass)
    }
}

/// An open wgpu device with its pool, pipeline cache and pending batch.
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    pool: Mutex<BufferPool>,
    pipelines: PipelineCache,
    batch: Mutex<Batch>,
    /// Uniform buffer holding one parameter slot per dispatch of the current batch.
    param_arena: wgpu::Buffer,
    param_slot: u64,
    /// First error reported by wgpu outside an error scope.
    error: Arc<Mutex<Option<String>>>,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuContext({})", self.describe())
    }
}

/// Preference of an adapter (higher is better); `None` when it may not be used.
fn adapter_rank(info: &wgpu::AdapterInfo, allow_software: bool) -> Option<u32> {
    let kind = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 40,
        wgpu::DeviceType::IntegratedGpu => 30,
        wgpu::DeviceType::VirtualGpu => 20,
        wgpu::DeviceType::Other => 10,
        wgpu::DeviceType::Cpu if allow_software => 0,
        wgpu::DeviceType::Cpu => return None,
    };
    // GL compute is the least capable path; prefer the native APIs.
    let api = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 2,
        wgpu::Backend::Gl => 1,
        _ => 0,
    };
    Some(kind * 4 + api)
}

fn lock<'a, T>(m: &'a Mutex<T>, what: &str) -> Result<MutexGuard<'a, T>> {
    m.lock()
        .map_err(|_| Error::Gpu(format!("{what} lock poisoned by a panic in another thread")))
}

impl GpuContext {
    /// Opens the best adapter: hardware only, or also a software one (lavapipe) when
    /// `allow_software`. Errors with the list of adapters seen when none qualifies.
    pub fn new(allow_software: bool) -> Result<Arc<GpuContext>> {
        // The native APIs only, unless WGPU_BACKEND names others: initialising GL/EGL is
        // slow and prints warnings on headless machines, and GL compute is the weakest path.
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        desc.backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let seen: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?}, {:?})", i.name, i.device_type, i.backend)
            })
            .collect();
        let best = adapters
            .into_iter()
            .filter_map(|a| adapter_rank(&a.get_info(), allow_software).map(|r| (r, a)))
            .max_by_key(|(r, _)| *r)
            .map(|(_, a)| a);
        let Some(adapter) = best else {
            let wanted = if allow_software {
                "no GPU adapter (hardware or software)"
            } else {
                "no hardware GPU adapter (software adapters such as lavapipe need XEMBODY_DEVICE=gpu-soft)"
            };
            let list = if seen.is_empty() {
                "none".to_string()
            } else {
                seen.join("; ")
            };
            return Err(Error::DeviceUnavailable(format!(
                "{wanted}; adapters seen: {list}"
            )));
        };
        let info = adapter.get_info();
        // Ask for everything the adapter offers: big models need big storage bindings.
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("xembody"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| {
            Error::DeviceUnavailable(format!("{}: request_device failed: {e}", info.name))
        })?;
        let error = Arc::new(Mutex::new(None::<String>));
        let sink = error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut slot) = sink.lock() {
                slot.get_or_insert_with(|| e.to_string());
            }
        }));
        let align = u64::from(limits.min_uniform_buffer_offset_alignment).max(16);
        let param_slot = PARAM_SLOT_BYTES.div_ceil(align) * align;
        let param_arena = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("xembody params"),
            size: param_slot * MAX_BATCH as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Arc::new(GpuContext {
            device,
            queue,
            info,
            limits,
            pool: Mutex::new(BufferPool::default()),
            pipelines: PipelineCache::default(),
            batch: Mutex::new(Batch {
                pass: None,
                encoder: None,
                dispatches: 0,
                params: Vec::new(),
                in_flight: VecDeque::new(),
            }),
            param_arena,
            param_slot,
            error,
        }))
    }

    /// Adapter name and API, e.g. "llvmpipe (LLVM 15.0.6, 256 bits), Vulkan".
    pub fn describe(&self) -> String {
        format!("{}, {:?}", self.info.name, self.info.backend)
    }

    /// The adapter's description as wgpu reports it.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// Whether this is a software rasteriser (lavapipe, SwiftShader).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// The device limits in force.
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Frees the pool's idle buffers and returns their bytes.
    pub fn release_cached(&self) -> Result<u64> {
        Ok(lock(&self.pool, "buffer pool")?.release_free())
    }

    /// Buffers created so far and idle bytes cached by the pool.
    pub fn pool_stats(&self) -> Result<(u64, u64)> {
        let pool = lock(&self.pool, "buffer pool")?;
        Ok((pool.created, pool.cached_bytes()))
    }

    /// Pipelines compiled so far.
    pub fn pipelines_compiled(&self) -> usize {
        self.pipelines.compiled()
    }

    /// Fails with the first error wgpu reported asynchronously, if any.
    pub fn check_error(&self) -> Result<()> {
        match lock(&self.error, "error slot")?.take() {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }

    /// A storage buffer of at least `len` floats, from the pool when possible.
    pub(crate) fn alloc(&self, len: usize, first_write: FirstWrite) -> Result<wgpu::Buffer> {
        self.alloc_kind(BufferKind::Storage, len, first_write)
    }

    fn alloc_kind(
        &self,
        kind: BufferKind,
        len: usize,
        first_write: FirstWrite,
    ) -> Result<wgpu::Buffer> {
        let bytes = (len as u64)
            .checked_mul(4)
            .ok_or_else(|| Error::Gpu(format!("a buffer of {len} floats overflows")))?;
        let max = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        if bytes > max || len > u32::MAX as usize {
            return Err(Error::Gpu(format!(
                "a buffer of {len} floats ({bytes} bytes) exceeds the device's largest storage binding ({max} bytes) on {}",
                self.describe()
            )));
        }
        let mut class = size_class(bytes);
        if class > max {
            // The class would overshoot the limit although the request fits: use it exactly.
            class = bytes.div_ceil(16) * 16;
        }
        let mut pool = lock(&self.pool, "buffer pool")?;
        if let Some(b) = pool.take(kind, class, first_write) {
            return Ok(b);
        }
        pool.created += 1;
        drop(pool);
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: class,
            usage: kind.usage(),
            mapped_at_creation: false,
        }))
    }

    /// Gives a storage buffer back (called when its owner drops).
    pub(crate) fn release(&self, buffer: wgpu::Buffer) {
        // A poisoned pool only means the buffer is dropped instead of reused.
        if let Ok(mut pool) = self.pool.lock() {
            pool.release(BufferKind::Storage, buffer);
        }
    }

    /// A new buffer holding `values` (written by `write_buffer` at the next submit).
    pub(crate) fn upload(&self, values: &[f32]) -> Result<wgpu::Buffer> {
        let buffer = self.alloc(values.len(), FirstWrite::Upload)?;
        if !values.is_empty() {
            self.queue
                .write_buffer(&buffer, 0, bytemuck::cast_slice(values));
        }
        Ok(buffer)
    }

    /// Records one kernel launch: `params` (the kernel's [`Uniform`] block, bound at 0),
    /// `buffers` bound at 1, 2, ... in order, and a grid of `groups` workgroups.
    pub(crate) fn dispatch<P: Uniform>(
        &self,
        key: &KernelKey,
        params: &P,
        buffers: &[&wgpu::Buffer],
        groups: [u32; 3],
    ) -> Result<()> {
        if groups.contains(&0) {
            return Ok(());
        }
        // A block of another shader would be read through the wrong struct.
        if P::SHADER != key.shader {
            return Err(Error::Gpu(format!(
                "{} {}: parameter block {} belongs to {}",
                key.shader.file_name(),
                key.entry,
                P::NAME,
                P::SHADER.file_name()
            )));
        }
        let params = bytemuck::bytes_of(params);
        let max_dim = self.limits.max_compute_workgroups_per_dimension;
        if groups.iter().any(|&g| g > max_dim) {
            return Err(Error::Gpu(format!(
                "{} {}: grid {groups:?} exceeds {max_dim} workgroups per dimension",
                key.shader.file_name(),
                key.entry
            )));
        }
        if params.len() as u64 > self.param_slot || !params.len().is_multiple_of(16) {
            return Err(Error::Gpu(format!(
                "{}: parameter block of {} bytes must be a multiple of 16 and at most {}",
                key.entry,
                params.len(),
                self.param_slot
            )));
        }
        let kernel = self.pipelines.get(&self.device, key)?;
        let mut batch = lock(&self.batch, "batch")?;
        if batch.dispatches >= MAX_BATCH {
            self.submit_locked(&mut batch)?;
        }
        let offset = batch.dispatches as u64 * self.param_slot;
        batch.params.resize(offset as usize, 0);
        batch.params.extend_from_slice(params);
        let mut entries = Vec::with_capacity(buffers.len() + 1);
        entries.push(wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &self.param_arena,
                offset,
                size: wgpu::BufferSize::new(params.len() as u64),
            }),
        });
        for (i, b) in buffers.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry {
                binding: i as u32 + 1,
                resource: b.as_entire_binding(),
            });
        }
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &kernel.layout,
            entries: &entries,
        });
        let pass = batch.pass(&self.device);
        pass.set_pipeline(&kernel.pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        batch.dispatches += 1;
        Ok(())
    }

    /// Records a buffer-to-buffer copy of `floats` values into the pending encoder.
    pub(crate) fn copy(
        &self,
        src: &wgpu::Buffer,
        src_offset: usize,
        dst: &wgpu::Buffer,
        dst_offset: usize,
        floats: usize,
    ) -> Result<()> {
        if floats == 0 {
            return Ok(());
        }
        let mut batch = lock(&self.batch, "batch")?;
        batch.encoder(&self.device).copy_buffer_to_buffer(
            src,
            src_offset as u64 * 4,
            dst,
            dst_offset as u64 * 4,
            floats as u64 * 4,
        );
        Ok(())
    }

    /// Submits everything recorded so far (without waiting for it).
    pub fn flush(&self) -> Result<()> {
        let mut batch = lock(&self.batch, "batch")?;
        self.submit_locked(&mut batch)
    }

    /// Submits the pending encoder; the batch lock is held throughout so no command can be
    /// recorded between the submit and the pool's pending-to-free move (see pool.rs).
    fn submit_locked(&self, batch: &mut Batch) -> Result<()> {
        // The open pass ends before its encoder finishes.
        batch.pass = None;
        let Some(encoder) = batch.encoder.take() else {
            return Ok(());
        };
        if !batch.params.is_empty() {
            // Executed at this submit, before the encoder's commands: exactly what they read.
            self.queue.write_buffer(&self.param_arena, 0, &batch.params);
        }
        let index = self.queue.submit(Some(encoder.finish()));
        batch.params.clear();
        batch.dispatches = 0;
        lock(&self.pool, "buffer pool")?.on_submitted();
        batch.in_flight.push_back(index);
        while batch.in_flight.len() > MAX_IN_FLIGHT {
            if let Some(oldest) = batch.in_flight.pop_front() {
                self.device
                    .poll(wgpu::PollType::Wait {
                        submission_index: Some(oldest),
                        timeout: None,
                    })
                    .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
            }
        }
        self.check_error()
    }

    /// Copies the first `len` floats of `buffer` to the host; submits and blocks.
    pub(crate) fn read(&self, buffer: &wgpu::Buffer, len: usize) -> Result<Vec<f32>> {
        if len == 0 {
            self.flush()?;
            return Ok(Vec::new());
        }
        let bytes = len as u64 * 4;
        let staging = self.alloc_kind(BufferKind::Readback, len, FirstWrite::Command)?;
        {
            let mut batch = lock(&self.batch, "batch")?;
            batch
                .encoder(&self.device)
                .copy_buffer_to_buffer(buffer, 0, &staging, 0, bytes);
            self.submit_locked(&mut batch)?;
            batch.in_flight.clear();
        }
        let (tx, rx) = std::sync::mpsc::channel();
        staging
            .slice(..bytes)
            .map_async(wgpu::MapMode::Read, move |r| {
                // The receiver outlives the poll below; a failed send cannot happen.
                let _ = tx.send(r);
            });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
        rx.recv()
            .map_err(|_| Error::Gpu("readback callback never ran".into()))?
            .map_err(|e| Error::Gpu(format!("mapping the readback buffer: {e}")))?;
        let values = {
            let view = staging
                .slice(..bytes)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("reading the mapped buffer: {e}")))?;
            bytemuck::cast_slice::<u8, f32>(&view).to_vec()
        };
        staging.unmap();
        if let Ok(mut pool) = self.pool.lock() {
            pool.release_idle(BufferKind::Readback, staging);
        }
        self.check_error()?;
        Ok(values)
    }

    /// Waits until all submitted work has finished (benchmarks use it to time kernels).
    pub fn synchronize(&self) -> Result<()> {
        self.flush()?;
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
        lock(&self.batch, "batch")?.in_flight.clear();
        self.check_error()
    }
}

/// A grid of at least `groups` workgroups laid out in x and y (each at most
/// [`MAX_GROUPS_PER_DIM`]); kernels linearise `wg.y * num_workgroups.x + wg.x` and skip
/// ids past `groups`.
pub fn grid_2d(groups: usize) -> Result<[u32; 3]> {
    let max = MAX_GROUPS_PER_DIM as usize;
    if groups <= max {
        return Ok([groups as u32, 1, 1]);
    }
    let y = groups.div_ceil(max);
    if y > max {
        return Err(Error::Gpu(format!(
            "{groups} workgroups do not fit a {max} x {max} grid"
        )));
    }
    Ok([max as u32, y as u32, 1])
}
