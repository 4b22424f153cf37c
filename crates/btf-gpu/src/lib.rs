//! # btf-gpu
//!
//! The wgpu side of dynamic by-example BTF synthesis: WGSL compute (and later render)
//! pipelines that mirror btf-core's CPU reference, file for file (`shaders/*.wgsl` <->
//! `btf_core::*`, composed in [`shaders`]).
//!
//! - [`Gpu::new`] picks an adapter ([`AdapterChoice`]) and turns every failure (no adapter, no
//!   device) into a [`GpuError`] that says what to install or change.
//! - [`Evaluator`] answers batches of [`btf_core::model::Query`] with a neural model (Triple
//!   Plane or NeuMIP-like, the positional plane tiled), like the CPU's
//!   `BtfModel::eval_batch`, within the tolerances the parity tests of the `tests/` package
//!   name (the four taps of every plane fetch are weighted in f32, never by hardware filtering).
//!   Validation errors, out-of-memory and a lost device come back as [`GpuError`]s, never as
//!   panics.
//!
//! ```no_run
//! use btf_core::model::{neural::{NeuralConfig, NeuralModel}, BtfModel, Query};
//! use btf_core::{position::PlanePoint, Direction};
//!
//! let gpu = btf_gpu::Gpu::new(btf_gpu::AdapterChoice::Software)?;
//! let model = NeuralModel::new(NeuralConfig::triple_plane(), 16, 16, glam::Vec3::splat(0.3), 1)?;
//! let evaluator = btf_gpu::Evaluator::new(&gpu, &model)?;
//! let view = Direction::from_spherical_deg(30.0, 0.0)?;
//! let light = Direction::from_spherical_deg(45.0, 120.0)?;
//! let queries = vec![Query::new(PlanePoint::from_uv(glam::Vec2::new(0.3, 0.7)), view, light); 4];
//! let rgb = evaluator.eval(&queries)?;
//! let mut cpu = vec![glam::Vec3::ZERO; queries.len()];
//! model.eval_batch(&queries, &mut cpu);
//! assert!((rgb[0] - cpu[0]).abs().max_element() < 1e-4);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The same code runs as `examples/eval_batch.rs` (`cargo run -p btf-gpu --example eval_batch`),
//! which a test of the `tests/` package runs on the software adapter.

use std::sync::{Arc, Mutex};

mod evaluator;
pub mod shaders;
#[cfg(feature = "stage-debug")]
pub mod stages;

pub use evaluator::{Evaluator, Timed};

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
    /// A GPU operation failed validation or hit an internal error of the driver.
    #[error("GPU operation '{what}' failed: {why}")]
    Operation {
        /// What was being done.
        what: String,
        /// The error.
        why: String,
    },
    /// The device ran out of memory.
    #[error("out of GPU memory during '{what}': {why}")]
    OutOfMemory {
        /// What was being done.
        what: String,
        /// wgpu's message.
        why: String,
    },
    /// The device was lost (driver reset, removal, or destroyed); make a new [`Gpu`].
    #[error("the GPU device was lost during '{what}': {why}")]
    DeviceLost {
        /// What was being done.
        what: String,
        /// The reason reported by the driver.
        why: String,
    },
    /// A buffer would exceed a limit of this device.
    #[error("{what} needs {bytes} bytes, more than this device's limit of {limit} ({limit_name})")]
    TooLarge {
        /// Which buffer.
        what: String,
        /// Its size.
        bytes: u64,
        /// The limit.
        limit: u64,
        /// The limit's name in `wgpu::Limits`.
        limit_name: &'static str,
    },
    /// The model or request is outside what the GPU path supports.
    #[error("not supported on the GPU: {0}")]
    Unsupported(String),
    /// The model failed btf-core's checks.
    #[error(transparent)]
    Model(#[from] btf_core::Error),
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
    /// Set by the device-lost callback: the reason.
    lost: Arc<Mutex<Option<String>>>,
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
        // GPU timestamps when the adapter has them (for `Evaluator::eval_timed`); nothing else
        // beyond WebGPU's baseline.
        let optional = wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("btf.device"),
            required_features: adapter.features() & optional,
            required_limits: wgpu::Limits::default().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoDevice { adapter: info.name.clone(), why: e.to_string() })?;
        let lost = Arc::new(Mutex::new(None));
        let record = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut l) = record.lock() {
                *l = Some(format!("{reason:?}: {message}"));
            }
        });
        // Every operation of this crate runs inside error scopes ([`scoped`]); anything that
        // escapes them is reported here instead of wgpu's default panic.
        device.on_uncaptured_error(Arc::new(|e| eprintln!("btf-gpu: uncaptured wgpu error: {e}")));
        Ok(Self { info, adapter, device, queue, lost })
    }

    /// Why the device was lost, if it was.
    pub fn lost_reason(&self) -> Option<String> {
        lost_reason(&self.lost)
    }

    /// True when the device can write GPU timestamps (`wgpu::Features::TIMESTAMP_QUERY`).
    pub fn has_timestamps(&self) -> bool {
        self.device.features().contains(wgpu::Features::TIMESTAMP_QUERY)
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

fn lost_reason(lost: &Mutex<Option<String>>) -> Option<String> {
    lost.lock().ok().and_then(|l| l.clone())
}

/// Runs `f` inside out-of-memory, validation and internal error scopes and turns what they
/// caught into a [`GpuError`] (a lost device wins over the error it causes).
pub(crate) fn scoped<T>(
    device: &wgpu::Device,
    lost: &Mutex<Option<String>>,
    what: &str,
    f: impl FnOnce() -> T,
) -> Result<T, GpuError> {
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let internal = device.push_error_scope(wgpu::ErrorFilter::Internal);
    let out = f();
    let errors =
        [pollster::block_on(internal.pop()), pollster::block_on(validation.pop()), pollster::block_on(oom.pop())];
    if let Some(why) = lost_reason(lost) {
        return Err(GpuError::DeviceLost { what: what.to_string(), why });
    }
    match errors.into_iter().flatten().next() {
        None => Ok(out),
        Some(e @ wgpu::Error::OutOfMemory { .. }) => {
            Err(GpuError::OutOfMemory { what: what.to_string(), why: e.to_string() })
        }
        Some(e) => Err(GpuError::Operation { what: what.to_string(), why: e.to_string() }),
    }
}
