//! Tensors: shapes, devices, the op set and reverse-mode autograd.
//!
//! A [`Tensor`] is an immutable f32 array, row-major and always contiguous, shared behind
//! an `Arc`. Every op is declared once here (shape checks, autograd recording) and runs
//! on the device of its operands through [`crate::backend::Storage`]. Backward rules live
//! in [`backprop`], written in tensor ops, so gradients run where the forward ran.

mod attention;
pub mod backprop;
pub mod device;
mod eigh;
mod elementwise;
mod layout;
mod matmul;
mod nn_ops;
mod optim_ops;
mod reduce;
mod sampling;
pub mod shape;

pub use backprop::Grads;
pub use device::Device;
pub use eigh::EIGH_GAP_REL;

use crate::backend::Storage;
use crate::error::{Error, Result};
use backprop::Op;
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Identity of a tensor node in the autograd graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TensorId(u64);

impl TensorId {
    fn fresh() -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(1);
        TensorId(NEXT.fetch_add(1, Ordering::Relaxed))
    }
}

/// An immutable f32 array on a device, optionally recording how it was computed.
#[derive(Clone)]
pub struct Tensor(Arc<TensorInner>);

struct TensorInner {
    id: TensorId,
    storage: Arc<Storage>,
    shape: Vec<usize>,
    device: Device,
    /// How this tensor was computed, kept only when some input needs a gradient.
    op: Option<Op>,
    /// A leaf created by [`Tensor::var`].
    is_var: bool,
}

thread_local! {
    static GRAD_ENABLED: Cell<bool> = const { Cell::new(true) };
}

// Generation's product mode, next to no_grad (the flag belongs to the CPU matmul).
pub use crate::backend::cpu::row_independent;

/// Runs `f` without recording the autograd graph (used by backward and optimisers).
pub fn no_grad<T>(f: impl FnOnce() -> T) -> T {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            GRAD_ENABLED.with(|g| g.set(self.0));
        }
    }
    let _restore = Restore(GRAD_ENABLED.with(|g| g.replace(false)));
    f()
}

/// Whether an op on `inputs` records itself for backward: gradients are enabled on this
/// thread and some input tracks them.
fn records(inputs: &[&Tensor]) -> bool {
    grad_enabled() && inputs.iter().any(|t| t.tracks_grad())
}

fn grad_enabled() -> bool {
    GRAD_ENABLED.with(|g| g.get())
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Tensor({:?}, {}, {})",
            self.shape(),
            self.device().describe(),
            if self.tracks_grad() {
                "grad"
            } else {
                "no grad"
            }
        )
    }
}

impl Tensor {
    fn from_storage(storage: Storage, shape: Vec<usize>, device: Device, op: Option<Op>) -> Self {
        Tensor::from_shared(Arc::new(storage), shape, device, op)
    }

    fn from_shared(
        storage: Arc<Storage>,
        shape: Vec<usize>,
        device: Device,
        op: Option<Op>,
    ) -> Self {
        let op = if grad_enabled() { op } else { None };
        Tensor(Arc::new(TensorInner {
            id: TensorId::fresh(),
            storage,
            shape,
            device,
            op,
            is_var: false,
        }))
    }

    /// A result computed from `inputs`: records `op` only if some input tracks a gradient.
    fn derived(
        storage: Storage,
        shape: Vec<usize>,
        device: &Device,
        inputs: &[&Tensor],
        op: impl FnOnce() -> Op,
    ) -> Self {
        Tensor::derived_shared(Arc::new(storage), shape, device, inputs, op)
    }

    /// Like [`Tensor::derived`] for a result that shares its input's buffer (reshape).
    fn derived_shared(
        storage: Arc<Storage>,
        shape: Vec<usize>,
        device: &Device,
        inputs: &[&Tensor],
        op: impl FnOnce() -> Op,
    ) -> Self {
        let record = records(inputs);
        Tensor::from_shared(
            storage,
            shape,
            device.clone(),
            if record { Some(op()) } else { None },
        )
    }

    /// A tensor holding `values` in row-major order with `shape`.
    pub fn from_vec(values: Vec<f32>, shape: &[usize], device: &Device) -> Result<Tensor> {
        if values.len() != shape::numel(shape) {
            return Err(Error::shape(
                "from_vec",
                format!(
                    "{} values do not fill shape {:?} ({} elements)",
                    values.len(),
                    shape,
                    shape::numel(shape)
                ),
            ));
        }
        let storage = Storage::from_vec(values, device)?;
        Ok(Tensor::from_storage(
            storage,
            shape.to_vec(),
            device.clone(),
            None,
        ))
    }

    /// A leaf that needs a gradient: `loss.backward()` reports d loss / d this.
    pub fn var(values: Vec<f32>, shape: &[usize], device: &Device) -> Result<Tensor> {
        let t = Tensor::from_vec(values, shape, device)?;
        Ok(t.into_var())
    }

    /// The same values as a fresh gradient-needing leaf.
    pub fn into_var(self) -> Tensor {
        Tensor(Arc::new(TensorInner {
            id: TensorId::fresh(),
            storage: self.0.storage.clone(),
            shape: self.0.shape.clone(),
            device: self.0.device.clone(),
            op: None,
            is_var: true,
        }))
    }

    /// A scalar (shape `[]`).
    pub fn scalar(value: f32, device: &Device) -> Result<Tensor> {
        Tensor::from_vec(vec![value], &[], device)
    }

    /// `shape` filled with `value`.
    pub fn full(value: f32, shape: &[usize], device: &Device) -> Result<Tensor> {
        let storage = Storage::full(shape::numel(shape), value, device)?;
        Ok(Tensor::from_storage(
            storage,
            shape.to_vec(),
            device.clone(),
            None,
        ))
    }

    /// `shape` filled with zeros.
    pub fn zeros(shape: &[usize], device: &Device) -> Result<Tensor> {
        Tensor::full(0.0, shape, device)
    }

    /// `shape` filled with ones.
    pub fn ones(shape: &[usize], device: &Device) -> Result<Tensor> {
        Tensor::full(1.0, shape, device)
    }

    /// Zeros with this tensor's shape and device.
    pub fn zeros_like(&self) -> Result<Tensor> {
        Tensor::zeros(self.shape(), self.device())
    }

    /// Ones with this tensor's shape and device.
    pub fn ones_like(&self) -> Result<Tensor> {
        Tensor::ones(self.shape(), self.device())
    }

    /// The tensor's shape.
    pub fn shape(&self) -> &[usize] {
        &self.0.shape
    }

    /// Number of axes.
    pub fn rank(&self) -> usize {
        self.0.shape.len()
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        shape::numel(&self.0.shape)
    }

    /// Size of one axis, or an error naming `op` if the axis does not exist.
    pub fn dim(&self, axis: usize) -> Result<usize> {
        self.0.shape.get(axis).copied().ok_or_else(|| Error::Axis {
            op: "dim",
            axis,
            shape: self.0.shape.clone(),
        })
    }

    /// The device holding the values.
    pub fn device(&self) -> &Device {
        &self.0.device
    }

    /// This node's identity in the autograd graph.
    pub fn id(&self) -> TensorId {
        self.0.id
    }

    /// Whether gradients flow to or through this tensor.
    pub fn tracks_grad(&self) -> bool {
        self.0.is_var || self.0.op.is_some()
    }

    /// Whether this is a gradient-needing leaf made by [`Tensor::var`].
    pub fn is_var(&self) -> bool {
        self.0.is_var
    }

    /// The same values with no autograd history and no gradient.
    pub fn detach(&self) -> Tensor {
        if !self.tracks_grad() {
            return self.clone();
        }
        Tensor(Arc::new(TensorInner {
            id: TensorId::fresh(),
            storage: self.0.storage.clone(),
            shape: self.0.shape.clone(),
            device: self.0.device.clone(),
            op: None,
            is_var: false,
        }))
    }

    /// Copies the values to the host, row-major (waits for the device).
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        self.0.storage.to_vec()
    }

    /// The single value of a one-element tensor.
    pub fn item(&self) -> Result<f32> {
        if self.numel() != 1 {
            return Err(Error::shape(
                "item",
                format!(
                    "tensor of shape {:?} has {} elements, not 1",
                    self.shape(),
                    self.numel()
                ),
            ));
        }
        Ok(self.to_vec()?[0])
    }

    /// The same values on `device` (a copy; no autograd history is kept across devices).
    pub fn to_device(&self, device: &Device) -> Result<Tensor> {
        if self.device().same(device) {
            return Ok(self.clone());
        }
        let t = Tensor::from_vec(self.to_vec()?, self.shape(), device)?;
        Ok(if self.is_var() { t.into_var() } else { t })
    }

    pub(crate) fn storage(&self) -> &Storage {
        &self.0.storage
    }

    /// The storage, writable, when this tensor is its only holder and records no graph
    /// (None otherwise): lets an owner such as a KV cache or a gradient sum update a
    /// buffer in place without breaking the immutability any other holder relies on.
    pub(crate) fn storage_mut(&mut self) -> Option<&mut Storage> {
        if self.tracks_grad() {
            return None;
        }
        let inner = Arc::get_mut(&mut self.0)?;
        Arc::get_mut(&mut inner.storage)
    }

    /// The storage itself, without a copy when this tensor is its only holder.
    pub(crate) fn into_storage(self) -> Result<Storage> {
        match Arc::try_unwrap(self.0) {
            Ok(inner) => match Arc::try_unwrap(inner.storage) {
                Ok(storage) => Ok(storage),
                Err(shared) => shared.to_device(&inner.device),
            },
            Err(shared) => shared.storage.to_device(&shared.device),
        }
    }

    pub(crate) fn op(&self) -> Option<&Op> {
        self.0.op.as_ref()
    }

    /// Errors unless `other` is on the same device as `self`.
    pub(crate) fn same_device(&self, op: &'static str, other: &Tensor) -> Result<()> {
        if self.device().same(other.device()) {
            Ok(())
        } else {
            Err(Error::DeviceMismatch {
                op,
                lhs: self.device().describe(),
                rhs: other.device().describe(),
            })
        }
    }

    /// Errors unless `axis < rank`.
    pub(crate) fn check_axis(&self, op: &'static str, axis: usize) -> Result<()> {
        if axis < self.rank() {
            Ok(())
        } else {
            Err(Error::Axis {
                op,
                axis,
                shape: self.shape().to_vec(),
            })
        }
    }
}
