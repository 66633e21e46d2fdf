//! Compute pipelines compiled once per (shader family, entry point, specialisation).

use super::shader_source::{specialise, Shader, Specialisation};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Identifies one compiled kernel.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct KernelKey {
    /// The WGSL file.
    pub shader: Shader,
    /// The `@compute` entry point.
    pub entry: &'static str,
    /// Constants and flags the source is specialised with.
    pub spec: Specialisation,
}

/// A compiled kernel and the layout of its bind group 0.
pub struct Kernel {
    /// The pipeline.
    pub pipeline: wgpu::ComputePipeline,
    /// Its (derived) bind group layout.
    pub layout: wgpu::BindGroupLayout,
}

/// The cache; compilation happens under its lock, so each kernel compiles exactly once.
#[derive(Default)]
pub struct PipelineCache {
    pipelines: Mutex<HashMap<KernelKey, Arc<Kernel>>>,
}

impl PipelineCache {
    /// The pipeline for `key`, compiling it on first use.
    pub fn get(&self, device: &wgpu::Device, key: &KernelKey) -> Result<Arc<Kernel>> {
        let mut map = self
            .pipelines
            .lock()
            .map_err(|_| Error::Gpu("pipeline cache lock poisoned".into()))?;
        if let Some(p) = map.get(key) {
            return Ok(p.clone());
        }
        let source = specialise(key.shader, &key.spec)?;
        // Catch shader and pipeline validation errors here, naming the kernel, instead of
        // letting them surface later through the uncaptured-error handler.
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(key.shader.file_name()),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(key.entry),
            layout: None,
            module: &module,
            entry_point: Some(key.entry),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            cache: None,
        });
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!(
                "compiling {} entry {} ({:?}): {err}",
                key.shader.file_name(),
                key.entry,
                key.spec
            )));
        }
        let layout = pipeline.get_bind_group_layout(0);
        let kernel = Arc::new(Kernel { pipeline, layout });
        map.insert(key.clone(), kernel.clone());
        Ok(kernel)
    }

    /// Number of pipelines compiled so far.
    pub fn compiled(&self) -> usize {
        self.pipelines.lock().map(|m| m.len()).unwrap_or(0)
    }
}
