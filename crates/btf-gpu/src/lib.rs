//! # btf-gpu
//!
//! The wgpu side of dynamic by-example BTF synthesis: WGSL compute and render pipelines that
//! mirror btf-core's CPU reference, file for file (`shaders/*.wgsl` <-> `btf_core::*`).
//!
//! This crate starts with the device context every pipeline shares: [`Gpu::new`] picks an
//! adapter ([`AdapterChoice`]), and turns every failure (no adapter, no device) into a
//! [`GpuError`] that says what to install or change.
//!
//! ```no_run
//! let gpu = btf_gpu::Gpu::new(btf_gpu::AdapterChoice::Software)?;
//! println!("running on {}", gpu.describe());
//! # Ok::<(), btf_gpu::GpuError>(())
//! ```

/// Everything that can go wrong on the GPU side.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No adapter matched the request.
    #[error(
        "no {wanted} GPU adapter found ({why}). For the software adapter on Debian, install \
         `mesa-vulkan-drivers libvulkan1` (Mesa's lavapipe)"
    )]
    NoAdapter {
        /// What was asked for.
        wanted: &'static str,
        /// wgpu's message.
        why: String,
    },
    /// The software adapter was asked for, but wgpu returned a hardware one.
    #[error("asked for the software (CPU) adapter, got '{name}' ({device_type:?})")]
    NotSoftware {
        /// The adapter's name.
        name: String,
        /// Its type.
        device_type: wgpu::DeviceType,
    },
    /// The adapter refused to create a device.
    #[error("could not create a device on '{adapter}': {why}")]
    NoDevice {
        /// The adapter's name.
        adapter: String,
        /// wgpu's message.
        why: String,
    },
    /// A GPU operation failed (validation, out of memory, lost device).
    #[error("GPU operation '{what}' failed: {why}")]
    Operation {
        /// What was being done.
        what: String,
        /// The error.
        why: String,
    },
}

/// Which adapter to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// The software fallback adapter (Mesa lavapipe on Linux), checked to be a CPU device:
    /// what tests and CI use.
    Software,
    /// The high-performance hardware adapter, falling back to whatever exists.
    HighPerformance,
}

/// An adapter, its device and queue.
pub struct Gpu {
    /// The adapter's description (name, backend, type, driver).
    pub info: wgpu::AdapterInfo,
    /// The adapter.
    pub adapter: wgpu::Adapter,
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
}

impl Gpu {
    /// Opens an adapter and device. Blocks (wgpu's futures resolve immediately on native).
    pub fn new(choice: AdapterChoice) -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let (software, wanted) = match choice {
            AdapterChoice::Software => (true, "software (fallback)"),
            AdapterChoice::HighPerformance => (false, "high-performance"),
        };
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: software,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(|e| GpuError::NoAdapter { wanted, why: e.to_string() })?;
        let info = adapter.get_info();
        if software && info.device_type != wgpu::DeviceType::Cpu {
            return Err(GpuError::NotSoftware { name: info.name, device_type: info.device_type });
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("btf.device"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::default().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoDevice { adapter: info.name.clone(), why: e.to_string() })?;
        Ok(Self { info, adapter, device, queue })
    }

    /// "name (backend, type)".
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.backend, self.info.device_type)
    }

    /// True for a CPU (software) adapter: its timings are never GPU performance figures.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }
}
