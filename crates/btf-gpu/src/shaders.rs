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
//! | `shaders/triangle_grid.wgsl` | `btf_core::synth::triangle_grid` (`skewed_coord`, `triangle_grid`) |
//! | `shaders/pyramid.wgsl` | `btf_core::synth::pyramid::Pyramid::{lod, fetch}` |
//! | `shaders/tiling.wgsl` | `btf_core::synth::tiling::fetch` |
//! | `shaders/patch.wgsl` | `btf_core::synth::patch::{patch_half_extent, patch_uv}` |
//! | `shaders/linear_blend.wgsl` | `btf_core::synth::linear_blend::fetch` |
//! | `shaders/histogram.wgsl` | `btf_core::synth::histogram::HistogramData::fetch`, `Decorrelation::unproject` |
//! | `shaders/rusinkiewicz.wgsl` | `btf_core::rusinkiewicz::half_diff` |
//! | `shaders/concentric.wgsl` | `btf_core::concentric::{disk_to_square, hemisphere_to_plane}` |
//! | `shaders/mlp.wgsl` | `btf_core::model::mlp::Mlp::eval_one` |
//! | `shaders/plane_fetch.wgsl` | `btf_core::model::plane::FeaturePlane::{taps, fetch}` |
//! | `shaders/triple_plane.wgsl` | `btf_core::model::neural::NeuralModel::eval_one` |
//! | `shaders/eval.wgsl` | the compute entry (`BtfModel::eval_batch`) |
//! | `shaders/debug_stages.wgsl` | one debug entry per stage, for parity tests only ([`stage_debug_shader`]) |
//!
//! Two things are generated here rather than written in a file:
//! - `MLP_MAX_WIDTH`, the length of the shader's per-invocation activation arrays: the model's
//!   widest layer rounded up to a multiple of [`MLP_WIDTH_GRANULE`], at most
//!   `btf_core::model::mlp::MAX_WIDTH` (256, the CPU's cap, so every model the CPU evaluates the
//!   GPU evaluates too). Rejected: a fixed 256, which makes every invocation carry 2 KiB of
//!   private arrays (registers or local memory on real GPUs) for a 32-wide model.
//! - `positional_fetch`, the source of f_U features ([`PositionalSource`]): the plain tiled
//!   plane, or a synthesis method's fetch (tiling through the pyramid, linear or histogram
//!   blending) reading its data through `params.synth` (`GpuSynth`). Every method's file is
//!   composed into every shader (unused functions cost nothing); only the call differs.
//!   Rejected: one shader with a runtime method switch, which would make every invocation carry
//!   the registers of the largest method.
//!
//! Bindings (group 0) are the constants of [`binding`]; host structs are in
//! `btf_core::gpu_layout`, each checked against naga's layout by `tests/shaders_naga.rs`.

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
    /// `planes: array<f32>`, `shaders/plane_fetch.wgsl`.
    pub const PLANES: u32 = 2;
    /// `mlp_layers: GpuMlpLayers` (uniform), `shaders/mlp.wgsl`.
    pub const MLP_LAYERS: u32 = 3;
    /// `mlp_params: array<f32>`, `shaders/mlp.wgsl`.
    pub const MLP_PARAMS: u32 = 4;
    /// `out_rgb: array<vec4<f32>>` (read-write), `shaders/eval.wgsl`.
    pub const OUT_RGB: u32 = 5;
    /// `debug_in: array<f32>`, `shaders/debug_stages.wgsl` (stage tests only).
    pub const DEBUG_IN: u32 = 6;
    /// `debug_out: array<f32>` (read-write), `shaders/debug_stages.wgsl` (stage tests only).
    pub const DEBUG_OUT: u32 = 7;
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
/// `shaders/rusinkiewicz.wgsl`.
pub const RUSINKIEWICZ: Source = source!("rusinkiewicz.wgsl");
/// `shaders/concentric.wgsl`.
pub const CONCENTRIC: Source = source!("concentric.wgsl");
/// `shaders/mlp.wgsl`.
pub const MLP: Source = source!("mlp.wgsl");
/// `shaders/plane_fetch.wgsl`.
pub const PLANE_FETCH: Source = source!("plane_fetch.wgsl");
/// `shaders/triple_plane.wgsl`.
pub const TRIPLE_PLANE: Source = source!("triple_plane.wgsl");
/// `shaders/eval.wgsl`.
pub const EVAL: Source = source!("eval.wgsl");
/// `shaders/debug_stages.wgsl`.
pub const DEBUG_STAGES: Source = source!("debug_stages.wgsl");

/// The evaluator's files in dependency order (after the generated prelude).
pub const EVAL_SOURCES: [Source; 14] = [
    POSITION,
    HASH,
    TRIANGLE_GRID,
    RUSINKIEWICZ,
    CONCENTRIC,
    MLP,
    PLANE_FETCH,
    PYRAMID,
    TILING,
    PATCH,
    LINEAR_BLEND,
    HISTOGRAM,
    TRIPLE_PLANE,
    EVAL,
];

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
}

impl PositionalSource {
    /// Every source.
    pub const ALL: [PositionalSource; 4] =
        [PositionalSource::Tiled, PositionalSource::Tiling, PositionalSource::Linear, PositionalSource::Histogram];
}

/// What a composed shader depends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShaderOptions {
    /// Length of the activation arrays (see the module docs); [`ShaderOptions::for_width`]
    /// rounds and checks it.
    pub mlp_max_width: u32,
    /// The source of f_U.
    pub positional: PositionalSource,
}

impl ShaderOptions {
    /// Options for a model whose widest MLP layer (inputs included) has `widest` neurons.
    /// Errors when it exceeds `btf_core::model::mlp::MAX_WIDTH` or is 0.
    pub fn for_width(widest: u32) -> Result<Self, GpuError> {
        let cap = btf_core::model::mlp::MAX_WIDTH as u32;
        if widest == 0 || widest > cap {
            return Err(GpuError::Unsupported(format!("MLP width {widest} outside 1..={cap}")));
        }
        let mlp_max_width = widest.div_ceil(MLP_WIDTH_GRANULE) * MLP_WIDTH_GRANULE;
        Ok(Self { mlp_max_width: mlp_max_width.min(cap), positional: PositionalSource::Tiled })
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

    fn push(&mut self, path: &str, text: &str) {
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
    let positional = match opts.positional {
        PositionalSource::Tiled => "tiled_plane_fetch(plane_u, pos, out, out_offset);",
        PositionalSource::Tiling => "tiling_fetch(params.synth, pos, footprint, out, out_offset);",
        PositionalSource::Linear => "linear_blend_fetch(params.synth, pos, footprint, out, out_offset);",
        PositionalSource::Histogram => "histogram_fetch(params.synth, pos, footprint, out, out_offset);",
    };
    format!(
        "// Generated by crates/btf-gpu/src/shaders.rs.\n\
         const MLP_MAX_WIDTH: u32 = {}u;\n\
         // The source of f_U ({:?}).\n\
         fn positional_fetch(plane_u: GpuPlane, pos: PlanePoint, footprint: f32, out: ptr<function, Activation>, out_offset: u32) {{\n    \
         {positional}\n\
         }}\n",
        opts.mlp_max_width, opts.positional
    )
}

fn compose(label: &'static str, opts: ShaderOptions, extra: &[Source]) -> Composed {
    let mut c = Composed::new(label);
    c.push("(generated)", &prelude(opts));
    for s in EVAL_SOURCES.iter().chain(extra) {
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

    #[test]
    fn widths_round_up_and_are_capped() {
        assert_eq!(ShaderOptions::for_width(24).unwrap().mlp_max_width, 32);
        assert_eq!(ShaderOptions::for_width(32).unwrap().mlp_max_width, 32);
        assert_eq!(ShaderOptions::for_width(256).unwrap().mlp_max_width, 256);
        assert!(ShaderOptions::for_width(257).is_err());
        assert!(ShaderOptions::for_width(0).is_err());
    }
}
