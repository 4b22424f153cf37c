//! The WGSL sources under `shaders/` and their composition: the one place shader text is put
//! together.
//!
//! WGSL has no includes. Each concept is one file, the twin of one CPU file of btf-core (same
//! function and variable names, same step order); [`eval_shader`] concatenates them in
//! dependency order after a short generated prelude (constants that depend on the model) and
//! keeps a table of where each file starts, so a naga or driver error in the composed text can
//! be reported in the file and line a person edits ([`Composed::locate`]).
//!
//! | file | CPU twin |
//! |---|---|
//! | `shaders/position.wgsl` | `btf_core::position` (`PlanePoint`) |
//! | `shaders/hash.wgsl` | `btf_core::synth::hash` (`hash_u32`, `hash_vertex`, `vertex_random`) |
//! | `shaders/triangle_grid.wgsl` | `btf_core::synth::triangle_grid` (`skewed_coord`, `split_skewed`, `triangle_grid`, `triangle_of`) |
//! | `shaders/square_grid.wgsl` | `btf_core::synth::square_grid` (`tent`, `square_grid`: the structure method's dual square grid) |
//! | `shaders/period.wgsl` | `btf_core::synth::period` (`periodic_coord`, `canonical_vertex`, `periodic_grid`) |
//! | `shaders/pyramid.wgsl` | `btf_core::synth::pyramid::Pyramid::{lod, fetch}` |
//! | `shaders/tiling.wgsl` | `btf_core::synth::tiling::fetch` |
//! | `shaders/patch.wgsl` | `btf_core::synth::patch::{patch_half_extent, patch_uv}` |
//! | `shaders/linear_blend.wgsl` | `btf_core::synth::linear_blend::fetch` |
//! | `shaders/histogram.wgsl` | `btf_core::synth::histogram::HistogramData::{fetch, blend}`, `Decorrelation::unproject` |
//! | `shaders/hex_tile.wgsl` | `btf_core::synth::hex_tile::{gain, hex_weights, fetch}`, `Decorrelation::importance` |
//! | `shaders/quilt.wgsl` | `btf_core::synth::quilt::Quilt::{texel_coord, fetch}` (the quilt itself is built on the CPU) |
//! | `shaders/structure.wgsl` | `btf_core::synth::structure::{lag_of, acf_at, sharp_pow, sharpen, StructureData::fetch}` (the autocovariance and its alias table are built on the CPU) |
//! | `shaders/rusinkiewicz.wgsl` | `btf_core::rusinkiewicz::half_diff` |
//! | `shaders/concentric.wgsl` | `btf_core::concentric::{disk_to_square, hemisphere_to_plane}` |
//! | `shaders/mlp.wgsl` | `btf_core::model::mlp::Mlp::eval_one` |
//! | `shaders/int8.wgsl` | `btf_core::model::mlp::int8::QuantizedMlp::eval_one` ([`MlpArith::Int8`]) |
//! | `shaders/mlp_f16.wgsl` | `btf_core::model::mlp::f16::HalfMlp::eval_one` ([`MlpArith::F16`]; composed only then, after `enable f16;`, on a device with `SHADER_F16`) |
//! | `shaders/plane.wgsl` | `btf_core::model::plane::FeaturePlane::{taps, fetch}` |
//! | `shaders/plane_texture.wgsl` | `btf_core::model::plane::FeaturePlane::fetch` through the texture unit ([`FetchPath::Hardware`]; hardware weights are quantized) |
//! | `shaders/pole.wgsl` | `btf_core::model::neural::pole::{ring_weight, ring_coord, blend_ring}` (the ring table is built on the CPU, `ring_table`) |
//! | `shaders/neural.wgsl` | `btf_core::model::neural::NeuralModel::eval_one` |
//! | `shaders/eval.wgsl` | the compute entry (`BtfModel::eval_batch`) |
//! | `shaders/lookup.wgsl` | `btf_core::lookup::direction_weights_excluding`, `Direction::angle_to` |
//! | `shaders/pca.wgsl` | `btf_core::model::pca::PcaModel::{pair_value, blend, eval_one}` and its entry ([`pca_shader`]) |
//! | `shaders/debug_stages.wgsl` | one debug entry per stage, for parity tests only ([`stage_debug_shader`]) |
//! | `shaders/gbuffer.wgsl` | `btf_core::render::gbuffer::gbuffer_texel` (the renderer's raster pass, [`gbuffer_shader`]; `GpuGBufferParams`, `GpuVertex`) |
//! | `shaders/shade.wgsl` | `btf_core::render::shade::{shade, shade_batch}` (the renderer's shading pass, appended to the evaluator's files by [`shade_shader`]) |
//! | `shaders/forward.wgsl` | `gbuffer_texel` then `shade` in one fragment shader (the forward path, [`forward_shader`]; `btf_radiance` is the function a user's pipeline calls) |
//! | `shaders/tonemap.wgsl` | `btf_core::render::tonemap::tonemap_srgb8`, `btf_core::image::Tonemap` (the renderer's last pass, [`tonemap_shader`]) |
//!
//! The synthesis files (`pyramid`, `tiling`, `patch`, `linear_blend`, `histogram`, `hex_tile`,
//! `quilt`, `structure`) and `hash` / `triangle_grid` / `period` / `square_grid` are composed into every evaluator and shading shader;
//! `lookup` and `pca` only into the PCA shader. A test (`every_shader_file_is_in_the_table`)
//! checks that each file under `shaders/` is named here and composed somewhere.
//!
//! Six things are generated here rather than written in a file:
//! - `MLP_MAX_WIDTH`, the length of the shader's per-invocation activation arrays: the model's
//!   widest layer rounded up to a multiple of [`MLP_WIDTH_GRANULE`], at most
//!   `btf_core::model::mlp::MAX_WIDTH` (256, the CPU's cap, so every model the CPU evaluates the
//!   GPU evaluates too). Rejected: a fixed 256, which makes every invocation carry 2 KiB of
//!   private arrays (registers or local memory on real GPUs) for a 32-wide model.
//! - `positional_fetch`, the source of f_U features ([`PositionalSource`]): the plain tiled
//!   plane, or a synthesis method's fetch (tiling through the pyramid, linear, histogram or
//!   hex-tiling blends, the quilt) reading its data through `params.synth` (`GpuSynth`). Every
//!   method's file is composed into every shader (unused functions cost nothing); only the call
//!   differs. Rejected: one shader with a runtime method switch, which would make every
//!   invocation carry the registers of the largest method.
//! - `plane_value(i)`, how a feature fetch reads value `i` of the planes ([`PlanePrecision`]):
//!   `planes[i]` (f32, exact: the default, what the parity tests check) or, for the f16 fast
//!   path, `unpack2x16float(planes_f16[i / 2])[i % 2]` from a u32 array of binary16 pairs
//!   (binding [`binding::PLANES_F16`], `btf_core::gpu_layout::pack_f16_pairs`). WGSL's
//!   `unpack2x16float` is core WGSL, so the fast path needs no `SHADER_F16` feature and runs on
//!   every adapter; arithmetic stays f32, only storage is halved. Only the feature planes are
//!   read through it (the bilinear `fetch` and the nearest pyramid fetch: f_U, f_H, f_D, every
//!   pyramid level, the quilt); a method's tables (LUT rows, PCA mean and basis) and the MLP
//!   weights stay f32. Rejected for now: `enable f16;` with `array<f16>` planes (needs
//!   `wgpu::Features::SHADER_F16`, which not every adapter has, for the same storage saving).
//!   The MLP's f16 arithmetic is a separate option ([`MlpArith::F16`], below).
//!
//! - `mlp_eval`, the MLP's arithmetic ([`MlpArith`]): `mlp_eval_one` (f32, `shaders/mlp.wgsl`),
//!   `int8_eval_one` (`shaders/int8.wgsl`) or `f16_eval_one` (`shaders/mlp_f16.wgsl`: binary16
//!   weights, activations and sums; the prelude then starts with `enable f16;` and the file is
//!   composed, which only a device with `SHADER_F16` accepts; the evaluator refuses the option
//!   with a clear error elsewhere).
//!
//! - `mlp_params` and `mlp_param(i)`, where the MLP's weights and biases are read from
//!   ([`MlpParams`]): a uniform `array<vec4<f32>, N>` (value i in component i % 4 of element
//!   i / 4) where they fit in [`MAX_UNIFORM_MLP_BYTES`] and the device's uniform limit, which
//!   is what the evaluator, the renderer and a forward material choose by default
//!   ([`MlpMemory::Auto`]; the seed's decoder is 3,011 values, 12 KiB), else a storage
//!   `array<f32>`. Every invocation reads the same weight at the same time (the loops run over
//!   the layer table, not over the query), the access GPUs serve from their constant caches.
//!   Rejected: workgroup memory (each workgroup would first copy the weights, and a fragment
//!   shader, the forward path, has none).
//! - `direction_fetch_h` / `direction_fetch_d`, the Triple Plane's f_H and f_D fetches, and
//!   with them the tiled `positional_fetch` ([`FetchPath`]): the exact 4-tap `fetch` of
//!   `shaders/plane.wgsl` (the default), or, for the hardware-filtered fast path,
//!   `plane_texture_fetch` of `shaders/plane_texture.wgsl` reading 2D array textures (C / 4
//!   RGBA layers per plane, bindings [`binding::PLANE_TEX_U`] ..
//!   [`binding::PLANE_SAMPLER_CLAMP`], declared by the prelude only then) through a linear
//!   sampler: Repeat for f_U at the `PlanePoint`'s fraction (the cell stays integer, so the
//!   path is exact in position at any distance), ClampToEdge for f_H and f_D. The sampler's
//!   bilinear weights are the hardware's (Vulkan guarantees only 4 bits of sub-texel
//!   precision, 8 is typical); the accuracy cost is measured in `tests/tests/gpu_hw_filter.rs`.
//!   Only the tiled plane has a hardware path; synthesis methods (pyramid fetches) are
//!   rejected by the evaluator with [`GpuError::Unsupported`].
//!
//! The PCA-K baseline is not a neural model and has no MLP: [`pca_shader`] composes its own
//! module (entry `pca_main`) from `position`, `plane_fetch`, `lookup` and `pca`, after a prelude
//! that only sizes `Activation` to the 3 K coefficients. It keeps the evaluator's bindings
//! (params, queries, planes, out_rgb), so one host path ([`crate::Evaluator`]) runs both.
//!
//! Bindings (group 0) are the constants of [`binding`]; host structs are in
//! `btf_core::gpu_layout`, each checked against naga's layout by `tests/shaders_naga.rs`.

use btf_core::model::mlp::MlpArith;

use crate::GpuError;

/// Invocations per workgroup of every compute entry. Must match `EVAL_WORKGROUP_SIZE` in
/// `shaders/eval.wgsl`.
pub const EVAL_WORKGROUP_SIZE: u32 = 64;

/// `MLP_MAX_WIDTH` is the widest layer rounded up to a multiple of this.
pub const MLP_WIDTH_GRANULE: u32 = 16;

/// Binding numbers of group 0 (the `@binding` attributes in `shaders/*.wgsl`).
pub mod binding {
    /// `params: GpuEvalParams` (uniform), `shaders/eval.wgsl`.
    pub const PARAMS: u32 = 0;
    /// `queries: array<GpuQuery>`, `shaders/eval.wgsl`.
    pub const QUERIES: u32 = 1;
    /// `planes: array<f32>`, `shaders/plane.wgsl`.
    pub const PLANES: u32 = 2;
    /// `mlp_layers: GpuMlpLayers` (uniform), `shaders/mlp.wgsl`.
    pub const MLP_LAYERS: u32 = 3;
    /// `mlp_params`, the MLP's weights: uniform or storage ([`super::MlpParams`]; declared by
    /// the generated prelude).
    pub const MLP_PARAMS: u32 = 4;
    /// `out_rgb: array<vec4<f32>>` (read-write), `shaders/eval.wgsl`.
    pub const OUT_RGB: u32 = 5;
    /// `debug_in: array<f32>`, `shaders/debug_stages.wgsl` (stage tests only).
    pub const DEBUG_IN: u32 = 6;
    /// `debug_out: array<f32>` (read-write), `shaders/debug_stages.wgsl` (stage tests only).
    pub const DEBUG_OUT: u32 = 7;
    /// `planes_f16: array<u32>`, binary16 pairs of `planes` (the f16 fast path; declared by the
    /// generated prelude only then, but always in the evaluator's and renderer's layouts, bound
    /// to a 4-byte placeholder on the exact path).
    pub const PLANES_F16: u32 = 8;
    /// `plane_tex_u: texture_2d_array<f32>`, f_U as C / 4 RGBA layers (the hardware-filtered
    /// path only, [`super::FetchPath::Hardware`]; declared by the generated prelude).
    pub const PLANE_TEX_U: u32 = 9;
    /// `plane_tex_h: texture_2d_array<f32>`, f_H (hardware path; a 1 x 1 placeholder for
    /// NeuMIP-like models).
    pub const PLANE_TEX_H: u32 = 10;
    /// `plane_tex_d: texture_2d_array<f32>`, f_D (hardware path; placeholder as for f_H).
    pub const PLANE_TEX_D: u32 = 11;
    /// `plane_repeat: sampler`, linear, Repeat addressing (f_U; hardware path).
    pub const PLANE_SAMPLER_REPEAT: u32 = 12;
    /// `plane_clamp: sampler`, linear, ClampToEdge addressing (f_H, f_D; hardware path).
    pub const PLANE_SAMPLER_CLAMP: u32 = 13;
}

/// One WGSL file.
#[derive(Clone, Copy, Debug)]
pub struct Source {
    /// Its path from the workspace root.
    pub path: &'static str,
    /// Its text.
    pub text: &'static str,
}

macro_rules! source {
    ($name:literal) => {
        Source { path: concat!("shaders/", $name), text: include_str!(concat!("../../../shaders/", $name)) }
    };
}

/// `shaders/position.wgsl`.
pub const POSITION: Source = source!("position.wgsl");
/// `shaders/hash.wgsl`.
pub const HASH: Source = source!("hash.wgsl");
/// `shaders/triangle_grid.wgsl`.
pub const TRIANGLE_GRID: Source = source!("triangle_grid.wgsl");
/// `shaders/period.wgsl`.
pub const PERIOD: Source = source!("period.wgsl");
/// `shaders/square_grid.wgsl`.
pub const SQUARE_GRID: Source = source!("square_grid.wgsl");
/// `shaders/pyramid.wgsl`.
pub const PYRAMID: Source = source!("pyramid.wgsl");
/// `shaders/tiling.wgsl`.
pub const TILING: Source = source!("tiling.wgsl");
/// `shaders/patch.wgsl`.
pub const PATCH: Source = source!("patch.wgsl");
/// `shaders/linear_blend.wgsl`.
pub const LINEAR_BLEND: Source = source!("linear_blend.wgsl");
/// `shaders/histogram.wgsl`.
pub const HISTOGRAM: Source = source!("histogram.wgsl");
/// `shaders/hex_tile.wgsl`.
pub const HEX_TILE: Source = source!("hex_tile.wgsl");
/// `shaders/quilt.wgsl`.
pub const QUILT: Source = source!("quilt.wgsl");
/// `shaders/structure.wgsl`.
pub const STRUCTURE: Source = source!("structure.wgsl");
/// `shaders/lookup.wgsl`.
pub const LOOKUP: Source = source!("lookup.wgsl");
/// `shaders/pca.wgsl`.
pub const PCA: Source = source!("pca.wgsl");
/// `shaders/rusinkiewicz.wgsl`.
pub const RUSINKIEWICZ: Source = source!("rusinkiewicz.wgsl");
/// `shaders/concentric.wgsl`.
pub const CONCENTRIC: Source = source!("concentric.wgsl");
/// `shaders/mlp.wgsl`.
pub const MLP: Source = source!("mlp.wgsl");
/// `shaders/int8.wgsl`.
pub const INT8: Source = source!("int8.wgsl");
/// `shaders/mlp_f16.wgsl` (composed only for [`MlpArith::F16`]).
pub const MLP_F16: Source = source!("mlp_f16.wgsl");
/// `shaders/plane.wgsl`.
pub const PLANE: Source = source!("plane.wgsl");
/// `shaders/plane_texture.wgsl`.
pub const PLANE_TEXTURE: Source = source!("plane_texture.wgsl");
/// `shaders/pole.wgsl`.
pub const POLE: Source = source!("pole.wgsl");
/// `shaders/neural.wgsl`.
pub const NEURAL: Source = source!("neural.wgsl");
/// `shaders/eval.wgsl`.
pub const EVAL: Source = source!("eval.wgsl");
/// `shaders/debug_stages.wgsl`.
pub const DEBUG_STAGES: Source = source!("debug_stages.wgsl");

/// The evaluator's files in dependency order (after the generated prelude).
pub const EVAL_SOURCES: [Source; 22] = [
    POSITION,
    HASH,
    TRIANGLE_GRID,
    PERIOD,
    SQUARE_GRID,
    RUSINKIEWICZ,
    CONCENTRIC,
    MLP,
    INT8,
    PLANE,
    PLANE_TEXTURE,
    PYRAMID,
    TILING,
    PATCH,
    LINEAR_BLEND,
    HISTOGRAM,
    HEX_TILE,
    QUILT,
    STRUCTURE,
    POLE,
    NEURAL,
    EVAL,
];

/// The PCA evaluator's files in dependency order (after its prelude, [`pca_shader`]).
pub const PCA_SOURCES: [Source; 4] = [POSITION, PLANE, LOOKUP, PCA];

/// Where the positional features f_U come from.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PositionalSource {
    /// The example plane repeated (`tiled_plane_fetch`, twin of `TiledPlane`).
    Tiled,
    /// The tiling synthesis method (`tiling_fetch`, twin of `synth::tiling::fetch`): the plane
    /// repeated through its pyramid, level of detail from the footprint (`params.synth`).
    Tiling,
    /// Random patches blended linearly (`linear_blend_fetch`, twin of `synth::linear_blend::fetch`).
    Linear,
    /// Histogram-preserving blending (`histogram_fetch`, twin of `HistogramData::fetch`).
    Histogram,
    /// Hex-tiling (`hex_tile_fetch`, twin of `synth::hex_tile::fetch`).
    Hex,
    /// Image quilting: the quilt built on the CPU, fetched through its pyramid (`quilt_fetch`,
    /// twin of `Quilt::fetch`).
    Quilt,
    /// Structure-preserving blending: lags drawn from the autocovariance (`structure_fetch`,
    /// twin of `StructureData::fetch`).
    Structure,
}

impl PositionalSource {
    /// Every source.
    pub const ALL: [PositionalSource; 7] = [
        PositionalSource::Tiled,
        PositionalSource::Tiling,
        PositionalSource::Linear,
        PositionalSource::Histogram,
        PositionalSource::Hex,
        PositionalSource::Quilt,
        PositionalSource::Structure,
    ];
}

/// How the feature planes are stored and read (the generated `plane_value`, see the module
/// docs); defined beside its CPU twin, `FeaturePlane::to_f16`.
pub use btf_core::model::plane::PlanePrecision;

/// How the feature planes' bilinear fetches are computed (the generated `direction_fetch_h`,
/// `direction_fetch_d` and tiled `positional_fetch`, see the module docs).
#[non_exhaustive]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FetchPath {
    /// 4 texels read from the planes buffer and weighted in f32 in the shader: equal to the
    /// CPU within rounding (the default).
    #[default]
    Exact,
    /// The planes as 2D array textures sampled with a linear sampler: the texture unit
    /// weights the texels, with the hardware's sub-texel precision (often 8 bits). Tiled f_U
    /// only. Its measured accuracy cost is in docs/BENCHMARKS.md (`tests/tests/gpu_hw_filter.rs`).
    Hardware,
}

impl FetchPath {
    /// `"exact"` or `"hardware"` (as `btf bench --gpu` prints it).
    pub fn name(self) -> &'static str {
        match self {
            FetchPath::Exact => "exact",
            FetchPath::Hardware => "hardware",
        }
    }
}

/// What a composed shader depends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShaderOptions {
    /// Length of the activation arrays (see the module docs); [`ShaderOptions::for_width`]
    /// rounds and checks it.
    pub mlp_max_width: u32,
    /// The source of f_U.
    pub positional: PositionalSource,
    /// How feature planes are read.
    pub precision: PlanePrecision,
    /// How the tiled f_U and the direction planes are filtered.
    pub fetch: FetchPath,
    /// The MLP's arithmetic (the generated `mlp_eval`: `mlp_eval_one` or `int8_eval_one`).
    pub mlp: MlpArith,
    /// Where the MLP's weights are read from (the generated `mlp_params` binding and
    /// `mlp_param`).
    pub mlp_params: MlpParams,
}

/// The memory the MLP's weights and biases (`mlp_params`, binding [`binding::MLP_PARAMS`]) are
/// read from: the generated declaration and accessor `mlp_param(i)` of the module docs.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MlpParams {
    /// A read-only storage buffer, `array<f32>`: any size (what [`ShaderOptions::for_width`]
    /// gives, and the evaluator's choice when the weights exceed the uniform limit).
    #[default]
    Storage,
    /// A uniform buffer, `array<vec4<f32>, vec4s>` (value i in component i % 4 of element
    /// i / 4): every invocation of a query reads the same weight at the same time, which is
    /// what a GPU's uniform (constant) path serves best. At most
    /// [`MAX_UNIFORM_MLP_BYTES`] and the device's `max_uniform_buffer_binding_size`.
    Uniform {
        /// Elements of the array: the parameters' count divided by 4, rounded up.
        vec4s: u32,
    },
}

/// Where a user asks for the MLP's parameters ([`crate::EvalOptions::mlp_memory`]); the
/// evaluator resolves it to [`MlpParams`].
#[non_exhaustive]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MlpMemory {
    /// Uniform memory where the parameters fit ([`MAX_UNIFORM_MLP_BYTES`] and the device's
    /// `max_uniform_buffer_binding_size`), else a storage buffer (the default).
    #[default]
    Auto,
    /// A storage buffer, whatever the size.
    Storage,
    /// Uniform memory; an error when the parameters do not fit.
    Uniform,
}

impl MlpParams {
    /// `"storage"` or `"uniform"` (as `btf bench --gpu` prints it).
    pub fn name(self) -> &'static str {
        match self {
            MlpParams::Storage => "storage",
            MlpParams::Uniform { .. } => "uniform",
        }
    }
}

/// The largest MLP (in bytes of `mlp_params`) the evaluator puts in uniform memory: the
/// 64 KiB every desktop adapter allows (WebGPU's default `max_uniform_buffer_binding_size`);
/// the seed's 24-32-32-32-3 decoder is 12 KiB.
pub const MAX_UNIFORM_MLP_BYTES: u64 = 64 << 10;

impl ShaderOptions {
    /// Options for a model whose widest MLP layer (inputs included) has `widest` neurons.
    /// Errors when it exceeds `btf_core::model::mlp::MAX_WIDTH` or is 0.
    pub fn for_width(widest: u32) -> Result<Self, GpuError> {
        let cap = btf_core::model::mlp::MAX_WIDTH as u32;
        if widest == 0 || widest > cap {
            return Err(GpuError::Unsupported(format!("MLP width {widest} outside 1..={cap}")));
        }
        let mlp_max_width = widest.div_ceil(MLP_WIDTH_GRANULE) * MLP_WIDTH_GRANULE;
        Ok(Self {
            mlp_max_width: mlp_max_width.min(cap),
            positional: PositionalSource::Tiled,
            precision: PlanePrecision::F32,
            fetch: FetchPath::Exact,
            mlp: MlpArith::F32,
            mlp_params: MlpParams::Storage,
        })
    }
}

/// One part of a composed shader: a file or the generated prelude.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Part {
    /// The file's path, or `"(generated)"`.
    pub path: String,
    /// Its first line in the composed text (1-based).
    pub first_line: usize,
    /// Its number of lines.
    pub lines: usize,
}

/// A composed WGSL module.
#[derive(Clone, Debug)]
pub struct Composed {
    /// The label of the GPU objects built from it (`"btf.eval"`, ...).
    pub label: &'static str,
    /// The WGSL text.
    pub source: String,
    /// Where each part starts.
    pub parts: Vec<Part>,
}

impl Composed {
    fn new(label: &'static str) -> Self {
        Self { label, source: String::new(), parts: Vec::new() }
    }

    pub(crate) fn push(&mut self, path: &str, text: &str) {
        let header = format!("// ---- {path} ----\n");
        self.source.push_str(&header);
        let first_line = self.source.lines().count() + 1;
        self.source.push_str(text);
        if !text.ends_with('\n') {
            self.source.push('\n');
        }
        self.parts.push(Part { path: path.to_string(), first_line, lines: text.lines().count() });
    }

    /// The file and 1-based line of line `line` (1-based) of the composed text.
    pub fn locate(&self, line: usize) -> Option<(&str, usize)> {
        self.parts
            .iter()
            .find(|p| (p.first_line..p.first_line + p.lines).contains(&line))
            .map(|p| (p.path.as_str(), line - p.first_line + 1))
    }
}

fn prelude(opts: ShaderOptions) -> String {
    let hardware = opts.fetch == FetchPath::Hardware;
    let positional = match opts.positional {
        PositionalSource::Tiled if hardware => {
            "plane_texture_fetch(plane_tex_u, plane_repeat, plane_u.channels, pos.frac, out, out_offset);"
        }
        PositionalSource::Tiled => "tiled_plane_fetch(plane_u, pos, out, out_offset);",
        PositionalSource::Tiling => "tiling_fetch(params.synth, pos, footprint, out, out_offset);",
        PositionalSource::Linear => "linear_blend_fetch(params.synth, pos, footprint, out, out_offset);",
        PositionalSource::Histogram => "histogram_fetch(params.synth, pos, footprint, out, out_offset);",
        PositionalSource::Hex => "hex_tile_fetch(params.synth, pos, footprint, out, out_offset);",
        PositionalSource::Quilt => "quilt_fetch(params.synth, pos, footprint, out, out_offset);",
        PositionalSource::Structure => "structure_fetch(params.synth, pos, footprint, out, out_offset);",
    };
    let mlp = match opts.mlp {
        MlpArith::F32 => "mlp_eval_one(x, n_layers, output);",
        MlpArith::Int8 => "int8_eval_one(x, n_layers, output);",
        MlpArith::F16 => "f16_eval_one(x, n_layers, output);",
    };
    // `enable` directives come before every declaration of the module.
    let enable = if opts.mlp == MlpArith::F16 { "enable f16;\n" } else { "" };
    format!(
        "{enable}// Generated by crates/btf-gpu/src/shaders.rs.\n\
         const MLP_MAX_WIDTH: u32 = {}u;\n\
         // The MLP's arithmetic ({:?}).\n\
         fn mlp_eval(x: ptr<function, Activation>, n_layers: u32, output: u32) {{\n    \
         {mlp}\n\
         }}\n\
         // The source of f_U ({:?}).\n\
         fn positional_fetch(plane_u: GpuPlane, pos: PlanePoint, footprint: f32, out: ptr<function, Activation>, out_offset: u32) {{\n    \
         {positional}\n\
         }}\n{}{}{}",
        opts.mlp_max_width,
        opts.mlp,
        opts.positional,
        mlp_param(opts.mlp_params),
        plane_value(opts.precision),
        direction_fetch(opts.fetch)
    )
}

/// The generated `mlp_params` binding and its accessor `mlp_param(i)`, value `i` of the
/// parameters (the layout of `btf_core::gpu_layout::neural`).
fn mlp_param(memory: MlpParams) -> String {
    match memory {
        MlpParams::Storage => format!(
            "// The MLP's parameters: a storage buffer.\n\
             @group(0) @binding({}) var<storage, read> mlp_params: array<f32>;\n\
             fn mlp_param(i: u32) -> f32 {{\n    return mlp_params[i];\n}}\n",
            binding::MLP_PARAMS
        ),
        MlpParams::Uniform { vec4s } => format!(
            "// The MLP's parameters: a uniform buffer, value i in component i % 4 of element i / 4.\n\
             @group(0) @binding({}) var<uniform> mlp_params: array<vec4<f32>, {vec4s}u>;\n\
             fn mlp_param(i: u32) -> f32 {{\n    return mlp_params[i >> 2u][i & 3u];\n}}\n",
            binding::MLP_PARAMS
        ),
    }
}

/// The generated f_H / f_D fetches (and, for the hardware path, the texture bindings).
fn direction_fetch(fetch: FetchPath) -> String {
    let (h, d) = match fetch {
        FetchPath::Exact => (
            "fetch(plane, taps(plane, uv, ADDRESSING_CLAMP), out, out_offset);".to_string(),
            "fetch(plane, taps(plane, uv, ADDRESSING_CLAMP), out, out_offset);".to_string(),
        ),
        FetchPath::Hardware => (
            "plane_texture_fetch(plane_tex_h, plane_clamp, plane.channels, uv, out, out_offset);".to_string(),
            "plane_texture_fetch(plane_tex_d, plane_clamp, plane.channels, uv, out, out_offset);".to_string(),
        ),
    };
    let bindings = match fetch {
        FetchPath::Exact => "// Bilinear fetches: 4 taps weighted in f32 (exact).\n".to_string(),
        FetchPath::Hardware => format!(
            "// Bilinear fetches: the texture unit's linear filter (hardware weights, shaders/plane_texture.wgsl).\n\
             @group(0) @binding({}) var plane_tex_u: texture_2d_array<f32>;\n\
             @group(0) @binding({}) var plane_tex_h: texture_2d_array<f32>;\n\
             @group(0) @binding({}) var plane_tex_d: texture_2d_array<f32>;\n\
             @group(0) @binding({}) var plane_repeat: sampler;\n\
             @group(0) @binding({}) var plane_clamp: sampler;\n",
            binding::PLANE_TEX_U,
            binding::PLANE_TEX_H,
            binding::PLANE_TEX_D,
            binding::PLANE_SAMPLER_REPEAT,
            binding::PLANE_SAMPLER_CLAMP
        ),
    };
    format!(
        "{bindings}\
         fn direction_fetch_h(plane: GpuPlane, uv: vec2<f32>, out: ptr<function, Activation>, out_offset: u32) {{\n    {h}\n}}\n\
         fn direction_fetch_d(plane: GpuPlane, uv: vec2<f32>, out: ptr<function, Activation>, out_offset: u32) {{\n    {d}\n}}\n"
    )
}

/// The generated `plane_value` (and, for f16, the `planes_f16` binding it reads).
fn plane_value(precision: PlanePrecision) -> String {
    match precision {
        PlanePrecision::F32 => "// Feature values: f32, exact.\n\
                                fn plane_value(i: u32) -> f32 {\n    return planes[i];\n}\n"
            .to_string(),
        PlanePrecision::F16 => format!(
            "// Feature values: binary16 pairs (btf_core::gpu_layout::pack_f16_pairs), value i in half i % 2 of word i / 2.\n\
             @group(0) @binding({}) var<storage, read> planes_f16: array<u32>;\n\
             fn plane_value(i: u32) -> f32 {{\n    return unpack2x16float(planes_f16[i >> 1u])[i & 1u];\n}}\n",
            binding::PLANES_F16
        ),
    }
}

fn compose(label: &'static str, opts: ShaderOptions, extra: &[Source]) -> Composed {
    let mut c = Composed::new(label);
    c.push("(generated)", &prelude(opts));
    // The f16 MLP's file needs `enable f16;` (and the device `SHADER_F16`): only when asked for.
    let f16: &[Source] = if opts.mlp == MlpArith::F16 { &[MLP_F16] } else { &[] };
    for s in EVAL_SOURCES.iter().chain(f16).chain(extra) {
        c.push(s.path, s.text);
    }
    c
}

/// The evaluator's shader (entry `eval_main`), labelled `"btf.eval"`.
pub fn eval_shader(opts: ShaderOptions) -> Composed {
    compose("btf.eval", opts, &[])
}

/// The evaluator's shader plus the stage-by-stage debug entries of `shaders/debug_stages.wgsl`
/// (`debug_half_diff`, `debug_concentric`, `debug_plane_point`, `debug_triangle_grid`,
/// `debug_plane_fetch`, `debug_mlp`), labelled `"btf.stage_debug"`. For parity tests only.
pub fn stage_debug_shader(opts: ShaderOptions) -> Composed {
    compose("btf.stage_debug", opts, &[DEBUG_STAGES])
}

/// The PCA evaluator's shader (entry `pca_main`), labelled `"btf.pca"`, for a model whose
/// coefficient plane has `coefficients` (3 K) channels: `Activation` holds them, rounded up to
/// a multiple of [`MLP_WIDTH_GRANULE`]. Errors outside 1..=`btf_core::model::plane::MAX_CHANNELS`.
pub fn pca_shader(coefficients: u32) -> Result<Composed, GpuError> {
    let cap = btf_core::model::plane::MAX_CHANNELS as u32;
    if coefficients == 0 || coefficients > cap {
        return Err(GpuError::Unsupported(format!("{coefficients} PCA coefficients outside 1..={cap}")));
    }
    let width = (coefficients.div_ceil(MLP_WIDTH_GRANULE) * MLP_WIDTH_GRANULE).min(cap);
    let mut c = Composed::new("btf.pca");
    c.push(
        "(generated)",
        &format!(
            "// Generated by crates/btf-gpu/src/shaders.rs: room for the 3 K PCA coefficients.\n\
             alias Activation = array<f32, {width}u>;\n{}",
            plane_value(PlanePrecision::F32)
        ),
    );
    for s in &PCA_SOURCES {
        c.push(s.path, s.text);
    }
    Ok(c)
}

// ---- The renderer: G-buffer, shading and tonemap passes. ----

/// `shaders/gbuffer.wgsl` (the renderer's raster pass).
pub const GBUFFER: Source = source!("gbuffer.wgsl");
/// `shaders/shade.wgsl` (the renderer's shading pass, appended to the evaluator's files).
pub const SHADE: Source = source!("shade.wgsl");
/// `shaders/forward.wgsl` (the forward path's fragment shader).
pub const FORWARD: Source = source!("forward.wgsl");
/// `shaders/tonemap.wgsl` (the renderer's tonemap pass).
pub const TONEMAP: Source = source!("tonemap.wgsl");

/// Side of the renderer's 2D compute workgroups (shading, tonemap). Must match
/// `RENDER_WORKGROUP_SIDE` in `shaders/shade.wgsl` and `TONEMAP_WORKGROUP_SIDE` in
/// `shaders/tonemap.wgsl`.
pub const RENDER_WORKGROUP_SIDE: u32 = 8;

/// Binding numbers of the renderer's shading pass (group 0, beside the evaluator's
/// [`binding`] numbers it shares: `PARAMS`, `PLANES`, `MLP_LAYERS`, `MLP_PARAMS`). Kept apart
/// from the evaluator's range so either can grow.
pub mod render_binding {
    /// `shade_params: GpuShadeParams` (uniform), `shaders/shade.wgsl`.
    pub const SHADE_PARAMS: u32 = 16;
    /// `gbuffer_pos: texture_2d<u32>`, `shaders/shade.wgsl`.
    pub const GBUFFER_POS: u32 = 17;
    /// `gbuffer_view: texture_2d<f32>`, `shaders/shade.wgsl`.
    pub const GBUFFER_VIEW: u32 = 18;
    /// `gbuffer_light: texture_2d<f32>`, `shaders/shade.wgsl`.
    pub const GBUFFER_LIGHT: u32 = 19;
    /// `hdr_out: texture_storage_2d<rgba32float, write>`, `shaders/shade.wgsl`.
    pub const HDR_OUT: u32 = 20;
}

/// The G-buffer pass (entries `gbuffer_vs`, `gbuffer_fs`), labelled `"btf.gbuffer"`:
/// `shaders/position.wgsl` then `shaders/gbuffer.wgsl`. Independent of the model.
pub fn gbuffer_shader() -> Composed {
    let mut c = Composed::new("btf.gbuffer");
    c.push("(generated)", &gbuffer_params_binding(0));
    for s in [POSITION, GBUFFER] {
        c.push(s.path, s.text);
    }
    c
}

/// The declaration of `gbuffer_params` (shaders/gbuffer.wgsl) in bind group `group`, binding 0.
fn gbuffer_params_binding(group: u32) -> String {
    format!(
        "// Generated by crates/btf-gpu/src/shaders.rs: the scene's uniforms.\n\
         @group({group}) @binding(0) var<uniform> gbuffer_params: GpuGBufferParams;\n"
    )
}

/// The forward path's shader (entries `gbuffer_vs` and `forward_fs`), labelled
/// `"btf.forward"`: the evaluator's shader for `opts`, `shaders/shade.wgsl` (its uniforms),
/// `shaders/gbuffer.wgsl` (the surface's query) and `shaders/forward.wgsl`, with the scene's
/// uniforms in group 1 so that group 0 holds the material's bindings alone.
pub fn forward_shader(opts: ShaderOptions) -> Composed {
    let mut c = compose("btf.forward", opts, &[SHADE, GBUFFER, FORWARD]);
    c.push("(generated)", &gbuffer_params_binding(1));
    c
}

/// The shading pass (entry `shade_main`), labelled `"btf.shade"`: the evaluator's shader for
/// `opts` (so every [`PositionalSource`] and representation it composes) plus
/// `shaders/shade.wgsl`.
pub fn shade_shader(opts: ShaderOptions) -> Composed {
    compose("btf.shade", opts, &[SHADE])
}

/// The tonemap pass (entry `tonemap_main`), labelled `"btf.tonemap"`.
pub fn tonemap_shader() -> Composed {
    let mut c = Composed::new("btf.tonemap");
    c.push(TONEMAP.path, TONEMAP.text);
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_maps_back_to_files() {
        let c = eval_shader(ShaderOptions::for_width(24).unwrap());
        let lines: Vec<&str> = c.source.lines().collect();
        for p in &c.parts[1..] {
            let text = EVAL_SOURCES.iter().find(|s| s.path == p.path).unwrap().text;
            for (i, l) in text.lines().enumerate() {
                assert_eq!(lines[p.first_line - 1 + i], l);
                assert_eq!(c.locate(p.first_line + i), Some((p.path.as_str(), i + 1)));
            }
        }
    }

    /// Every file under `shaders/` is named in the module docs' table and composed into some
    /// shader, so a new file cannot be forgotten in either place.
    #[test]
    fn every_shader_file_is_in_the_table() {
        let docs = include_str!("shaders.rs");
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shaders");
        let composed: Vec<Composed> = vec![
            stage_debug_shader(ShaderOptions::for_width(32).unwrap()),
            shade_shader(ShaderOptions::for_width(32).unwrap()),
            pca_shader(15).unwrap(),
            gbuffer_shader(),
            tonemap_shader(),
            forward_shader(ShaderOptions::for_width(32).unwrap()),
            eval_shader(ShaderOptions { mlp: MlpArith::F16, ..ShaderOptions::for_width(32).unwrap() }),
        ];
        let mut n = 0;
        for f in std::fs::read_dir(dir).unwrap() {
            let name = f.unwrap().file_name().into_string().unwrap();
            if !name.ends_with(".wgsl") {
                continue;
            }
            n += 1;
            let path = format!("shaders/{name}");
            assert!(docs.contains(&format!("//! | `{path}` |")), "{path} is missing from the table in shaders.rs");
            assert!(composed.iter().any(|c| c.parts.iter().any(|p| p.path == path)), "{path} is never composed");
        }
        assert!(n >= 22, "only {n} shader files found in {dir}");
    }

    /// The f16 fast path changes only the generated `plane_value`: naga validates it for every
    /// positional source, the shading pass included, and the exact path never declares
    /// `planes_f16`.
    #[test]
    fn f16_compositions_validate() {
        use naga::valid::{Capabilities, ValidationFlags, Validator};
        for positional in PositionalSource::ALL {
            for precision in [PlanePrecision::F32, PlanePrecision::F16] {
                let o = ShaderOptions { positional, precision, ..ShaderOptions::for_width(32).unwrap() };
                for c in [eval_shader(o), shade_shader(o)] {
                    let module = naga::front::wgsl::parse_str(&c.source)
                        .unwrap_or_else(|e| panic!("{} {o:?}: {}", c.label, e.emit_to_string(&c.source)));
                    Validator::new(ValidationFlags::all(), Capabilities::all())
                        .validate(&module)
                        .unwrap_or_else(|e| panic!("{} {o:?}: {}", c.label, e.emit_to_string(&c.source)));
                    let declares = c.source.contains("var<storage, read> planes_f16");
                    assert_eq!(declares, precision == PlanePrecision::F16, "{} {o:?}", c.label);
                }
            }
        }
    }

    /// The hardware-filtered path changes only the generated fetches: naga validates it
    /// (with f32 and f16 planes), it declares the textures and samplers, and the exact path
    /// does not.
    #[test]
    fn hardware_fetch_compositions_validate() {
        use naga::valid::{Capabilities, ValidationFlags, Validator};
        for fetch in [FetchPath::Exact, FetchPath::Hardware] {
            for precision in [PlanePrecision::F32, PlanePrecision::F16] {
                let o = ShaderOptions { fetch, precision, ..ShaderOptions::for_width(32).unwrap() };
                let c = eval_shader(o);
                let module = naga::front::wgsl::parse_str(&c.source)
                    .unwrap_or_else(|e| panic!("{} {o:?}: {}", c.label, e.emit_to_string(&c.source)));
                Validator::new(ValidationFlags::all(), Capabilities::all())
                    .validate(&module)
                    .unwrap_or_else(|e| panic!("{} {o:?}: {}", c.label, e.emit_to_string(&c.source)));
                let declares = c.source.contains("var plane_tex_u: texture_2d_array<f32>");
                assert_eq!(declares, fetch == FetchPath::Hardware, "{o:?}");
                assert_eq!(c.source.contains("plane_texture_fetch(plane_tex_u"), fetch == FetchPath::Hardware, "{o:?}");
            }
        }
    }

    #[test]
    fn widths_round_up_and_are_capped() {
        assert_eq!(ShaderOptions::for_width(24).unwrap().mlp_max_width, 32);
        assert_eq!(ShaderOptions::for_width(32).unwrap().mlp_max_width, 32);
        assert_eq!(ShaderOptions::for_width(256).unwrap().mlp_max_width, 256);
        assert!(ShaderOptions::for_width(257).is_err());
        assert!(ShaderOptions::for_width(0).is_err());
    }
}
