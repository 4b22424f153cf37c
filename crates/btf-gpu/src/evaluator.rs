//! The compute evaluator: batches of queries -> RGB with a model, on any wgpu adapter.
//!
//! [`Evaluator::new`] packs a neural model (`btf_core::gpu_layout::GpuNeuralData`), uploads its
//! planes as a storage buffer of f32 and its MLP's parameters as a uniform array where they fit
//! (else a storage buffer: [`MlpParams`], [`EvalOptions::mlp_memory`]) and builds the
//! pipeline of the composed shader ([`crate::shaders::eval_shader`], entry `eval_main`, one
//! query per invocation).
//! [`Evaluator::with_synthesis`] does the same with f_U synthesized by a
//! `btf_core::synth::Synthesizer`, any of its five methods (its derived data, or the quilt,
//! appended to the planes buffer). [`Evaluator::with_pca`] uploads a PCA-K model
//! (`GpuPcaData`: coefficient plane, mean and basis ABRDFs, fitted flags and the measured
//! directions, all in the planes buffer) with its own shader ([`crate::shaders::pca_shader`],
//! entry `pca_main`) and the same bindings, so chunking, readback, error scopes and timestamps
//! are one code path for every representation. Rejected: a separate `PcaEvaluator` type, which
//! would duplicate that path for a different uniform (the one difference, written per
//! dispatch).
//! [`Evaluator::eval`] cuts the batch into chunks of at most [`Evaluator::chunk_len`] queries,
//! and per chunk uploads the queries, dispatches, copies the output to a mappable buffer and
//! reads it back.
//!
//! Why storage buffers and not textures: the exact path weights the 4 texels of every fetch in
//! f32 in the shader (hardware bilinear weights are often 8-bit), so nothing is gained from a
//! sampler, and storage has no format, size or channel-count restrictions (a plane of 8 or 64
//! channels is one array).
//!
//! **The hardware-filtered fast path** ([`EvalOptions`] with [`FetchPath::Hardware`]): f_U,
//! f_H and f_D are also uploaded as 2D array textures (ceil(C / 4) RGBA layers each,
//! `btf_core::gpu_layout::plane_texture_layers`) and sampled with linear samplers (Repeat for
//! f_U at the query's fraction, ClampToEdge for f_H and f_D) by `shaders/plane_texture.wgsl`.
//! The texture format is [`hardware_texture_format`]: Rgba32Float when the device has
//! `wgpu::Features::FLOAT32_FILTERABLE` (requested by [`crate::Gpu::new`] when the adapter has
//! it) and f32 planes were asked for, else Rgba16Float (f32 is not filterable without that
//! feature; the fallback also rounds the features to binary16). Parity is lost by the sampler's
//! sub-texel weights (often 8 bits); the cost is measured in `tests/tests/gpu_hw_filter.rs`.
//! Tiled f_U only: with a synthesis method (pyramid fetches) it is [`GpuError::Unsupported`]
//! for now (the pyramids would need mip levels with exact window means and explicit LODs).
//!
//! **The f16 fast path** ([`EvalOptions`] with [`PlanePrecision::F16`], through
//! [`Evaluator::with_options`]): the feature planes are also uploaded as binary16 pairs
//! (`btf_core::gpu_layout::pack_f16_pairs`, binding `PLANES_F16`) and every feature fetch reads
//! those, unpacked to f32 (`unpack2x16float`, core WGSL: no `SHADER_F16` needed); arithmetic,
//! the MLP weights and a method's tables stay f32. The f32 buffer stays bound for those tables,
//! so this path costs memory (1.5x the planes) to halve the bytes each fetch reads. Every other
//! constructor is the exact f32 path. The accuracy cost is measured in `tests/tests/gpu_f16.rs`
//! and reported in docs/BENCHMARKS.md.
//!
//! Every wgpu call runs inside error scopes ([`crate::scoped`]): validation errors, out of
//! memory and a lost device are [`GpuError`]s, never panics. Chunks are processed one after
//! another (upload, dispatch, readback), behind a lock so that `eval` may be called from
//! several threads; rejected for now: double-buffered chunks overlapping upload and compute,
//! which would only matter on real GPUs where readback, not compute, is the bottleneck of this
//! path (a renderer reads nothing back).

use std::sync::{Arc, Mutex};

use btf_core::gpu_layout::{
    GpuEvalParams, GpuMlpLayers, GpuNeural, GpuNeuralData, GpuPca, GpuPcaData, GpuPcaParams, GpuQuery, GpuSynth,
    pack_f16_pairs,
};
use btf_core::model::neural::NeuralModel;
use btf_core::model::pca::PcaModel;
use btf_core::model::{PositionalFeatures, Query};
use btf_core::synth::{SynthMethod, Synthesizer};
use glam::Vec3;

use crate::resources::{Timestamps, buffer_entry, check_size, compute_pipeline, create_module, entry};
use crate::shaders::{
    self, Composed, EVAL_WORKGROUP_SIZE, FetchPath, MAX_UNIFORM_MLP_BYTES, MlpMemory, MlpParams, PlanePrecision,
    PositionalSource, ShaderOptions, binding,
};
use crate::{Gpu, GpuError, scoped};
use btf_core::model::mlp::MlpArith;

/// Queries per dispatch at most (12 MiB of queries, 4 MiB of output).
const MAX_CHUNK: usize = 1 << 18;

/// How [`Evaluator::with_options`] builds an evaluator beyond its model and f_U source. The
/// default is the exact path (what [`Evaluator::new`] and [`Evaluator::with_synthesis`] build).
#[non_exhaustive]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EvalOptions {
    /// How the feature planes are stored and read: [`PlanePrecision::F32`] (exact, default) or
    /// [`PlanePrecision::F16`] (the fast path, see the module docs). With
    /// [`FetchPath::Hardware`], F16 asks for Rgba16Float textures.
    pub precision: PlanePrecision,
    /// How bilinear plane fetches are filtered: [`FetchPath::Exact`] (4 taps weighted in f32,
    /// default) or [`FetchPath::Hardware`] (textures and a linear sampler, tiled f_U only; see
    /// the module docs).
    pub fetch: FetchPath,
    /// The MLP's arithmetic: [`MlpArith::F32`] (default), [`MlpArith::Int8`]
    /// (`shaders/int8.wgsl`: `dot4I8Packed` over 8-bit weights and 8-bit inputs, the twin of
    /// `btf_core::model::mlp::int8::QuantizedMlp::eval_one`) or [`MlpArith::F16`]
    /// (`shaders/mlp_f16.wgsl`, the twin of `btf_core::model::mlp::f16::HalfMlp::eval_one`;
    /// needs a device with `wgpu::Features::SHADER_F16`, which [`crate::Gpu::new`] requests where
    /// the adapter has it). Neural models only.
    pub mlp: MlpArith,
    /// Where the MLP's parameters live: [`MlpMemory::Auto`] (default: uniform memory where
    /// they fit, [`crate::shaders::MAX_UNIFORM_MLP_BYTES`] and the device's
    /// `max_uniform_buffer_binding_size`, else a storage buffer), or either forced (for
    /// `btf bench --gpu`'s comparison).
    pub mlp_memory: MlpMemory,
}

impl EvalOptions {
    /// The default options with `precision`.
    pub fn with_precision(precision: PlanePrecision) -> Self {
        Self { precision, fetch: FetchPath::Exact, mlp: MlpArith::F32, mlp_memory: MlpMemory::Auto }
    }

    /// Options with `precision` and `fetch`.
    pub fn new(precision: PlanePrecision, fetch: FetchPath) -> Self {
        Self { precision, fetch, mlp: MlpArith::F32, mlp_memory: MlpMemory::Auto }
    }

    /// `Ok` unless these options ask for [`FetchPath::Hardware`], which only the evaluator has
    /// (the renderer's and a forward material's shaders read the planes from buffers):
    /// [`GpuError::Unsupported`] naming `user`.
    pub(crate) fn require_exact_fetch(self, user: &str) -> Result<(), GpuError> {
        if self.fetch == FetchPath::Hardware {
            return Err(GpuError::Unsupported(format!(
                "hardware-filtered fetches (FetchPath::Hardware) in {user}: only the evaluator has the texture \
                 path; use FetchPath::Exact"
            )));
        }
        Ok(())
    }

    /// These options with the MLP in `mlp`.
    pub fn with_mlp(self, mlp: MlpArith) -> Self {
        Self { mlp, ..self }
    }

    /// These options with the MLP's parameters in `mlp_memory`.
    pub fn with_mlp_memory(self, mlp_memory: MlpMemory) -> Self {
        Self { mlp_memory, ..self }
    }
}

/// Where `values` MLP parameters are read from under `choice` on `device` (see
/// [`EvalOptions::mlp_memory`]). Errors: [`MlpMemory::Uniform`] for parameters larger than
/// the uniform limit ([`GpuError::TooLarge`]).
fn mlp_params_memory(device: &wgpu::Device, choice: MlpMemory, values: usize) -> Result<MlpParams, GpuError> {
    let vec4s = values.div_ceil(4);
    let bytes = 16 * vec4s as u64;
    let device_limit = device.limits().max_uniform_buffer_binding_size;
    let limit = MAX_UNIFORM_MLP_BYTES.min(device_limit);
    let fits = bytes <= limit && vec4s > 0;
    match choice {
        MlpMemory::Storage => Ok(MlpParams::Storage),
        MlpMemory::Auto if !fits => Ok(MlpParams::Storage),
        MlpMemory::Uniform if !fits => Err(GpuError::TooLarge {
            what: "the MLP parameters in uniform memory".into(),
            bytes,
            limit,
            limit_name: if device_limit < MAX_UNIFORM_MLP_BYTES {
                "max_uniform_buffer_binding_size"
            } else {
                "btf_gpu::shaders::MAX_UNIFORM_MLP_BYTES"
            },
        }),
        MlpMemory::Auto | MlpMemory::Uniform => Ok(MlpParams::Uniform { vec4s: vec4s as u32 }),
    }
}

/// The texture format of the hardware-filtered path ([`FetchPath::Hardware`]) on `gpu` for
/// planes of `precision`: `Rgba32Float` when f32 planes are asked for and the device has
/// `wgpu::Features::FLOAT32_FILTERABLE`, otherwise `Rgba16Float` (always filterable).
pub fn hardware_texture_format(gpu: &Gpu, precision: PlanePrecision) -> wgpu::TextureFormat {
    let f32_filterable = gpu.device.features().contains(wgpu::Features::FLOAT32_FILTERABLE);
    if precision == PlanePrecision::F32 && f32_filterable {
        wgpu::TextureFormat::Rgba32Float
    } else {
        wgpu::TextureFormat::Rgba16Float
    }
}

/// One plane as a texture for the hardware path: its size, layers and texel bytes.
struct PlaneTexture {
    width: u32,
    height: u32,
    layers: u32,
    bytes: Vec<u8>,
}

/// f_U, f_H, f_D as textures (1 x 1 zero placeholders for absent planes) and their format.
struct PlaneTextures {
    format: wgpu::TextureFormat,
    planes: [PlaneTexture; 3],
}

impl PlaneTextures {
    fn pack(data: &GpuNeuralData, format: wgpu::TextureFormat) -> Result<Self, GpuError> {
        let one = |p: btf_core::gpu_layout::GpuPlane| -> Result<PlaneTexture, GpuError> {
            let (texels, layers, width, height) = if p.channels == 0 {
                (vec![[0.0f32; 4]], 1, 1, 1)
            } else {
                let (t, layers) = btf_core::gpu_layout::plane_texture_layers(&data.planes, p)?;
                (t, layers, p.width, p.height)
            };
            let flat: &[f32] = bytemuck::cast_slice(&texels);
            let bytes = match format {
                wgpu::TextureFormat::Rgba32Float => bytemuck::cast_slice(flat).to_vec(),
                _ => bytemuck::cast_slice(&btf_core::gpu_layout::f16_bits(flat)?).to_vec(),
            };
            Ok(PlaneTexture { width, height, layers, bytes })
        };
        let m = data.model;
        Ok(Self { format, planes: [one(m.plane_u)?, one(m.plane_h)?, one(m.plane_d)?] })
    }
}

/// The result of [`Evaluator::eval_timed`].
#[derive(Clone, Debug, PartialEq)]
pub struct Timed {
    /// One RGB per query.
    pub rgb: Vec<Vec3>,
    /// Seconds the compute passes took on the device by its timestamps (summed over chunks);
    /// `None` when the adapter has no timestamp queries. On a software adapter this is CPU
    /// time of the driver, never a GPU performance figure.
    pub gpu_seconds: Option<f64>,
    /// Dispatches made.
    pub dispatches: usize,
}

/// A model on the GPU (neural, optionally with synthesized f_U, or PCA-K), ready to answer
/// batches of queries.
pub struct Evaluator {
    /// The label of its GPU objects and operations (`"btf.eval"`, `"btf.pca"`).
    label: &'static str,
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) lost: Arc<Mutex<Option<String>>>,
    pub(crate) model: GpuNeural,
    /// The synthesis method's data (zero for [`PositionalSource::Tiled`]).
    pub(crate) synth: GpuSynth,
    /// The PCA model's shape for [`Evaluator::with_pca`] (then `model` and `synth` are unused
    /// and each dispatch writes a `GpuPcaParams`).
    pca: Option<GpuPca>,
    pub(crate) options: ShaderOptions,
    pub(crate) params: wgpu::Buffer,
    pub(crate) queries: wgpu::Buffer,
    #[cfg_attr(
        not(feature = "stage-debug"),
        allow(dead_code, reason = "bound once here, rebound by the stage runner")
    )]
    pub(crate) planes: wgpu::Buffer,
    #[cfg_attr(
        not(feature = "stage-debug"),
        allow(dead_code, reason = "bound once here, rebound by the stage runner")
    )]
    pub(crate) mlp_layers: wgpu::Buffer,
    #[cfg_attr(
        not(feature = "stage-debug"),
        allow(dead_code, reason = "bound once here, rebound by the stage runner")
    )]
    pub(crate) mlp_params: wgpu::Buffer,
    /// The binary16 copy of `planes` ([`PlanePrecision::F16`]), or a 4-byte placeholder.
    pub(crate) planes_f16: wgpu::Buffer,
    /// The texture format of the hardware-filtered path (`None` on the exact path).
    texture_format: Option<wgpu::TextureFormat>,
    pub(crate) out_rgb: wgpu::Buffer,
    readback: wgpu::Buffer,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    timestamps: Option<Timestamps>,
    chunk: usize,
    /// One batch at a time: the buffers are shared by every call.
    pub(crate) busy: Mutex<()>,
}

/// The shader's f_U source for a synthesis method; `None` for methods without a GPU path (every
/// method has one now; the `Option` stays for methods added later).
fn positional_source(method: SynthMethod) -> Option<PositionalSource> {
    match method {
        SynthMethod::Tiling => Some(PositionalSource::Tiling),
        SynthMethod::Linear => Some(PositionalSource::Linear),
        SynthMethod::Histogram => Some(PositionalSource::Histogram),
        SynthMethod::Hex => Some(PositionalSource::Hex),
        SynthMethod::Quilt => Some(PositionalSource::Quilt),
        SynthMethod::Structure => Some(PositionalSource::Structure),
    }
}

/// What a constructor uploads: the packed buffers, the shader and the per-dispatch uniform's
/// contents.
struct Upload<'a> {
    composed: Composed,
    entry_point: &'static str,
    options: ShaderOptions,
    planes: &'a [f32],
    /// The binary16 pairs of `planes` for [`PlanePrecision::F16`].
    planes_f16: Option<Vec<u32>>,
    /// The planes as textures for [`FetchPath::Hardware`].
    textures: Option<PlaneTextures>,
    layers: GpuMlpLayers,
    mlp_params: &'a [f32],
    model: GpuNeural,
    synth: GpuSynth,
    pca: Option<GpuPca>,
}

/// The binding type of `mlp_params` in `memory`.
pub(crate) fn mlp_params_binding_type(memory: MlpParams) -> wgpu::BufferBindingType {
    match memory {
        MlpParams::Storage => wgpu::BufferBindingType::Storage { read_only: true },
        MlpParams::Uniform { .. } => wgpu::BufferBindingType::Uniform,
    }
}

/// The layout of group 0: the evaluator's bindings (`mlp_params` in `memory`), plus the debug
/// ones when `debug`.
pub(crate) fn layout_entries(debug: bool, memory: MlpParams) -> Vec<wgpu::BindGroupLayoutEntry> {
    let ro = wgpu::BufferBindingType::Storage { read_only: true };
    let rw = wgpu::BufferBindingType::Storage { read_only: false };
    let mut e = vec![
        buffer_entry(binding::PARAMS, wgpu::BufferBindingType::Uniform),
        buffer_entry(binding::QUERIES, ro),
        buffer_entry(binding::PLANES, ro),
        buffer_entry(binding::MLP_LAYERS, wgpu::BufferBindingType::Uniform),
        buffer_entry(binding::MLP_PARAMS, mlp_params_binding_type(memory)),
        buffer_entry(binding::OUT_RGB, rw),
    ];
    if debug {
        e.push(buffer_entry(binding::DEBUG_IN, ro));
        e.push(buffer_entry(binding::DEBUG_OUT, rw));
    }
    e
}

/// The hardware path's textures (kept alive by their views in the bind group) and samplers.
struct HardwareBindings {
    views: [wgpu::TextureView; 3],
    repeat: wgpu::Sampler,
    clamp: wgpu::Sampler,
}

/// Uploads the textures of `t` and makes the two linear samplers (level 0 only: no mips).
fn hardware_bindings(device: &wgpu::Device, queue: &wgpu::Queue, name: &str, t: &PlaneTextures) -> HardwareBindings {
    use wgpu::util::DeviceExt;
    let views = [0, 1, 2].map(|i| {
        let p = &t.planes[i];
        let label = format!("{name}.plane_tex_{}", ["u", "h", "d"][i]);
        let texture = device.create_texture_with_data(
            queue,
            &wgpu::TextureDescriptor {
                label: Some(&label),
                size: wgpu::Extent3d { width: p.width, height: p.height, depth_or_array_layers: p.layers },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: t.format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            &p.bytes,
        );
        texture.create_view(&wgpu::TextureViewDescriptor {
            label: Some(&label),
            dimension: Some(wgpu::TextureViewDimension::D2Array),
            ..Default::default()
        })
    });
    let sampler = |label: &str, mode| {
        device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some(&format!("{name}.{label}")),
            address_mode_u: mode,
            address_mode_v: mode,
            address_mode_w: mode,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Nearest,
            ..Default::default()
        })
    };
    HardwareBindings {
        views,
        repeat: sampler("plane_repeat", wgpu::AddressMode::Repeat),
        clamp: sampler("plane_clamp", wgpu::AddressMode::ClampToEdge),
    }
}

/// The layout entries of the hardware path's bindings ([`binding::PLANE_TEX_U`] ..).
fn hardware_layout_entries() -> Vec<wgpu::BindGroupLayoutEntry> {
    let texture = |binding| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: true },
            view_dimension: wgpu::TextureViewDimension::D2Array,
            multisampled: false,
        },
        count: None,
    };
    let sampler = |binding| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
        count: None,
    };
    vec![
        texture(binding::PLANE_TEX_U),
        texture(binding::PLANE_TEX_H),
        texture(binding::PLANE_TEX_D),
        sampler(binding::PLANE_SAMPLER_REPEAT),
        sampler(binding::PLANE_SAMPLER_CLAMP),
    ]
}

/// Checks every buffer and texture of `up` against the device's limits.
fn check_upload_sizes(device: &wgpu::Device, up: &Upload<'_>, planes_f16: &[u32]) -> Result<(), GpuError> {
    let f32_bytes = |v: &[f32]| std::mem::size_of_val(v) as u64;
    check_size(device, "the feature planes", f32_bytes(up.planes), true)?;
    let in_storage = up.options.mlp_params == MlpParams::Storage;
    check_size(device, "the MLP parameters", f32_bytes(up.mlp_params), in_storage)?;
    check_size(device, "the f16 feature planes", std::mem::size_of_val(planes_f16) as u64, true)?;
    let Some(t) = &up.textures else { return Ok(()) };
    let l = device.limits();
    for (p, name) in t.planes.iter().zip(["f_U", "f_H", "f_D"]) {
        let side = p.width.max(p.height) as u64;
        let too_large = |bytes, limit, limit_name| GpuError::TooLarge {
            what: format!("the {name} texture of the hardware-filtered path"),
            bytes,
            limit,
            limit_name,
        };
        if side > l.max_texture_dimension_2d as u64 {
            return Err(too_large(side, l.max_texture_dimension_2d as u64, "max_texture_dimension_2d"));
        }
        if p.layers > l.max_texture_array_layers {
            return Err(too_large(p.layers as u64, l.max_texture_array_layers as u64, "max_texture_array_layers"));
        }
    }
    Ok(())
}

/// Queries per dispatch: [`MAX_CHUNK`], or fewer where the device's storage binding or
/// workgroup count limits say so (at least one workgroup).
fn chunk_len(device: &wgpu::Device) -> usize {
    let l = device.limits();
    MAX_CHUNK
        .min(l.max_storage_buffer_binding_size as usize / size_of::<GpuQuery>())
        .min(l.max_compute_workgroups_per_dimension as usize * EVAL_WORKGROUP_SIZE as usize)
        .max(EVAL_WORKGROUP_SIZE as usize)
}

/// The evaluator's buffers.
struct Buffers {
    params: wgpu::Buffer,
    queries: wgpu::Buffer,
    planes: wgpu::Buffer,
    mlp_layers: wgpu::Buffer,
    mlp_params: wgpu::Buffer,
    planes_f16: wgpu::Buffer,
    out_rgb: wgpu::Buffer,
    readback: wgpu::Buffer,
}

/// Creates and fills the buffers of `up` for dispatches of `chunk` queries. Call inside an
/// error scope.
fn create_buffers(device: &wgpu::Device, up: &Upload<'_>, planes_f16: &[u32], chunk: usize) -> Buffers {
    use wgpu::util::DeviceExt;
    use wgpu::{BufferUsages as U, util::BufferInitDescriptor};
    let name = up.composed.label;
    let init = |part: &str, contents: &[u8], usage| {
        let label = format!("{name}.{part}");
        device.create_buffer_init(&BufferInitDescriptor { label: Some(&label), contents, usage })
    };
    let empty = |part: &str, size: u64, usage| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(&format!("{name}.{part}")),
            size,
            usage,
            mapped_at_creation: false,
        })
    };
    let params_bytes = if up.pca.is_some() { size_of::<GpuPcaParams>() } else { size_of::<GpuEvalParams>() } as u64;
    let out_bytes = (chunk * 16) as u64;
    Buffers {
        params: empty("params", params_bytes, U::UNIFORM | U::COPY_DST),
        queries: empty("queries", (chunk * size_of::<GpuQuery>()) as u64, U::STORAGE | U::COPY_DST),
        planes: init("planes", bytemuck::cast_slice(up.planes), U::STORAGE),
        mlp_layers: init("mlp_layers", bytemuck::bytes_of(&up.layers), U::UNIFORM),
        mlp_params: match up.options.mlp_params {
            MlpParams::Storage => init("mlp_params", bytemuck::cast_slice(up.mlp_params), U::STORAGE),
            MlpParams::Uniform { vec4s } => {
                // The declared array's whole length, zero past the last parameter.
                let mut padded = up.mlp_params.to_vec();
                padded.resize(4 * vec4s as usize, 0.0);
                init("mlp_params", bytemuck::cast_slice(&padded), U::UNIFORM)
            }
        },
        planes_f16: init("planes_f16", bytemuck::cast_slice(planes_f16), U::STORAGE),
        out_rgb: empty("out_rgb", out_bytes, U::STORAGE | U::COPY_SRC),
        readback: empty("readback", out_bytes, U::MAP_READ | U::COPY_DST),
    }
}

/// The bind group of `b` (and of the hardware path's textures and samplers).
fn bind_group(
    device: &wgpu::Device,
    name: &str,
    layout: &wgpu::BindGroupLayout,
    b: &Buffers,
    hardware: Option<&HardwareBindings>,
) -> wgpu::BindGroup {
    let mut entries = vec![
        entry(binding::PARAMS, &b.params),
        entry(binding::QUERIES, &b.queries),
        entry(binding::PLANES, &b.planes),
        entry(binding::MLP_LAYERS, &b.mlp_layers),
        entry(binding::MLP_PARAMS, &b.mlp_params),
        entry(binding::OUT_RGB, &b.out_rgb),
        entry(binding::PLANES_F16, &b.planes_f16),
    ];
    if let Some(h) = hardware {
        let tex = |binding, view| wgpu::BindGroupEntry { binding, resource: wgpu::BindingResource::TextureView(view) };
        let smp = |binding, s| wgpu::BindGroupEntry { binding, resource: wgpu::BindingResource::Sampler(s) };
        entries.extend([
            tex(binding::PLANE_TEX_U, &h.views[0]),
            tex(binding::PLANE_TEX_H, &h.views[1]),
            tex(binding::PLANE_TEX_D, &h.views[2]),
            smp(binding::PLANE_SAMPLER_REPEAT, &h.repeat),
            smp(binding::PLANE_SAMPLER_CLAMP, &h.clamp),
        ]);
    }
    device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(name), layout, entries: &entries })
}

impl Evaluator {
    /// Uploads `model` (Triple Plane or NeuMIP-like) and builds the pipeline.
    ///
    /// Errors: a model that fails its checks or is not neural, planes or weights larger than
    /// the device's buffer limits, and any wgpu error while creating the objects.
    pub fn new(gpu: &Gpu, model: &NeuralModel) -> Result<Self, GpuError> {
        Self::with_options(gpu, model, None, EvalOptions::default())
    }

    /// Uploads `model` with f_U synthesized by `synth` instead of the plain tiled plane: the
    /// GPU twin of `model.eval_batch_with(synth, ..)`. The synthesizer's example replaces the
    /// model's f_U (as on the CPU).
    ///
    /// Every method: [`SynthMethod::Tiling`] (the example's pyramid, level of detail from each
    /// query's footprint, either filter), [`SynthMethod::Linear`], [`SynthMethod::Histogram`]
    /// and [`SynthMethod::Hex`] (triangle grid, patches; the LUT and PCA basis, or PC1 and its
    /// range, in the planes buffer), [`SynthMethod::Quilt`] (the quilt the synthesizer built on
    /// the CPU, uploaded with its pyramid; its memory is the synthesizer's
    /// `precomputed_bytes`). Errors: an example whose channel count differs from the model's
    /// f_U, and the errors of [`Evaluator::new`].
    pub fn with_synthesis(gpu: &Gpu, model: &NeuralModel, synth: &Synthesizer) -> Result<Self, GpuError> {
        Self::with_options(gpu, model, Some(synth), EvalOptions::default())
    }

    /// The general constructor: [`Evaluator::new`] when `synth` is `None`,
    /// [`Evaluator::with_synthesis`] otherwise, with `options` (the f16 fast path:
    /// `EvalOptions::with_precision(PlanePrecision::F16)`; the hardware-filtered path:
    /// `EvalOptions::new(precision, FetchPath::Hardware)`). Errors: theirs, with f16 (or f16
    /// textures) a feature value outside f16's range (|x| > 65504 or not finite), and
    /// [`GpuError::Unsupported`] for [`FetchPath::Hardware`] with a synthesis method, or with a
    /// plane larger than the device's texture limits ([`GpuError::TooLarge`]).
    pub fn with_options(
        gpu: &Gpu,
        model: &NeuralModel,
        synth: Option<&Synthesizer>,
        options: EvalOptions,
    ) -> Result<Self, GpuError> {
        let synth = match synth {
            None => None,
            Some(synth) if options.fetch == FetchPath::Hardware => {
                return Err(GpuError::Unsupported(format!(
                    "hardware-filtered fetches (FetchPath::Hardware) with synthesis method {}: only the tiled \
                     plane has a texture path (pyramid fetches stay exact); use FetchPath::Exact",
                    synth.method()
                )));
            }
            Some(synth) => {
                if synth.channels() != model.config().u_channels() {
                    return Err(GpuError::Unsupported(format!(
                        "a {}-channel synthesis example for a model with {} positional channels",
                        synth.channels(),
                        model.config().u_channels()
                    )));
                }
                match positional_source(synth.method()) {
                    Some(source) => Some((synth, source)),
                    None => {
                        return Err(GpuError::Unsupported(format!(
                            "synthesis method {} has no GPU path",
                            synth.method()
                        )));
                    }
                }
            }
        };
        Self::build(gpu, model, synth, options)
    }

    /// Uploads a PCA-K model ([`PcaModel`], `btf_core::model::pca`) and builds its pipeline
    /// (`shaders/pca.wgsl`, entry `pca_main`): the GPU twin of `model.eval_batch(..)`, held-out
    /// pairs' fallback included. The coefficient plane is fetched wrapping like f_U (the
    /// footprint is unused, as on the CPU); each query searches the measured view and light
    /// directions for its 3 nearest (one loop over each set per query, and again without the
    /// nearest for a held-out pair).
    ///
    /// Errors: a model whose parts disagree in size, more than
    /// `btf_core::model::plane::MAX_CHANNELS` coefficients, buffers over the device's limits and
    /// any wgpu error while creating the objects.
    pub fn with_pca(gpu: &Gpu, model: &PcaModel) -> Result<Self, GpuError> {
        if model.interpolation() != btf_core::model::pca::PcaInterpolation::Angular {
            return Err(GpuError::Unsupported(format!(
                "PCA-K with the {} interpolation: the GPU evaluates the angular one (the (h, d) nearest-pair \
                 search over every pair is CPU only)",
                model.interpolation().label()
            )));
        }
        let data = GpuPcaData::from_model(model)?;
        let coefficients = data.pca.coeffs.channels;
        let composed = shaders::pca_shader(coefficients)?;
        // PCA has no MLP; its shader does not read these bindings, which the shared layout
        // still needs filled (a storage binding cannot be empty).
        let no_mlp = [0.0f32; 4];
        Self::create(
            gpu,
            Upload {
                composed,
                entry_point: "pca_main",
                options: ShaderOptions::for_width(coefficients)?,
                planes: &data.planes,
                planes_f16: None,
                textures: None,
                layers: GpuMlpLayers::default(),
                mlp_params: &no_mlp,
                model: GpuNeural::default(),
                synth: GpuSynth::default(),
                pca: Some(data.pca),
            },
        )
    }

    fn build(
        gpu: &Gpu,
        model: &NeuralModel,
        synth: Option<(&Synthesizer, PositionalSource)>,
        eval_options: EvalOptions,
    ) -> Result<Self, GpuError> {
        if eval_options.mlp == MlpArith::F16 && !gpu.device.features().contains(wgpu::Features::SHADER_F16) {
            return Err(GpuError::Unsupported(format!(
                "the f16 MLP needs wgpu::Features::SHADER_F16, which {} does not have; use the f32 or int8 MLP",
                gpu.info.name
            )));
        }
        let mut data = GpuNeuralData::from_model_with(model, eval_options.mlp)?;
        let mut options = ShaderOptions::for_width(data.max_width)?;
        options.precision = eval_options.precision;
        options.fetch = eval_options.fetch;
        options.mlp = eval_options.mlp;
        options.mlp_params = mlp_params_memory(&gpu.device, eval_options.mlp_memory, data.mlp_params.len())?;
        let textures = match eval_options.fetch {
            FetchPath::Exact => None,
            FetchPath::Hardware => {
                Some(PlaneTextures::pack(&data, hardware_texture_format(gpu, eval_options.precision))?)
            }
        };
        let mut synth_data = GpuSynth::default();
        if let Some((synth, source)) = synth {
            synth_data = GpuSynth::pack(synth, &mut data.planes)?;
            options.positional = source;
        }
        let planes_f16 = match eval_options.precision {
            PlanePrecision::F32 => None,
            PlanePrecision::F16 => Some(pack_f16_pairs(&data.planes)?),
        };
        Self::create(
            gpu,
            Upload {
                composed: shaders::eval_shader(options),
                entry_point: "eval_main",
                options,
                planes: &data.planes,
                planes_f16,
                textures,
                layers: data.layers,
                mlp_params: &data.mlp_params,
                model: data.model,
                synth: synth_data,
                pca: None,
            },
        )
    }

    /// Uploads the buffers of `up` and builds its pipeline (every object labelled after the
    /// composed shader): the sizes checked against the device, the chunk of queries per
    /// dispatch chosen, the module compiled, then buffers, bind group and pipeline.
    fn create(gpu: &Gpu, up: Upload<'_>) -> Result<Self, GpuError> {
        let device = gpu.device.clone();
        let lost = gpu.lost.clone();
        let name = up.composed.label;
        // The exact path binds a placeholder (a storage binding cannot be empty).
        let planes_f16: &[u32] = up.planes_f16.as_deref().unwrap_or(&[0]);
        check_upload_sizes(&device, &up, planes_f16)?;
        let chunk = chunk_len(&device);
        let module = create_module(&device, &lost, &up.composed)?;
        let what = format!("{name}: creating buffers and pipeline");
        scoped(&device, &lost, &what, || {
            let b = create_buffers(&device, &up, planes_f16, chunk);
            let hardware = up.textures.as_ref().map(|t| hardware_bindings(&device, &gpu.queue, name, t));
            let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(name),
                entries: &[
                    layout_entries(false, up.options.mlp_params),
                    vec![buffer_entry(binding::PLANES_F16, wgpu::BufferBindingType::Storage { read_only: true })],
                    if hardware.is_some() { hardware_layout_entries() } else { Vec::new() },
                ]
                .concat(),
            });
            let pipeline = compute_pipeline(&device, name, &layout, &module, up.entry_point);
            let bind_group = bind_group(&device, name, &layout, &b, hardware.as_ref());
            Self {
                label: name,
                device: device.clone(),
                queue: gpu.queue.clone(),
                lost: lost.clone(),
                model: up.model,
                synth: up.synth,
                pca: up.pca,
                options: up.options,
                params: b.params,
                queries: b.queries,
                planes: b.planes,
                mlp_layers: b.mlp_layers,
                mlp_params: b.mlp_params,
                planes_f16: b.planes_f16,
                texture_format: up.textures.as_ref().map(|t| t.format),
                out_rgb: b.out_rgb,
                readback: b.readback,
                pipeline,
                bind_group,
                timestamps: Timestamps::new(gpu, name),
                chunk,
                busy: Mutex::new(()),
            }
        })
    }

    /// The texture format of the hardware-filtered path ([`FetchPath::Hardware`]:
    /// [`hardware_texture_format`]), `None` on the exact path.
    pub fn plane_texture_format(&self) -> Option<wgpu::TextureFormat> {
        self.texture_format
    }

    /// Queries per dispatch at most.
    pub fn chunk_len(&self) -> usize {
        self.chunk
    }

    /// The options the shader was composed with (for [`Evaluator::with_pca`]: the length of
    /// `Activation`, rounded from the 3 K coefficients, [`PositionalSource::Tiled`] and
    /// [`PlanePrecision::F32`]).
    pub fn shader_options(&self) -> ShaderOptions {
        self.options
    }

    /// Evaluates `queries` (any number; an empty batch gives an empty result).
    pub fn eval(&self, queries: &[Query]) -> Result<Vec<Vec3>, GpuError> {
        Ok(self.run(queries, false)?.rgb)
    }

    /// [`Evaluator::eval`] that also reads the device's timestamps around each compute pass
    /// (when the adapter has them): for `btf bench --gpu`.
    pub fn eval_timed(&self, queries: &[Query]) -> Result<Timed, GpuError> {
        self.run(queries, true)
    }

    fn run(&self, queries: &[Query], timed: bool) -> Result<Timed, GpuError> {
        let _busy = self.busy.lock().map_err(|_| GpuError::Operation {
            what: self.label.into(),
            why: "an earlier call panicked while holding the evaluator".into(),
        })?;
        let mut rgb = Vec::with_capacity(queries.len());
        let timestamps = self.timestamps.as_ref().filter(|_| timed);
        let mut ticks = 0u64;
        let mut dispatches = 0;
        for chunk in queries.chunks(self.chunk) {
            let gq: Vec<GpuQuery> = chunk.iter().map(GpuQuery::from).collect();
            let (bytes, t) = self.dispatch(
                self.label,
                &self.pipeline,
                &self.bind_group,
                &gq,
                &self.out_rgb,
                &self.readback,
                (gq.len() * 16) as u64,
                timestamps,
            )?;
            ticks += t.unwrap_or(0);
            dispatches += 1;
            let out: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(&bytes);
            rgb.extend(out.iter().map(|v| Vec3::new(v[0], v[1], v[2])));
        }
        let gpu_seconds = timestamps.map(|t| t.seconds(ticks));
        Ok(Timed { rgb, gpu_seconds, dispatches })
    }

    /// One dispatch over `queries` (at most one chunk) with `pipeline` and `bind_group`, then
    /// `bytes` of `src` copied to `readback` and returned, and the pass's duration in timestamp
    /// ticks when `timestamps` is given. The caller holds `busy`.
    #[allow(clippy::too_many_arguments, reason = "one internal helper for the evaluator and the stage tests")]
    pub(crate) fn dispatch(
        &self,
        what: &str,
        pipeline: &wgpu::ComputePipeline,
        bind_group: &wgpu::BindGroup,
        queries: &[GpuQuery],
        src: &wgpu::Buffer,
        readback: &wgpu::Buffer,
        bytes: u64,
        timestamps: Option<&Timestamps>,
    ) -> Result<(Vec<u8>, Option<u64>), GpuError> {
        debug_assert!(queries.len() <= self.chunk, "invariant: callers cut batches into chunks");
        if queries.is_empty() || bytes == 0 {
            return Ok((Vec::new(), timestamps.map(|_| 0)));
        }
        let (device, queue) = (&self.device, &self.queue);
        let (tx, rx) = std::sync::mpsc::channel();
        let (ttx, trx) = std::sync::mpsc::channel();
        scoped(device, &self.lost, what, || {
            queue.write_buffer(&self.queries, 0, bytemuck::cast_slice(queries));
            let n_queries = queries.len() as u32;
            match self.pca {
                Some(pca) => {
                    let params = GpuPcaParams { n_queries, pca, ..Default::default() };
                    queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
                }
                None => {
                    let params =
                        GpuEvalParams { n_queries, model: self.model, synth: self.synth, ..Default::default() };
                    queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
                }
            }
            let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(what) });
            {
                let timestamp_writes = timestamps.map(|t| wgpu::ComputePassTimestampWrites {
                    query_set: &t.set,
                    beginning_of_pass_write_index: Some(0),
                    end_of_pass_write_index: Some(1),
                });
                let mut pass =
                    enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(what), timestamp_writes });
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, bind_group, &[]);
                pass.dispatch_workgroups((queries.len() as u32).div_ceil(EVAL_WORKGROUP_SIZE), 1, 1);
            }
            enc.copy_buffer_to_buffer(src, 0, readback, 0, bytes);
            if let Some(t) = timestamps {
                enc.resolve_query_set(&t.set, 0..2, &t.resolve, 0);
                enc.copy_buffer_to_buffer(&t.resolve, 0, &t.readback, 0, 16);
            }
            queue.submit([enc.finish()]);
            readback.slice(..bytes).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            if let Some(t) = timestamps {
                t.readback.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                    let _ = ttx.send(r);
                });
            }
        })?;
        let fail = |why: String| match crate::lost_reason(&self.lost) {
            Some(lost) => GpuError::DeviceLost { what: what.to_string(), why: lost },
            None => GpuError::Operation { what: what.to_string(), why },
        };
        device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| fail(e.to_string()))?;
        let read = |buffer: &wgpu::Buffer, rx: std::sync::mpsc::Receiver<Result<(), wgpu::BufferAsyncError>>, n| {
            rx.recv()
                .map_err(|_| fail("the map callback never ran".into()))?
                .map_err(|e| fail(format!("mapping the readback buffer: {e}")))?;
            let data = scoped(device, &self.lost, what, || {
                let slice = buffer.slice(..n);
                let data = slice.get_mapped_range().map(|v| v.to_vec());
                buffer.unmap();
                data
            })?;
            data.map_err(|e| fail(format!("reading the readback buffer: {e}")))
        };
        let out = read(readback, rx, bytes)?;
        let ticks = match timestamps {
            Some(t) => {
                let raw = read(&t.readback, trx, 16)?;
                Some(Timestamps::ticks(&raw))
            }
            None => None,
        };
        Ok((out, ticks))
    }
}
