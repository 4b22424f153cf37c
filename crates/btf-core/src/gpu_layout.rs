//! Host structs shared with the WGSL shaders, and the packing of a model into GPU buffers.
//!
//! btf-core owns every layout the GPU reads, so a layout change is made (and reviewed) next to
//! the math it carries; btf-gpu only uploads what [`GpuNeuralData::from_model`] packs. Each
//! struct is `#[repr(C)]`, `bytemuck::Pod`, made of scalars and 2-/4-vectors with explicit
//! padding (never a 3-vector, whose WGSL alignment of 16 bytes differs from `[f32; 3]`), and its
//! doc comment names its WGSL twin. A CPU-only test in btf-gpu checks each size against naga's
//! struct span of the composed shaders.
//!
//! Buffers (binding numbers in `btf_gpu::shaders`):
//! - `planes`: every feature plane's f32 data, one after the other (f_U, then f_H and f_D for
//!   Triple Plane), each in [`FeaturePlane`]'s order (row-major, channels innermost);
//!   a [`GpuPlane`] says where each one starts. Plain storage, not textures: fetches weight the
//!   4 texels in f32 in the shader (exact parity), and storage needs no format or size rules.
//! - `mlp_layers` ([`GpuMlpLayers`], a small uniform: every invocation reads the same entries,
//!   which hardware GPUs broadcast from their constant caches; on lavapipe it measured the same
//!   as a storage table) and `mlp_params` (storage): per layer the weights (`[n_out][n_in]`
//!   row-major, as [`Layer::weight`]) then the biases.
//! - `queries` ([`GpuQuery`] per query) in, one `vec4<f32>` (RGB, 0) per query out.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::model::PositionalFeatures;
use crate::model::Query;
use crate::model::neural::NeuralModel;
use crate::model::plane::FeaturePlane;
use crate::model::{Repr, mlp::Layer};
use crate::position::PlanePoint;
use crate::synth::pyramid::{Filter, Pyramid};
use crate::synth::{Placement, SynthMethod, Synthesizer};

/// [`GpuNeural::repr`] of a Triple Plane model. Must match `REPR_TRIPLE_PLANE` in
/// `shaders/triple_plane.wgsl`.
pub const REPR_TRIPLE_PLANE: u32 = 0;
/// [`GpuNeural::repr`] of a NeuMIP-like model. Must match `REPR_NEUMIP` in
/// `shaders/triple_plane.wgsl`.
pub const REPR_NEUMIP: u32 = 1;

/// A [`PlanePoint`] as the GPU reads it (16 bytes). Must match `PlanePoint` in
/// `shaders/position.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuPlanePoint {
    /// The integer cell (`vec2<i32>`).
    pub cell: [i32; 2],
    /// The fraction in [0, 1) (`vec2<f32>`).
    pub frac: [f32; 2],
}

impl From<PlanePoint> for GpuPlanePoint {
    fn from(p: PlanePoint) -> Self {
        Self { cell: p.cell.to_array(), frac: p.frac.to_array() }
    }
}

/// One query as the GPU reads it (48 bytes). Must match `GpuQuery` in `shaders/eval.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuQuery {
    /// Position on the infinite plane.
    pub pos: GpuPlanePoint,
    /// `view` (x, y, z), and in w the footprint in example widths ([`Query::footprint`]).
    pub view: [f32; 4],
    /// `light` (x, y, z), and 0 in w (padding).
    pub light: [f32; 4],
}

impl From<&Query> for GpuQuery {
    fn from(q: &Query) -> Self {
        let (v, l) = (q.view.vec(), q.light.vec());
        Self { pos: q.pos.into(), view: [v.x, v.y, v.z, q.footprint], light: [l.x, l.y, l.z, 0.0] }
    }
}

/// Where a feature plane lies in the `planes` buffer (16 bytes). Must match `GpuPlane` in
/// `shaders/plane_fetch.wgsl`. All zero for an absent plane.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuPlane {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Features per texel.
    pub channels: u32,
    /// Index (in f32 elements) of the plane's first value in `planes`.
    pub offset: u32,
}

/// One dense layer (16 bytes). Must match `GpuLayer` in `shaders/mlp.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuLayer {
    /// Inputs.
    pub n_in: u32,
    /// Outputs.
    pub n_out: u32,
    /// Index (in f32 elements) of `weight[0][0]` in `mlp_params`.
    pub weight_offset: u32,
    /// Index of `bias[0]` in `mlp_params`.
    pub bias_offset: u32,
}

/// Layers an MLP may have on the GPU: the most hidden layers a
/// [`NeuralConfig`](crate::model::neural::NeuralConfig) accepts (16) plus the output layer.
/// Must match `MLP_MAX_LAYERS` in `shaders/mlp.wgsl`.
pub const MLP_MAX_LAYERS: usize = 17;

/// The layer table (272 bytes). Must match `GpuMlpLayers` in `shaders/mlp.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuMlpLayers {
    /// Layers, input first; entries past `GpuNeural::n_layers` are zero.
    pub layers: [GpuLayer; MLP_MAX_LAYERS],
}

/// A neural model's shape (64 bytes). Must match `GpuNeural` in `shaders/triple_plane.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuNeural {
    /// [`REPR_TRIPLE_PLANE`] or [`REPR_NEUMIP`].
    pub repr: u32,
    /// Layers of the MLP.
    pub n_layers: u32,
    /// 1 when the output layer has a ReLU.
    pub output_relu: u32,
    /// Padding (0).
    pub pad0: u32,
    /// f_U.
    pub plane_u: GpuPlane,
    /// f_H (zero for NeuMIP-like).
    pub plane_h: GpuPlane,
    /// f_D (zero for NeuMIP-like).
    pub plane_d: GpuPlane,
}

/// Levels a [`GpuPyramid`] holds at most: a plane side is at most 2^14 texels, so 15 levels.
/// Must match `PYRAMID_MAX_LEVELS` in `shaders/pyramid.wgsl`.
pub const PYRAMID_MAX_LEVELS: usize = 15;

/// [`GpuPyramid::filter_mode`] of [`Filter::Linear`] (trilinear). Must match `FILTER_LINEAR` in
/// `shaders/pyramid.wgsl`.
pub const FILTER_LINEAR: u32 = 0;
/// [`GpuPyramid::filter_mode`] of [`Filter::Nearest`]. Must match `FILTER_NEAREST` in
/// `shaders/pyramid.wgsl`.
pub const FILTER_NEAREST: u32 = 1;

/// The prefiltered levels of a plane ([`Pyramid`]) located in the `planes` buffer (256 bytes).
/// Must match `GpuPyramid` in `shaders/pyramid.wgsl`. All zero when the evaluator fetches the
/// plain tiled plane.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuPyramid {
    /// Levels in use (1..=[`PYRAMID_MAX_LEVELS`]; 0 when unused).
    pub n_levels: u32,
    /// [`FILTER_LINEAR`] or [`FILTER_NEAREST`] (`filter` is a reserved word in WGSL).
    pub filter_mode: u32,
    /// max(width, height) of level 0 in texels (the `side` of `synth::tiling::fetch`).
    pub side: f32,
    /// Padding (0).
    pub pad0: u32,
    /// Each level's place in `planes`, level 0 first; entries past `n_levels` are zero.
    pub levels: [GpuPlane; PYRAMID_MAX_LEVELS],
}

impl GpuPyramid {
    /// Appends every level of `pyramid` to `planes` and says where they are. Errors when a
    /// level would not be addressable with u32 indices or memory runs out.
    pub fn pack(pyramid: &Pyramid, planes: &mut Vec<f32>) -> Result<Self> {
        let levels = pyramid.levels();
        if levels.len() > PYRAMID_MAX_LEVELS {
            return Err(Error::InvalidArgument(format!(
                "{} pyramid levels; the GPU takes at most {PYRAMID_MAX_LEVELS}",
                levels.len()
            )));
        }
        let mut out = Self {
            n_levels: levels.len() as u32,
            filter_mode: match pyramid.filter() {
                Filter::Linear => FILTER_LINEAR,
                Filter::Nearest => FILTER_NEAREST,
            },
            side: levels[0].width().max(levels[0].height()) as f32,
            ..Self::default()
        };
        for (slot, level) in out.levels.iter_mut().zip(levels) {
            *slot = push_plane(planes, level)?;
        }
        Ok(out)
    }
}

/// [`GpuSynth::placement`] of [`Placement::Inside`]. Must match `PLACEMENT_INSIDE` in
/// `shaders/patch.wgsl`.
pub const PLACEMENT_INSIDE: u32 = 0;
/// [`GpuSynth::placement`] of [`Placement::Wrap`]. Must match `PLACEMENT_WRAP` in
/// `shaders/patch.wgsl`.
pub const PLACEMENT_WRAP: u32 = 1;

/// A synthesis method's per-model data (288 bytes): its parameters and where its derived data
/// lies in the `planes` buffer. Must match `GpuSynth` in `shaders/eval.wgsl`. All zero when the
/// evaluator fetches the plain tiled plane. Which method runs is fixed when the shader is
/// composed (`btf_gpu::shaders::PositionalSource`), not read from here.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuSynth {
    /// Seed of the patch placements (`SynthOptions::seed`).
    pub seed: u32,
    /// [`PLACEMENT_INSIDE`] or [`PLACEMENT_WRAP`].
    pub placement: u32,
    /// Channels of the example.
    pub channels: u32,
    /// Histogram blending: LUT entries per channel and row.
    pub lut_width: u32,
    /// Histogram blending: LUT rows (one per pyramid level).
    pub lut_rows: u32,
    /// Histogram blending: index in `planes` of the LUT (rows x channels x width, row-major).
    pub lut_offset: u32,
    /// Histogram blending: index in `planes` of the PCA mean (C values).
    pub mean_offset: u32,
    /// Histogram blending: index in `planes` of the PCA basis (C x C, row k = eigenvector k).
    pub basis_offset: u32,
    /// The pyramid fetched (the example's; the Gaussianized example's for histogram blending).
    pub pyramid: GpuPyramid,
}

impl GpuSynth {
    /// Packs `synth`'s data after the model's planes in `planes`. Errors for methods without
    /// a GPU path (hex-tiling, quilting) and when `planes` would not be u32-addressable.
    pub fn pack(synth: &Synthesizer, planes: &mut Vec<f32>) -> Result<Self> {
        let o = synth.options();
        let mut out = Self {
            seed: o.seed,
            placement: match o.placement {
                Placement::Inside => PLACEMENT_INSIDE,
                Placement::Wrap => PLACEMENT_WRAP,
            },
            channels: synth.channels() as u32,
            ..Self::default()
        };
        match synth.method() {
            SynthMethod::Tiling | SynthMethod::Linear => {
                // The synthesizer's own pyramid is private to it; rebuilding it from the
                // example gives the same levels (a deterministic function of the example).
                let pyramid = Pyramid::new(synth.example().clone())?.with_filter(o.filter);
                out.pyramid = GpuPyramid::pack(&pyramid, planes)?;
            }
            SynthMethod::Histogram => {
                let h = synth.histogram().expect("invariant: a histogram synthesizer has its data");
                out.pyramid = GpuPyramid::pack(h.gaussian(), planes)?;
                out.lut_width = h.lut_width();
                out.lut_rows = h.lut_rows();
                out.lut_offset = push_values(planes, h.lut())?;
                out.mean_offset = push_values(planes, h.decorrelation().mean())?;
                out.basis_offset = push_values(planes, h.decorrelation().basis())?;
            }
            other => return Err(Error::InvalidArgument(format!("synthesis method {other} has no GPU path yet"))),
        }
        Ok(out)
    }
}

/// Appends `values` to `planes`: where they start.
fn push_values(planes: &mut Vec<f32>, values: &[f32]) -> Result<u32> {
    let offset = u32_index(planes.len(), "feature planes")?;
    planes.try_reserve(values.len()).map_err(|_| Error::InvalidSize("feature planes: out of memory".into()))?;
    planes.extend_from_slice(values);
    u32_index(planes.len(), "feature planes")?;
    Ok(offset)
}

/// Appends `p`'s data to `planes`: where it starts.
fn push_plane(planes: &mut Vec<f32>, p: &FeaturePlane) -> Result<GpuPlane> {
    let offset = u32_index(planes.len(), "feature planes")?;
    planes.try_reserve(p.data().len()).map_err(|_| Error::InvalidSize("feature planes: out of memory".into()))?;
    planes.extend_from_slice(p.data());
    u32_index(planes.len(), "feature planes")?;
    Ok(GpuPlane { width: p.width(), height: p.height(), channels: p.channels() as u32, offset })
}

/// The uniform of one dispatch of the evaluator (368 bytes). Must match `GpuEvalParams` in
/// `shaders/eval.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuEvalParams {
    /// Queries in this dispatch; invocations past it return at once.
    pub n_queries: u32,
    /// Padding (0).
    pub pad0: u32,
    /// Padding (0).
    pub pad1: u32,
    /// Padding (0).
    pub pad2: u32,
    /// The model.
    pub model: GpuNeural,
    /// The synthesis method's data (zero for the plain tiled plane).
    pub synth: GpuSynth,
}

/// A neural model packed into the evaluator's buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct GpuNeuralData {
    /// The model's shape and plane locations.
    pub model: GpuNeural,
    /// Every plane's data (see the module docs).
    pub planes: Vec<f32>,
    /// One entry per MLP layer.
    pub layers: GpuMlpLayers,
    /// Weights and biases.
    pub mlp_params: Vec<f32>,
    /// The widest MLP layer (inputs included): what the shader's activation arrays must hold.
    pub max_width: u32,
}

impl GpuNeuralData {
    /// Packs a validated model. Errors when the model is inconsistent ([`NeuralModel::validate`])
    /// or a buffer would not be addressable with u32 element indices.
    pub fn from_model(model: &NeuralModel) -> Result<Self> {
        model.validate()?;
        let repr = match model.config.repr {
            Repr::TriplePlane => REPR_TRIPLE_PLANE,
            Repr::NeuMip => REPR_NEUMIP,
            other => return Err(Error::InvalidArgument(format!("{} has no GPU evaluator", other.name()))),
        };
        let mut planes = Vec::new();
        let mut push_plane = |p: &FeaturePlane| push_plane(&mut planes, p);
        let plane_u = push_plane(&model.plane_u)?;
        let (plane_h, plane_d) = match (&model.plane_h, &model.plane_d) {
            (Some(h), Some(d)) => (push_plane(h)?, push_plane(d)?),
            _ => (GpuPlane::default(), GpuPlane::default()),
        };
        if model.mlp.layers.len() > MLP_MAX_LAYERS {
            return Err(Error::InvalidArgument(format!(
                "{} MLP layers; the GPU evaluator takes at most {MLP_MAX_LAYERS}",
                model.mlp.layers.len()
            )));
        }
        let mut layers = GpuMlpLayers::default();
        let mut mlp_params = Vec::with_capacity(model.mlp.param_count());
        for (k, Layer { n_in, n_out, weight, bias }) in model.mlp.layers.iter().enumerate() {
            let weight_offset = u32_index(mlp_params.len(), "MLP parameters")?;
            mlp_params.extend_from_slice(weight);
            let bias_offset = u32_index(mlp_params.len(), "MLP parameters")?;
            mlp_params.extend_from_slice(bias);
            layers.layers[k] = GpuLayer { n_in: *n_in as u32, n_out: *n_out as u32, weight_offset, bias_offset };
        }
        let max_width = model.mlp.widths().into_iter().max().unwrap_or(0) as u32;
        let gpu = GpuNeural {
            repr,
            n_layers: model.mlp.layers.len() as u32,
            output_relu: model.mlp.output_relu as u32,
            pad0: 0,
            plane_u,
            plane_h,
            plane_d,
        };
        Ok(Self { model: gpu, planes, layers, mlp_params, max_width })
    }
}

fn u32_index(n: usize, what: &str) -> Result<u32> {
    u32::try_from(n).map_err(|_| Error::InvalidSize(format!("{what}: {n} values exceed u32 indexing")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Direction;
    use crate::model::neural::NeuralConfig;
    use glam::{IVec2, Vec2, Vec3};

    #[test]
    fn sizes_are_what_the_docs_say() {
        assert_eq!(size_of::<GpuPlanePoint>(), 16);
        assert_eq!(size_of::<GpuQuery>(), 48);
        assert_eq!(size_of::<GpuPlane>(), 16);
        assert_eq!(size_of::<GpuLayer>(), 16);
        assert_eq!(size_of::<GpuMlpLayers>(), 16 * MLP_MAX_LAYERS);
        assert_eq!(size_of::<GpuNeural>(), 64);
        assert_eq!(size_of::<GpuPyramid>(), 256);
        assert_eq!(size_of::<GpuSynth>(), 288);
        assert_eq!(size_of::<GpuEvalParams>(), 368);
    }

    #[test]
    fn packs_planes_and_layers_in_order() {
        let m = NeuralModel::new(NeuralConfig::triple_plane(), 5, 3, Vec3::splat(0.2), 1).unwrap();
        let g = GpuNeuralData::from_model(&m).unwrap();
        assert_eq!(g.model.repr, REPR_TRIPLE_PLANE);
        assert_eq!(g.model.plane_u, GpuPlane { width: 5, height: 3, channels: 8, offset: 0 });
        assert_eq!(g.model.plane_h.offset, 5 * 3 * 8);
        assert_eq!(g.model.plane_d.offset, 5 * 3 * 8 + 32 * 32 * 8);
        assert_eq!(&g.planes[g.model.plane_d.offset as usize..], m.plane_d.as_ref().unwrap().data());
        assert_eq!(g.model.n_layers, 4);
        assert_eq!(
            g.layers.layers[3],
            GpuLayer {
                n_in: 32,
                n_out: 3,
                weight_offset: 2 * 32 * 33 + 24 * 32 + 32,
                bias_offset: 2 * 32 * 33 + 24 * 32 + 32 + 96
            }
        );
        assert_eq!(g.layers.layers[4], GpuLayer::default());
        assert_eq!(g.mlp_params, m.mlp.params(), "same flat order as Mlp::params");
        assert_eq!(g.max_width, 32);
        let n = NeuralModel::new(NeuralConfig::neumip(), 4, 4, Vec3::splat(0.2), 1).unwrap();
        let g = GpuNeuralData::from_model(&n).unwrap();
        assert_eq!((g.model.repr, g.model.plane_h), (REPR_NEUMIP, GpuPlane::default()));
    }

    #[test]
    fn query_carries_footprint_in_view_w() {
        let v = Direction::from_spherical(0.3, 1.0).unwrap();
        let mut q = Query::new(PlanePoint::new(IVec2::new(1 << 30, -7), Vec2::new(0.25, 0.5)), v, v);
        q.footprint = 0.125;
        let g = GpuQuery::from(&q);
        assert_eq!(g.pos.cell, [1 << 30, -7]);
        assert_eq!(g.view[3], 0.125);
        assert_eq!(g.light[3], 0.0);
    }
}
