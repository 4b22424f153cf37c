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
//! - `planes_f16` (the f16 fast path only, [`pack_f16_pairs`]): the same values as `planes`
//!   rounded to binary16, two per u32, at the same indices; the feature fetches read it, a
//!   method's tables (LUT rows, PCA mean and basis) still come from `planes`.
//! - the hardware-filtered fast path (`btf_gpu::FetchPath::Hardware`) also uploads f_U, f_H
//!   and f_D as 2D array textures, [`plane_texture_layers`] (RGBA layers of 4 channels), and
//!   optionally as binary16 ([`f16_bits`]); the buffers above stay.
//! - `mlp_layers` ([`GpuMlpLayers`], a small uniform: every invocation reads the same entries,
//!   which hardware GPUs broadcast from their constant caches; on lavapipe it measured the same
//!   as a storage table) and `mlp_params` (a uniform `array<vec4<f32>, N>` where it fits, else
//!   storage: `btf_gpu::MlpParams`): per layer the weights (`[n_out][n_in]`
//!   row-major, as [`Layer::weight`](crate::model::mlp::Layer::weight)) then the biases.
//! - `queries` ([`GpuQuery`] per query) in, one `vec4<f32>` (RGB, 0) per query out.
//! - A synthesis method's derived data ([`GpuSynth::pack`]: pyramids, LUT rows, PCA mean and
//!   basis, the quilt) is appended to `planes` and located by [`GpuSynth`] in the dispatch
//!   uniform ([`GpuEvalParams`]).
//! - The PCA-K baseline ([`GpuPcaData::from_model`]) uses the same bindings with its own
//!   uniform ([`GpuPcaParams`]): its coefficient plane, mean and basis ABRDFs, fitted flags and
//!   measured directions are all in `planes`; it has no MLP.

mod neural;
mod pca;
mod synth;

pub use neural::*;
pub use pca::*;
pub use synth::*;

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::model::Query;
use crate::model::plane::FeaturePlane;
use crate::position::PlanePoint;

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
/// `shaders/plane.wgsl`. All zero for an absent plane.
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

/// Appends `values` to `planes`: where they start.
pub(crate) fn push_values(planes: &mut Vec<f32>, values: &[f32]) -> Result<u32> {
    let offset = u32_index(planes.len(), "feature planes")?;
    planes.try_reserve(values.len()).map_err(|_| Error::InvalidSize("feature planes: the allocation failed".into()))?;
    planes.extend_from_slice(values);
    u32_index(planes.len(), "feature planes")?;
    Ok(offset)
}

/// Appends `p`'s data to `planes`: where it starts.
pub(crate) fn push_plane(planes: &mut Vec<f32>, p: &FeaturePlane) -> Result<GpuPlane> {
    let offset = u32_index(planes.len(), "feature planes")?;
    planes
        .try_reserve(p.data().len())
        .map_err(|_| Error::InvalidSize("feature planes: the allocation failed".into()))?;
    planes.extend_from_slice(p.data());
    u32_index(planes.len(), "feature planes")?;
    Ok(GpuPlane { width: p.width(), height: p.height(), channels: p.channels() as u32, offset })
}

/// The uniform of one dispatch of the evaluator (496 bytes). Must match `GpuEvalParams` in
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

/// The largest finite IEEE binary16 value: what [`pack_f16_pairs`] accepts in magnitude.
pub use crate::num::F16_MAX;

/// The f16 copy of the `planes` buffer for the evaluator's f16 fast path
/// (`btf_gpu::PlanePrecision::F16`): value `i` as IEEE binary16 (rounded to nearest, ties to
/// even) in the low half of word `i / 2` when `i` is even, the high half when odd, which is
/// the order of WGSL's `unpack2x16float` (`.x` from bits 0..16). The shader reads value `i` at
/// the same index as in the f32 buffer (`plane_value` in the composed prelude), so no layout
/// changes. Rounding to binary16 moves a normal value by at most 2^-11 of itself, a subnormal one
/// (below 2^-14) by at most 2^-25.
///
/// Errors on a non-finite value or one beyond [`F16_MAX`] in magnitude (saying which index),
/// rather than storing infinity.
pub fn pack_f16_pairs(values: &[f32]) -> Result<Vec<u32>> {
    let half = crate::num::f16_bits(values, "the feature planes", "use the exact f32 path")?;
    Ok(half.chunks(2).map(|p| p[0] as u32 | (p.get(1).map_or(0, |&v| v as u32) << 16)).collect())
}

/// The texels of `plane` (located in `planes`) as the layers of a 2D array texture of RGBA
/// texels for the hardware-filtered fast path (`btf_gpu::FetchPath::Hardware`, read by
/// `plane_texture_fetch` in `shaders/plane_texture.wgsl`): ceil(C / 4) layers, one after the
/// other, each row-major; channel `4 l + k` of texel (x, y) is component `k` of texel (x, y) of
/// layer `l`, and the padding channels of the last layer are 0. Returns the texels and the
/// number of layers (at least 1). Errors when `plane` does not lie inside `planes`.
pub fn plane_texture_layers(planes: &[f32], plane: GpuPlane) -> Result<(Vec<[f32; 4]>, u32)> {
    let (w, h, c) = (plane.width as usize, plane.height as usize, plane.channels as usize);
    let start = plane.offset as usize;
    let end = w.checked_mul(h).and_then(|n| n.checked_mul(c)).and_then(|n| n.checked_add(start));
    let data = match end {
        Some(end) if end <= planes.len() && w > 0 && h > 0 && c > 0 => &planes[start..end],
        _ => {
            return Err(Error::InvalidArgument(format!(
                "plane {w} x {h} x {c} at {start} does not lie inside {} plane values",
                planes.len()
            )));
        }
    };
    let layers = c.div_ceil(4);
    let mut texels = vec![[0.0f32; 4]; layers * w * h];
    for (t, values) in data.chunks_exact(c).enumerate() {
        for (ch, &v) in values.iter().enumerate() {
            texels[(ch / 4) * w * h + t][ch % 4] = v;
        }
    }
    Ok((texels, layers as u32))
}

/// `values` as IEEE binary16 bits (rounded to nearest, ties to even), for Rgba16Float textures
/// of the hardware-filtered path. Errors as [`pack_f16_pairs`] on what f16 cannot hold.
pub fn f16_bits(values: &[f32]) -> Result<Vec<u16>> {
    crate::num::f16_bits(values, "a feature texture", "use f32 textures or the exact path")
}

pub(crate) fn u32_index(n: usize, what: &str) -> Result<u32> {
    u32::try_from(n).map_err(|_| Error::InvalidSize(format!("{what}: {n} values exceed u32 indexing")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Direction;
    use crate::model::neural::{NeuralConfig, NeuralModel};
    use crate::model::pca::PcaModel;
    use crate::synth::decorrelate::Decorrelation;
    use crate::synth::{SynthMethod, Synthesizer};
    use glam::{IVec2, Vec2, Vec3};

    #[test]
    fn plane_texture_layers_put_four_channels_per_layer() {
        // A 2 x 1 plane of 5 channels after 3 unrelated values.
        let mut planes = vec![9.0, 9.0, 9.0];
        planes.extend((0..10).map(|v| v as f32));
        let plane = GpuPlane { width: 2, height: 1, channels: 5, offset: 3 };
        let (t, layers) = plane_texture_layers(&planes, plane).unwrap();
        assert_eq!(layers, 2);
        assert_eq!(t, vec![[0.0, 1.0, 2.0, 3.0], [5.0, 6.0, 7.0, 8.0], [4.0, 0.0, 0.0, 0.0], [9.0, 0.0, 0.0, 0.0]]);
        let outside = GpuPlane { offset: 4, ..plane };
        assert!(plane_texture_layers(&planes, outside).is_err());
        assert_eq!(f16_bits(&[1.0, -2.0]).unwrap(), vec![0x3c00, 0xc000]);
        assert!(f16_bits(&[0.0, 1e5]).unwrap_err().to_string().contains("index 1"));
    }

    #[test]
    fn sizes_are_what_the_docs_say() {
        assert_eq!(size_of::<GpuPlanePoint>(), 16);
        assert_eq!(size_of::<GpuQuery>(), 48);
        assert_eq!(size_of::<GpuPlane>(), 16);
        assert_eq!(size_of::<GpuLayer>(), 16);
        assert_eq!(size_of::<GpuMlpLayers>(), 16 * MLP_MAX_LAYERS);
        assert_eq!(size_of::<GpuNeural>(), 80);
        assert_eq!(size_of::<GpuPyramid>(), 256);
        assert_eq!(size_of::<GpuSynth>(), 400);
        assert_eq!(size_of::<GpuEvalParams>(), 496);
        assert_eq!(size_of::<GpuPca>(), 64);
        assert_eq!(size_of::<GpuPcaParams>(), 80);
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
    fn packs_hex_and_quilt_synthesizers() {
        use crate::synth::{HexOptions, QuiltOptions, SynthOptions};
        let mut r = crate::rng::Rng::new(2);
        let ex = FeaturePlane::from_data(9, 7, 3, (0..9 * 7 * 3).map(|_| r.f32()).collect()).unwrap();
        let hex = HexOptions { contrast: 0.6, rotation: 0.25, falloff: 0.4, exponent: 5.0 };
        let s = Synthesizer::new(ex.clone(), SynthOptions { hex, ..SynthOptions::new(SynthMethod::Hex) }).unwrap();
        let mut planes = vec![0.0; 10];
        let g = GpuSynth::pack(&s, &mut planes).unwrap();
        let d = Decorrelation::new(&ex);
        assert_eq!(g.pyramid.levels[0], GpuPlane { width: 9, height: 7, channels: 3, offset: 10 });
        assert_eq!(&planes[10..10 + 9 * 7 * 3], ex.data(), "level 0 is the example");
        assert_eq!(&planes[g.mean_offset as usize..][..3], d.mean());
        assert_eq!(&planes[g.basis_offset as usize..][..9], d.basis());
        assert_eq!(planes.len(), g.basis_offset as usize + 9, "the basis comes last");
        assert_eq!((g.hex_contrast, g.hex_rotation, g.hex_falloff, g.hex_exponent), (0.6, 0.25, 0.4, 5.0));
        assert_eq!((g.importance_min, g.importance_max), (d.axis_min()[0], d.axis_max()[0]));
        assert_eq!((g.quilt_example_width, g.lut_width), (0, 0), "other methods' fields stay zero");
        let quilt = QuiltOptions { size: 2.0, ..QuiltOptions::default() };
        let s = Synthesizer::new(ex.clone(), SynthOptions { quilt, ..SynthOptions::new(SynthMethod::Quilt) }).unwrap();
        let mut planes = Vec::new();
        let g = GpuSynth::pack(&s, &mut planes).unwrap();
        let q = s.quilt().unwrap().plane();
        assert_eq!(g.pyramid.levels[0], GpuPlane { width: q.width(), height: q.height(), channels: 3, offset: 0 });
        assert_eq!(&planes[..q.data().len()], q.data(), "level 0 is the quilt");
        assert_eq!((g.quilt_example_width, g.quilt_example_height), (9, 7));
        assert_eq!(g.pyramid.side, q.width().max(q.height()) as f32);
    }

    #[test]
    fn packs_a_pca_model_and_rejects_inconsistent_ones() {
        use crate::direction::DirectionSet;
        use crate::samples::{BtfMeta, BtfSamples, Precision};
        let views = DirectionSet::from_angles("v", vec![[0.0, 0.0], [0.5, 0.0], [0.5, 2.0]]).unwrap();
        let lights = DirectionSet::from_angles("l", vec![[0.2, 1.0], [0.7, 3.0]]).unwrap();
        let mut b = BtfSamples::zeros(views, lights, 3, 2, Precision::F32, BtfMeta::new("t")).unwrap();
        let mut r = crate::rng::Rng::new(4);
        for (v, l, x, y) in (0..3).flat_map(|v| (0..2).flat_map(move |l| (0..6).map(move |t| (v, l, t % 3, t / 3)))) {
            b.set(v, l, x, y, Vec3::new(r.f32(), r.f32(), r.f32()));
        }
        let m = PcaModel::fit_excluding(&b, 2, 1, &[4]).unwrap();
        let g = GpuPcaData::from_model(&m).unwrap();
        let p = g.pca;
        assert_eq!((p.k, p.n_views, p.n_lights), (2, 3, 2));
        assert_eq!(p.coeffs, GpuPlane { width: 3, height: 2, channels: 6, offset: 0 });
        assert_eq!(&g.planes[..36], m.coeffs.data());
        assert_eq!(p.mean_offset, 36);
        assert_eq!(&g.planes[36..39], &m.mean[0]);
        assert_eq!(p.basis_offset, 36 + 18);
        assert_eq!(&g.planes[54..54 + 36], &m.basis[..]);
        assert_eq!(p.fitted_offset, 90);
        assert_eq!(&g.planes[90..96], &[1.0, 1.0, 1.0, 1.0, 0.0, 1.0], "pair 4 held out");
        assert_eq!((p.views_offset, p.lights_offset), (96, 105));
        assert_eq!(&g.planes[99..102], &m.views.directions()[1].vec().to_array());
        assert_eq!(g.planes.len(), 105 + 6);
        for corrupt in [
            |m: &mut PcaModel| {
                m.fitted.pop();
            },
            |m: &mut PcaModel| {
                m.mean.push([0.0; 3]);
            },
            |m: &mut PcaModel| m.k = 3,
        ] {
            let mut bad = m.clone();
            corrupt(&mut bad);
            assert!(GpuPcaData::from_model(&bad).is_err());
        }
    }

    #[test]
    fn f16_pairs_round_to_nearest_and_reject_what_f16_cannot_hold() {
        let v = [1.0f32, -2.5, 1.0 + 2f32.powi(-11), 1.0 + 3.0 * 2f32.powi(-11), 6e-8, 0.1];
        let p = pack_f16_pairs(&v).unwrap();
        assert_eq!(p.len(), 3, "an odd count pads the last word");
        assert_eq!(p[0], 0x3c00 | (0xc100 << 16), "1.0 low, -2.5 high");
        // Ties go to even: 1 + 2^-11 is halfway between 1 and 1 + 2^-10 (odd mantissa 1).
        assert_eq!(p[1] & 0xffff, 0x3c00);
        assert_eq!(p[1] >> 16, 0x3c02, "1 + 3 x 2^-11 ties to the even 1 + 2^-9");
        assert_eq!(p[2] & 0xffff, 0x0001, "6e-8 is the smallest subnormal, 2^-24");
        let back = half::f16::from_bits((p[2] >> 16) as u16).to_f32();
        assert!((back - 0.1).abs() <= 0.1 * 2f32.powi(-11), "0.1 -> {back}");
        assert!(pack_f16_pairs(&[0.0, 65504.0, -65504.0]).is_ok());
        for bad in [65520.0, f32::NAN, f32::INFINITY] {
            let e = pack_f16_pairs(&[0.0, bad]).unwrap_err().to_string();
            assert!(e.contains("index 1") && e.contains("f16"), "{e}");
        }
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
