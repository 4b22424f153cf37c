//! # btf-gpu
//!
//! The wgpu side of dynamic by-example BTF synthesis: WGSL compute and render pipelines that
//! mirror btf-core's CPU reference, file for file (`shaders/*.wgsl` <-> `btf_core::*`, composed
//! in [`shaders`], whose table lists every file and its twin). btf-core owns the math and every
//! layout the GPU reads (`btf_core::gpu_layout`); this crate uploads and dispatches.
//!
//! - [`Gpu::new`] picks an adapter ([`AdapterChoice`]: the software one, Mesa lavapipe, for
//!   tests and CI, or the high-performance one) and turns every failure (no adapter, no device)
//!   into a [`GpuError`] that says what to install or change; [`Gpu::from_wgpu`] wraps a device
//!   made elsewhere (the egui viewer's).
//! - [`Evaluator`] answers batches of [`btf_core::model::Query`] with any representation and
//!   positional source the CPU has, within the tolerances the parity tests of the `tests/`
//!   package name:
//!   - [`Evaluator::new`]: a neural model (Triple Plane or NeuMIP-like), f_U tiled, the twin of
//!     `BtfModel::eval_batch`;
//!   - [`Evaluator::with_synthesis`]: f_U synthesized by a `btf_core::synth::Synthesizer`
//!     (tiling, linear, histogram-preserving, hex-tiling, quilting), the twin of
//!     `NeuralModel::eval_batch_with`;
//!   - [`Evaluator::with_pca`]: the PCA-K baseline (`btf_core::model::pca::PcaModel`);
//!   - [`Evaluator::with_options`]: either neural case with [`EvalOptions`], e.g. the f16 fast
//!     path ([`PlanePrecision::F16`]: feature planes stored as binary16, arithmetic in f32; its
//!     accuracy cost is measured in docs/BENCHMARKS.md), or the hardware-filtered fast path
//!     ([`FetchPath::Hardware`]: tiled f_U, f_H and f_D as textures through a linear sampler,
//!     weights quantized by the hardware; format [`hardware_texture_format`]; measured cost in
//!     docs/BENCHMARKS.md). Every other constructor is the exact path: the four taps of every
//!     plane fetch weighted in f32, never by hardware filtering.
//!
//!   [`Evaluator::eval_timed`] adds the device's timestamps (`btf bench --gpu`). Validation
//!   errors, out-of-memory and a lost device come back as [`GpuError`]s, never as panics.
//! - [`Renderer`] renders a mesh (`btf_core::render::Mesh`: built-in plane, sphere, cloth or a
//!   glTF file) with a neural model, f_U tiled or synthesized by any method the evaluator
//!   supports: a G-buffer raster pass, a compute shading pass composed from the evaluator's
//!   shader, a tonemap pass ([`renderer`] explains the design). [`Renderer::encode`] records
//!   into an application's encoder (the egui viewer, through [`Gpu::from_wgpu`],
//!   [`required_features`] and [`required_limits`]); [`Renderer::render`] reads a [`Frame`]
//!   back.
//!
//! Evaluating a batch of queries on the software adapter and checking it against the CPU
//! (this runs as a doc test; without a Vulkan driver it fails saying what to install, unless
//! `BTF_SKIP_GPU=1` asks to skip GPU work, as in the rest of the workspace):
//!
//! ```
//! use btf_core::model::{neural::{NeuralConfig, NeuralModel}, BtfModel, Query};
//! use btf_core::{position::PlanePoint, Direction};
//! use btf_gpu::{AdapterChoice, Evaluator, Gpu};
//!
//! let gpu = match Gpu::new(AdapterChoice::Software) {
//!     Ok(gpu) => gpu,
//!     Err(e) if std::env::var("BTF_SKIP_GPU").is_ok_and(|v| v == "1") => {
//!         eprintln!("BTF_SKIP_GPU=1, skipping: {e}");
//!         return Ok(());
//!     }
//!     Err(e) => return Err(e.into()),
//! };
//! // The default Triple Plane shape, freshly initialised: 16 x 16 texels of f_U.
//! let model = NeuralModel::new(NeuralConfig::triple_plane(), 16, 16, glam::Vec3::splat(0.3), 1)?;
//! let evaluator = Evaluator::new(&gpu, &model)?;
//! let view = Direction::from_spherical_deg(30.0, 0.0)?;
//! let light = Direction::from_spherical_deg(45.0, 120.0)?;
//! let queries: Vec<Query> = (0..256)
//!     .map(|i| Query::new(PlanePoint::from_uv(glam::Vec2::new(i as f32 / 256.0, 0.7)), view, light))
//!     .collect();
//! let rgb = evaluator.eval(&queries)?;
//! let mut cpu = vec![glam::Vec3::ZERO; queries.len()];
//! model.eval_batch(&queries, &mut cpu);
//! // Rounding and WGSL's atan2 only (the parity tests bound each stage far tighter).
//! let worst = rgb.iter().zip(&cpu).map(|(g, c)| (*g - *c).abs().max_element()).fold(0.0, f32::max);
//! assert!(worst < 1e-4, "GPU and CPU differ by {worst}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Examples, each also run by a test of the `tests/` package on the software adapter:
//! `examples/eval_batch.rs` (the same with 2^18 queries anywhere on the infinite plane and the
//! timestamps; `cargo run -p btf-gpu --example eval_batch`) and `examples/render_mesh.rs`
//! (renders the cloth with histogram-preserving blending to a PNG:
//! `cargo run -p btf-gpu --example render_mesh -- out.png 320x240`).

use std::sync::{Arc, Mutex};

pub mod bench;
pub mod demo;
mod evaluator;
pub mod forward;
pub mod renderer;
mod resources;
pub mod shaders;
#[cfg(feature = "stage-debug")]
pub mod stages;
pub mod timing;

pub use evaluator::{EvalOptions, Evaluator, Timed, hardware_texture_format};
pub use forward::{ForwardMaterial, forward_layout};
pub use renderer::{Frame, RenderPath, Renderer};
pub use shaders::{FetchPath, MlpMemory, MlpParams, PlanePrecision};

/// The features this crate uses when the adapter has them: GPU timestamps
/// (`wgpu::Features::TIMESTAMP_QUERY`, for [`Evaluator::eval_timed`] and
/// [`Renderer::last_gpu_seconds`]) and filterable f32 textures
/// (`wgpu::Features::FLOAT32_FILTERABLE`, for the hardware-filtered fast path
/// [`FetchPath::Hardware`] in Rgba32Float; without it that path falls back to Rgba16Float) and
/// f16 shader arithmetic (`wgpu::Features::SHADER_F16`, for the f16 MLP,
/// `btf_core::model::mlp::MlpArith::F16`; without it that option is refused); nothing else
/// beyond WebGPU's baseline. [`Gpu::new`] requests these; an embedding application
/// (eframe) should request them on its own device.
pub fn required_features(adapter: &wgpu::Adapter) -> wgpu::Features {
    adapter.features()
        & (wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::FLOAT32_FILTERABLE | wgpu::Features::SHADER_F16)
}

/// The limits this crate needs: WebGPU's defaults at the adapter's alignment, and
/// `max_color_attachment_bytes_per_sample` raised to the G-buffer's
/// [`renderer::GBUFFER_BYTES_PER_SAMPLE`] (48) when the adapter allows it (every Vulkan, Metal
/// and D3D12 adapter does; WebGPU's default is 32). A device without it gets a clear
/// [`GpuError::Unsupported`] from [`Renderer::new`]; the evaluator does not need it.
pub fn required_limits(adapter: &wgpu::Adapter) -> wgpu::Limits {
    let available = adapter.limits();
    let mut limits = wgpu::Limits::default().using_resolution(available.clone());
    if available.max_color_attachment_bytes_per_sample >= renderer::GBUFFER_BYTES_PER_SAMPLE {
        limits.max_color_attachment_bytes_per_sample =
            limits.max_color_attachment_bytes_per_sample.max(renderer::GBUFFER_BYTES_PER_SAMPLE);
    }
    limits
}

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

/// An adapter, its device and queue. Cloning shares the same device (wgpu handles are
/// reference-counted).
#[derive(Clone)]
pub struct Gpu {
    /// The adapter's description (name, backend, type, driver).
    pub info: wgpu::AdapterInfo,
    /// The adapter (`None` for a device made elsewhere, [`Gpu::from_wgpu`]).
    pub adapter: Option<wgpu::Adapter>,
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
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("btf.device"),
            required_features: required_features(&adapter),
            required_limits: required_limits(&adapter),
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
        Ok(Self { info, adapter: Some(adapter), device, queue, lost })
    }

    /// Wraps a device made elsewhere (eframe's `RenderState`: `adapter.get_info()`, `device`,
    /// `queue`). Request [`required_features`] and [`required_limits`] of its adapter when
    /// creating it, or [`Renderer::new`] may report the G-buffer as unsupported. Sets the
    /// device-lost callback (so errors say the device was lost) but leaves the application's
    /// uncaptured-error handler alone: this crate runs every operation inside error scopes.
    pub fn from_wgpu(adapter_info: wgpu::AdapterInfo, device: wgpu::Device, queue: wgpu::Queue) -> Gpu {
        let lost = Arc::new(Mutex::new(None));
        let record = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut l) = record.lock() {
                *l = Some(format!("{reason:?}: {message}"));
            }
        });
        Gpu { info: adapter_info, adapter: None, device, queue, lost }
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
