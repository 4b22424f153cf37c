//! What the evaluator and the renderer share: device timestamps around passes, bind-group
//! layout and entry helpers, shader modules with their compilation errors located in
//! `shaders/`, buffer size checks against the device's limits, and buffer readback.

use std::sync::Mutex;

use crate::shaders::Composed;
use crate::{Gpu, GpuError, scoped};

/// Two timestamps (the start and the end of one pass, or of several) and the buffers they are
/// resolved and read back through.
pub(crate) struct Timestamps {
    pub(crate) set: wgpu::QuerySet,
    pub(crate) resolve: wgpu::Buffer,
    pub(crate) readback: wgpu::Buffer,
    pub(crate) period_ns: f32,
}

impl Timestamps {
    /// The query set and buffers, labelled `NAME.timestamps...`; `None` when the device has no
    /// timestamp queries. Call inside an error scope.
    pub(crate) fn new(gpu: &Gpu, name: &str) -> Option<Self> {
        use wgpu::BufferUsages as U;
        let device = &gpu.device;
        let buffer = |part: &str, usage| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("{name}.{part}")),
                size: 16,
                usage,
                mapped_at_creation: false,
            })
        };
        gpu.has_timestamps().then(|| Self {
            set: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some(&format!("{name}.timestamps")),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: buffer("timestamps.resolve", U::QUERY_RESOLVE | U::COPY_SRC),
            readback: buffer("timestamps.readback", U::MAP_READ | U::COPY_DST),
            period_ns: gpu.queue.get_timestamp_period(),
        })
    }

    /// The ticks between the two timestamps of a read-back pair (16 bytes).
    pub(crate) fn ticks(raw: &[u8]) -> u64 {
        let v: Vec<u64> = bytemuck::pod_collect_to_vec(raw);
        v[1].saturating_sub(v[0])
    }

    /// Seconds of `ticks`.
    pub(crate) fn seconds(&self, ticks: u64) -> f64 {
        ticks as f64 * self.period_ns as f64 * 1e-9
    }
}

/// A bind group layout entry of a compute-only buffer.
pub(crate) fn buffer_entry(binding: u32, ty: wgpu::BufferBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
        count: None,
    }
}

/// A bind group layout entry of a uniform buffer seen by `visibility`.
pub(crate) fn uniform_entry(binding: u32, visibility: wgpu::ShaderStages) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A bind group layout entry of a read-only compute storage buffer.
pub(crate) fn storage_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only: true },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A bind group layout entry of a compute-stage 2D texture.
pub(crate) fn texture_entry(binding: u32, sample_type: wgpu::TextureSampleType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Texture {
            sample_type,
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    }
}

/// A bind group layout entry of a write-only compute-stage 2D storage texture.
pub(crate) fn storage_texture_entry(binding: u32, format: wgpu::TextureFormat) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::StorageTexture {
            access: wgpu::StorageTextureAccess::WriteOnly,
            format,
            view_dimension: wgpu::TextureViewDimension::D2,
        },
        count: None,
    }
}

/// A compute pipeline of `module`'s `entry_point` over one bind group of `layout`.
pub(crate) fn compute_pipeline(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    module: &wgpu::ShaderModule,
    entry_point: &str,
) -> wgpu::ComputePipeline {
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(layout)],
        immediate_size: 0,
    });
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: Some(&pipeline_layout),
        module,
        entry_point: Some(entry_point),
        compilation_options: Default::default(),
        cache: None,
    })
}

/// A bind group entry of a whole buffer.
pub(crate) fn entry(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry { binding, resource: buffer.as_entire_binding() }
}

/// Creates the shader module of `composed` and reports its compilation errors with the file
/// and line of `shaders/` they come from.
pub(crate) fn create_module(
    device: &wgpu::Device,
    lost: &Mutex<Option<String>>,
    composed: &Composed,
) -> Result<wgpu::ShaderModule, GpuError> {
    let mut messages = Vec::new();
    let module = scoped(device, lost, composed.label, || {
        let m = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(composed.label),
            source: wgpu::ShaderSource::Wgsl(composed.source.as_str().into()),
        });
        messages = pollster::block_on(m.get_compilation_info()).messages;
        m
    });
    let errors: Vec<String> = messages
        .iter()
        .filter(|m| m.message_type == wgpu::CompilationMessageType::Error)
        .map(|m| match m.location.and_then(|l| composed.locate(l.line_number as usize)) {
            Some((file, line)) => format!("{file}:{line}: {}", m.message),
            None => m.message.clone(),
        })
        .collect();
    if errors.is_empty() {
        module
    } else {
        Err(GpuError::Operation { what: format!("compiling {}", composed.label), why: errors.join("\n") })
    }
}

/// Checks a buffer size against the device's limits.
pub(crate) fn check_size(device: &wgpu::Device, what: &str, bytes: u64, storage: bool) -> Result<(), GpuError> {
    let l = device.limits();
    let too_large = |limit: u64, limit_name| GpuError::TooLarge { what: what.to_string(), bytes, limit, limit_name };
    if bytes > l.max_buffer_size {
        return Err(too_large(l.max_buffer_size, "max_buffer_size"));
    }
    if storage && bytes > l.max_storage_buffer_binding_size {
        return Err(too_large(l.max_storage_buffer_binding_size, "max_storage_buffer_binding_size"));
    }
    Ok(())
}

/// Maps `bytes` of `buffer` (submitted work done), copies them out and unmaps.
pub(crate) fn map_read(gpu: &Gpu, buffer: &wgpu::Buffer, bytes: u64, what: &str) -> Result<Vec<u8>, GpuError> {
    let fail = |why: String| match crate::lost_reason(&gpu.lost) {
        Some(lost) => GpuError::DeviceLost { what: what.to_string(), why: lost },
        None => GpuError::Operation { what: what.to_string(), why },
    };
    let (tx, rx) = std::sync::mpsc::channel();
    scoped(&gpu.device, &gpu.lost, what, || {
        buffer.slice(..bytes).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        })
    })?;
    gpu.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| fail(e.to_string()))?;
    rx.recv()
        .map_err(|_| fail("the map callback never ran".into()))?
        .map_err(|e| fail(format!("mapping the readback buffer: {e}")))?;
    let data = scoped(&gpu.device, &gpu.lost, what, || {
        let data = buffer.slice(..bytes).get_mapped_range().map(|v| v.to_vec());
        buffer.unmap();
        data
    })?;
    data.map_err(|e| fail(format!("reading the readback buffer: {e}")))
}
