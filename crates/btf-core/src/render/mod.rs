//! Rendering meshes with a (synthesized) BTF: the CPU reference of the GPU renderer
//! (`btf_gpu::renderer`), its scenes and its shading rule.
//!
//! - [`Camera`] (perspective, [`Camera::orbit`]), [`Light`] (directional or point),
//!   [`RenderSettings`] (image size, camera, light, uv scale, exposure).
//! - [`Mesh`] (positions, normals, tangents with handedness, uv0, u32 indices) with the built-in
//!   [`Mesh::plane`], [`Mesh::sphere`], [`Mesh::cloth`], and glTF 2.0 loading ([`load_gltf`]),
//!   MikkTSpace tangents when a file has none ([`Mesh::generate_tangents`]).
//! - The per-pixel rule in two steps, each the twin of one WGSL file:
//!   1. [`gbuffer_texel`] (`shaders/gbuffer.wgsl`, fragment `gbuffer_fs`): from the surface
//!      point a pixel sees (world position, interpolated normal and tangent, uv) and the
//!      pixel's uv derivatives to the BTF query: the tangent frame (tangent made orthogonal to
//!      the normal, bitangent `cross(n, t) * w`), the local view and light directions in it,
//!      the position `uv * uv_scale` as a [`PlanePoint`] (integer cell + fraction), the
//!      footprint (the longer of the two screen-axis derivatives of `uv * uv_scale`, example
//!      widths per pixel) and the light's scale (1 for a directional light, 1 / r^2 for a
//!      point light).
//!   2. [`shade`] (`shaders/shade.wgsl`): radiance = BTF(query) * irradiance * scale, where the
//!      BTF query goes through the model with any [`PositionalFeatures`] source (the tiled
//!      plane, or a synthesis method, as in `NeuralModel::eval_batch_with`). The model's output
//!      is the canonical BTF x cos(theta_light), so no cosine is applied here.
//! - [`tonemap_srgb8`] (`shaders/tonemap.wgsl`): the twin of [`crate::image::Tonemap`].
//! - [`reference::render_plane`]: a CPU reference renderer of the plane scene (a ray per pixel
//!   intersected with the plane), for `btf render --cpu` and for checking the GPU raster.
//!
//! # Rules at the edges (documented, tested)
//!
//! - **Below the horizon is black.** When the local view or light direction has z <= 0 (the
//!   shading normal faces away from the camera or the light: back faces, silhouettes of
//!   interpolated normals, a point light under the surface) the pixel is black. BTFs are
//!   measured on the upper hemisphere only; extrapolating below it would invent data. Back
//!   faces are not culled, so a cloth seen from below is black, not see-through.
//! - **Uncovered pixels are black** (no environment) and marked uncovered in the G-buffer.
//! - Negative model outputs (an MLP without an output ReLU may give small negative values) are
//!   kept in the HDR image and clamp to 0 in the tonemap.
//!
//! # Layout shared with the GPU
//!
//! The G-buffer is three colour targets (48 bytes a pixel, [`GpuGBufferTexel`]): RGBA32Uint
//! (cell.x, cell.y as i32 bits, frac.x, frac.y as f32 bits), RGBA32Float (local view, footprint,
//! -1 where uncovered) and RGBA32Float (local light, light scale). Bit-casting the position
//! keeps it exact (no float conversion of the cell). The structs below are `#[repr(C)]`,
//! `Pod`, of scalars and 4-vectors, each naming its WGSL twin; btf-gpu checks their sizes
//! against naga.

pub mod camera;
pub mod gltf;
pub mod mesh;
pub mod reference;

use bytemuck::{Pod, Zeroable};
use glam::{IVec2, Vec2, Vec3, Vec4};

pub use self::gltf::{GltfWriteOptions, NodeTransform, load_gltf, write_gltf};
pub use camera::Camera;
pub use mesh::Mesh;

use crate::direction::Direction;
use crate::error::{Error, Result};
use crate::image::MAX_IMAGE_SIDE;
use crate::model::neural::{NeuralModel, TiledPlane};
use crate::model::{PositionalFeatures, Query};
use crate::position::PlanePoint;

/// The light of a scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Light {
    /// A light at infinity.
    Directional {
        /// Unit world direction towards the light.
        towards: Vec3,
        /// RGB irradiance on a surface facing it (the BTF's cosine is in the model's output).
        irradiance: Vec3,
    },
    /// A point light.
    Point {
        /// World position.
        position: Vec3,
        /// RGB intensity: irradiance at distance r is intensity / r^2.
        intensity: Vec3,
    },
}

impl Light {
    /// A directional light from azimuth / elevation in degrees (the same angles as
    /// [`Camera::orbit`]: azimuth about +y from +z, elevation from the horizontal plane).
    pub fn from_angles_deg(azimuth_deg: f32, elevation_deg: f32, irradiance: Vec3) -> Light {
        let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        Light::Directional { towards: Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos()), irradiance }
    }

    /// The RGB factor (irradiance or intensity).
    pub fn color(&self) -> Vec3 {
        match *self {
            Light::Directional { irradiance, .. } => irradiance,
            Light::Point { intensity, .. } => intensity,
        }
    }

    /// Errors on non-finite values, a zero direction or negative colours.
    pub fn validate(&self) -> Result<()> {
        let (v, c) = match *self {
            Light::Directional { towards, irradiance } => (towards, irradiance),
            Light::Point { position, intensity } => (position, intensity),
        };
        if !v.is_finite() || !c.is_finite() || c.min_element() < 0.0 {
            return Err(Error::InvalidArgument(format!("light {self:?}: values must be finite, colours >= 0")));
        }
        if let Light::Directional { towards, .. } = self
            && towards.length() < 1e-6
        {
            return Err(Error::InvalidArgument("directional light: zero direction".into()));
        }
        Ok(())
    }
}

/// Everything one frame depends on besides the mesh, the model and the synthesis method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The camera.
    pub camera: Camera,
    /// The light.
    pub light: Light,
    /// Example widths per unit of uv: the BTF position is `uv * uv_scale`.
    pub uv_scale: f32,
    /// Linear scale before the sRGB tonemap.
    pub exposure: f32,
}

impl RenderSettings {
    /// Errors on an empty or oversized image, a bad camera or light, a non-finite or
    /// non-positive uv scale, or a non-finite exposure.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > MAX_IMAGE_SIDE || self.height > MAX_IMAGE_SIDE {
            return Err(Error::InvalidSize(format!(
                "render size {}x{} (each side 1..={MAX_IMAGE_SIDE})",
                self.width, self.height
            )));
        }
        self.camera.validate()?;
        self.light.validate()?;
        if !(self.uv_scale.is_finite() && self.uv_scale > 0.0) {
            return Err(Error::InvalidArgument(format!("uv scale {} must be finite and > 0", self.uv_scale)));
        }
        if !self.exposure.is_finite() {
            return Err(Error::InvalidArgument(format!("exposure {} is not finite", self.exposure)));
        }
        Ok(())
    }
}

/// What a pixel sees of a mesh: interpolated attributes (not normalised).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// World position.
    pub position: Vec3,
    /// Interpolated normal.
    pub normal: Vec3,
    /// Interpolated tangent (xyz) and handedness (w; its sign is used).
    pub tangent: Vec4,
    /// Texture coordinates.
    pub uv: Vec2,
}

/// One pixel's BTF query, as the G-buffer holds it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GBufferTexel {
    /// False where no surface covers the pixel (the other fields are then zero).
    pub covered: bool,
    /// `uv * uv_scale` on the infinite plane.
    pub pos: PlanePoint,
    /// Example widths per pixel.
    pub footprint: f32,
    /// Unit direction towards the camera in the tangent frame.
    pub view: Vec3,
    /// Unit direction towards the light in the tangent frame.
    pub light: Vec3,
    /// 1 (directional light) or 1 / r^2 (point light).
    pub light_scale: f32,
}

impl GBufferTexel {
    /// An uncovered pixel.
    pub const UNCOVERED: GBufferTexel = GBufferTexel {
        covered: false,
        pos: PlanePoint::ORIGIN,
        footprint: 0.0,
        view: Vec3::ZERO,
        light: Vec3::ZERO,
        light_scale: 0.0,
    };

    /// True when the pixel is shaded (covered, view and light above the horizon).
    pub fn lit(&self) -> bool {
        self.covered && self.view.z > 0.0 && self.light.z > 0.0
    }

    /// The BTF query (None when not [`GBufferTexel::lit`]).
    pub fn query(&self) -> Option<Query> {
        if !self.lit() {
            return None;
        }
        let view = Direction::try_new_named(self.view, "view").ok()?;
        let light = Direction::try_new_named(self.light, "light").ok()?;
        Some(Query { pos: self.pos, view, light, footprint: self.footprint })
    }
}

/// A tangent orthogonal to `n` when the interpolated one is parallel to it. Must match
/// `fallback_tangent` in `shaders/gbuffer.wgsl`.
pub fn fallback_tangent(n: Vec3) -> Vec3 {
    let a = if n.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    (a - n * n.dot(a)).normalize()
}

/// The G-buffer rule (twin of `gbuffer_fs` in `shaders/gbuffer.wgsl`): the BTF query of the
/// surface point `s` seen from `eye` under `light`, with `footprint` example widths per pixel.
pub fn gbuffer_texel(s: &SurfacePoint, footprint: f32, eye: Vec3, light: &Light, uv_scale: f32) -> GBufferTexel {
    let n = s.normal.normalize();
    let t0 = s.tangent.truncate() - n * n.dot(s.tangent.truncate());
    let t = if t0.dot(t0) > 1e-12 { t0.normalize() } else { fallback_tangent(n) };
    let b = n.cross(t) * if s.tangent.w < 0.0 { -1.0 } else { 1.0 };
    let to_local = |d: Vec3| Vec3::new(d.dot(t), d.dot(b), d.dot(n));
    let v = (eye - s.position).normalize();
    let (l, light_scale) = match *light {
        Light::Directional { towards, .. } => (towards.normalize(), 1.0),
        Light::Point { position, .. } => {
            let d = position - s.position;
            let r2 = d.dot(d).max(1e-12);
            (d / r2.sqrt(), 1.0 / r2)
        }
    };
    GBufferTexel {
        covered: true,
        pos: PlanePoint::new(IVec2::ZERO, s.uv * uv_scale),
        footprint,
        view: to_local(v),
        light: to_local(l),
        light_scale,
    }
}

/// The shading rule (twin of `shade_main` in `shaders/shade.wgsl`) for one pixel: black unless
/// [`GBufferTexel::lit`], else the model's BTF at the query (f_U from `source`) times the
/// light's colour and scale.
pub fn shade(model: &NeuralModel, source: &dyn PositionalFeatures, texel: &GBufferTexel, light: &Light) -> Vec3 {
    let mut out = [Vec3::ZERO];
    shade_batch(model, source, std::slice::from_ref(texel), light, &mut out);
    out[0]
}

/// [`shade`] for many pixels at once (multi-threaded through `eval_batch_with`). Panics when
/// `out` and `texels` differ in length or `source`'s channels differ from the model's f_U
/// ([`check_source`] says so without panicking).
pub fn shade_batch(
    model: &NeuralModel,
    source: &dyn PositionalFeatures,
    texels: &[GBufferTexel],
    light: &Light,
    out: &mut [Vec3],
) {
    assert_eq!(texels.len(), out.len(), "shade_batch: one output per texel");
    let lit: Vec<(usize, Query)> = texels.iter().enumerate().filter_map(|(i, t)| Some((i, t.query()?))).collect();
    let queries: Vec<Query> = lit.iter().map(|(_, q)| *q).collect();
    let mut rgb = vec![Vec3::ZERO; queries.len()];
    if !queries.is_empty() {
        model.eval_batch_with(source, &queries, &mut rgb);
    }
    out.fill(Vec3::ZERO);
    let color = light.color();
    for ((i, _), v) in lit.iter().zip(rgb) {
        out[*i] = v * color * texels[*i].light_scale;
    }
}

/// Errors when `source`'s channel count differs from `model`'s f_U.
pub fn check_source(model: &NeuralModel, source: &dyn PositionalFeatures) -> Result<()> {
    if source.channels() != model.config.u_channels {
        return Err(Error::ShapeMismatch(format!(
            "a {}-channel positional source for a model with {} positional channels",
            source.channels(),
            model.config.u_channels
        )));
    }
    Ok(())
}

/// The model's own tiled f_U: the positional source of an unsynthesized render.
pub fn tiled(model: &NeuralModel) -> TiledPlane<'_> {
    TiledPlane(&model.plane_u)
}

/// The tonemap of one pixel (twin of `shaders/tonemap.wgsl`, and of
/// [`crate::image::Image::to_srgb8`]): RGBA, alpha 255.
pub fn tonemap_srgb8(rgb: Vec3, exposure: f32) -> [u8; 4] {
    let q = |c: f32| {
        let c = if c.is_finite() { c } else { 0.0 };
        (crate::image::linear_to_srgb(c * exposure) * 255.0 + 0.5) as u8
    };
    [q(rgb.x), q(rgb.y), q(rgb.z), 255]
}

/// Writes 8-bit sRGB RGBA pixels (rows top to bottom, e.g. a GPU frame's tonemapped bytes)
/// as a PNG, atomically. Errors when the byte count is not `width * height * 4`.
pub fn save_srgb8_png(path: &std::path::Path, width: u32, height: u32, rgba: &[u8]) -> Result<()> {
    if rgba.len() as u64 != width as u64 * height as u64 * 4 {
        return Err(Error::ShapeMismatch(format!("{} bytes for a {width}x{height} RGBA image", rgba.len())));
    }
    crate::fs::write_atomic(path, |w| {
        let enc = ::image::codecs::png::PngEncoder::new(w);
        ::image::ImageEncoder::write_image(enc, rgba, width, height, ::image::ExtendedColorType::Rgba8)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}

/// One pixel of the G-buffer as the GPU writes it (48 bytes: three RGBA32 targets). The
/// readback of `btf_gpu::renderer::Renderer::gbuffer`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuGBufferTexel {
    /// Target 0 (RGBA32Uint): cell.x, cell.y (i32 bits), frac.x, frac.y (f32 bits).
    pub pos: [u32; 4],
    /// Target 1 (RGBA32Float): local view, footprint (-1 where uncovered).
    pub view: [f32; 4],
    /// Target 2 (RGBA32Float): local light, light scale.
    pub light: [f32; 4],
}

impl GpuGBufferTexel {
    /// The texel it encodes.
    pub fn decode(&self) -> GBufferTexel {
        // Footprints are >= 0; the clear value -1 (or a NaN) marks an uncovered pixel.
        if self.view[3].is_nan() || self.view[3] < 0.0 {
            return GBufferTexel::UNCOVERED;
        }
        let p = self.pos;
        GBufferTexel {
            covered: true,
            pos: PlanePoint {
                cell: IVec2::new(p[0] as i32, p[1] as i32),
                frac: Vec2::new(f32::from_bits(p[2]), f32::from_bits(p[3])),
            },
            footprint: self.view[3],
            view: Vec3::from_slice(&self.view[..3]),
            light: Vec3::from_slice(&self.light[..3]),
            light_scale: self.light[3],
        }
    }
}

/// [`GpuGBufferParams::light_kind`] of [`Light::Directional`]. Must match `LIGHT_DIRECTIONAL`
/// in `shaders/gbuffer.wgsl`.
pub const LIGHT_DIRECTIONAL: u32 = 0;
/// [`GpuGBufferParams::light_kind`] of [`Light::Point`]. Must match `LIGHT_POINT` in
/// `shaders/gbuffer.wgsl`.
pub const LIGHT_POINT: u32 = 1;

/// The uniform of the G-buffer pass (112 bytes). Must match `GpuGBufferParams` in
/// `shaders/gbuffer.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuGBufferParams {
    /// Projection x view, column-major (`mat4x4<f32>`).
    pub view_proj: [[f32; 4]; 4],
    /// Camera position (xyz), 0.
    pub eye: [f32; 4],
    /// Directional: unit direction towards the light; point: its position (xyz), 0.
    pub light: [f32; 4],
    /// [`LIGHT_DIRECTIONAL`] or [`LIGHT_POINT`].
    pub light_kind: u32,
    /// Example widths per unit of uv.
    pub uv_scale: f32,
    /// Padding (0).
    pub pad0: u32,
    /// Padding (0).
    pub pad1: u32,
}

impl GpuGBufferParams {
    /// The uniform of `settings` (validated by the caller).
    pub fn new(settings: &RenderSettings) -> Self {
        let (light, light_kind) = match settings.light {
            Light::Directional { towards, .. } => (towards.normalize(), LIGHT_DIRECTIONAL),
            Light::Point { position, .. } => (position, LIGHT_POINT),
        };
        Self {
            view_proj: settings.camera.view_projection(settings.width, settings.height).to_cols_array_2d(),
            eye: settings.camera.eye.extend(0.0).to_array(),
            light: light.extend(0.0).to_array(),
            light_kind,
            uv_scale: settings.uv_scale,
            pad0: 0,
            pad1: 0,
        }
    }
}

/// The uniform of the shading and tonemap passes (32 bytes). Must match `GpuShadeParams` in
/// `shaders/shade.wgsl` and `shaders/tonemap.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuShadeParams {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Linear scale before the tonemap.
    pub exposure: f32,
    /// Padding (0).
    pub pad0: u32,
    /// The light's RGB irradiance or intensity, 0.
    pub color: [f32; 4],
}

impl GpuShadeParams {
    /// The uniform of `settings`.
    pub fn new(settings: &RenderSettings) -> Self {
        Self {
            width: settings.width,
            height: settings.height,
            exposure: settings.exposure,
            pad0: 0,
            color: settings.light.color().extend(0.0).to_array(),
        }
    }
}

/// One vertex as the G-buffer pass reads it (48 bytes; vertex attributes at locations 0-3 of
/// `gbuffer_vs` in `shaders/gbuffer.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuVertex {
    /// Location 0.
    pub position: [f32; 3],
    /// Location 1.
    pub normal: [f32; 3],
    /// Location 2.
    pub tangent: [f32; 4],
    /// Location 3.
    pub uv: [f32; 2],
}

impl GpuVertex {
    /// The vertices of a (validated) mesh.
    pub fn from_mesh(mesh: &Mesh) -> Vec<GpuVertex> {
        (0..mesh.positions.len())
            .map(|i| GpuVertex {
                position: mesh.positions[i].to_array(),
                normal: mesh.normals[i].to_array(),
                tangent: mesh.tangents[i].to_array(),
                uv: mesh.uv0[i].to_array(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::neural::NeuralConfig;

    #[test]
    fn sizes_are_what_the_docs_say() {
        assert_eq!(size_of::<GpuGBufferTexel>(), 48);
        assert_eq!(size_of::<GpuGBufferParams>(), 112);
        assert_eq!(size_of::<GpuShadeParams>(), 32);
        assert_eq!(size_of::<GpuVertex>(), 48);
    }

    fn flat(normal: Vec3, tangent: Vec4) -> SurfacePoint {
        SurfacePoint { position: Vec3::ZERO, normal, tangent, uv: Vec2::new(0.25, 1.75) }
    }

    #[test]
    fn local_frame_follows_tangent_and_handedness() {
        let light = Light::Directional { towards: Vec3::new(1.0, 1.0, 0.0).normalize(), irradiance: Vec3::ONE };
        // Plane: tangent +x, normal +y, bitangent cross(y, x) = -z.
        let eye = Vec3::new(0.0, 1.0, -1.0);
        let t = gbuffer_texel(&flat(Vec3::Y * 3.0, Vec4::new(1.0, 0.5, 0.0, 1.0)), 0.01, eye, &light, 4.0);
        let s = std::f32::consts::FRAC_1_SQRT_2;
        assert!((t.view - Vec3::new(0.0, s, s)).length() < 1e-6, "{:?}", t.view);
        assert!((t.light - Vec3::new(s, 0.0, s)).length() < 1e-6, "{:?}", t.light);
        assert_eq!(t.pos, PlanePoint { cell: IVec2::new(1, 7), frac: Vec2::new(0.0, 0.0) });
        assert_eq!((t.light_scale, t.footprint), (1.0, 0.01));
        // w = -1 mirrors the bitangent.
        let m = gbuffer_texel(&flat(Vec3::Y, Vec4::new(1.0, 0.0, 0.0, -1.0)), 0.0, eye, &light, 1.0);
        assert!((m.view - Vec3::new(0.0, -s, s)).length() < 1e-6);
        // A tangent parallel to the normal falls back to an orthogonal one.
        let f = gbuffer_texel(&flat(Vec3::Y, Vec4::new(0.0, 2.0, 0.0, 1.0)), 0.0, eye, &light, 1.0);
        assert!(f.view.is_finite() && (f.view.length() - 1.0).abs() < 1e-6 && (f.view.z - s).abs() < 1e-6);
        // A point light: direction and 1 / r^2.
        let p = Light::Point { position: Vec3::new(0.0, 2.0, 0.0), intensity: Vec3::ONE };
        let t = gbuffer_texel(&flat(Vec3::Y, Vec4::X), 0.0, eye, &p, 1.0);
        assert!((t.light - Vec3::Z).length() < 1e-6 && (t.light_scale - 0.25).abs() < 1e-7);
    }

    #[test]
    fn below_the_horizon_and_uncovered_are_black() {
        let m = NeuralModel::new(NeuralConfig::triple_plane(), 8, 8, Vec3::splat(0.4), 3).unwrap();
        let light = Light::Directional { towards: Vec3::Y, irradiance: Vec3::new(1.0, 2.0, 3.0) };
        let above = gbuffer_texel(&flat(Vec3::Y, Vec4::X), 0.0, Vec3::new(0.3, 1.0, 0.2), &light, 1.0);
        let below_view = gbuffer_texel(&flat(Vec3::Y, Vec4::X), 0.0, Vec3::new(0.3, -1.0, 0.2), &light, 1.0);
        let light_below = Light::Directional { towards: -Vec3::Y, irradiance: Vec3::ONE };
        let below_light = gbuffer_texel(&flat(Vec3::Y, Vec4::X), 0.0, Vec3::new(0.3, 1.0, 0.2), &light_below, 1.0);
        let src = tiled(&m);
        let lit = shade(&m, &src, &above, &light);
        let expected = m.eval_one(&above.query().unwrap()) * Vec3::new(1.0, 2.0, 3.0);
        assert!((lit - expected).abs().max_element() < 1e-4, "{lit} vs {expected}");
        assert!(lit.abs().max_element() > 0.0);
        for t in [below_view, below_light, GBufferTexel::UNCOVERED] {
            assert!(!t.lit());
            assert_eq!(shade(&m, &src, &t, &light), Vec3::ZERO);
        }
    }

    #[test]
    fn gpu_texel_round_trips() {
        let t = GBufferTexel {
            covered: true,
            pos: PlanePoint { cell: IVec2::new(-(1 << 30), 5), frac: Vec2::new(0.125, 0.999) },
            footprint: 0.5,
            view: Vec3::new(0.1, 0.2, 0.3),
            light: Vec3::new(0.4, 0.5, 0.6),
            light_scale: 0.7,
        };
        let g = GpuGBufferTexel {
            pos: [t.pos.cell.x as u32, t.pos.cell.y as u32, 0.125f32.to_bits(), 0.999f32.to_bits()],
            view: [0.1, 0.2, 0.3, 0.5],
            light: [0.4, 0.5, 0.6, 0.7],
        };
        assert_eq!(g.decode(), t);
        assert_eq!(GpuGBufferTexel { view: [0.0, 0.0, 0.0, -1.0], ..g }.decode(), GBufferTexel::UNCOVERED);
    }

    #[test]
    fn tonemap_matches_the_image_tonemap() {
        let px = [Vec3::new(0.0, 0.5, 1.0), Vec3::new(-1.0, 2.0, f32::NAN), Vec3::splat(0.0031)];
        let img = crate::image::Image::from_pixels(3, 1, px.to_vec()).unwrap();
        let rgb = img.to_srgb8(crate::image::Tonemap { exposure: 1.5 });
        for (i, p) in px.iter().enumerate() {
            assert_eq!(tonemap_srgb8(*p, 1.5)[..3], rgb[3 * i..3 * i + 3]);
        }
    }

    #[test]
    fn settings_are_validated() {
        let ok = RenderSettings {
            width: 8,
            height: 8,
            camera: Camera::orbit(Vec3::ZERO, 3.0, 0.0, 45.0, 40.0),
            light: Light::from_angles_deg(0.0, 60.0, Vec3::ONE),
            uv_scale: 2.0,
            exposure: 1.0,
        };
        ok.validate().unwrap();
        assert!(RenderSettings { width: 0, ..ok }.validate().is_err());
        assert!(RenderSettings { uv_scale: 0.0, ..ok }.validate().is_err());
        assert!(RenderSettings { exposure: f32::INFINITY, ..ok }.validate().is_err());
        let dark = Light::Point { position: Vec3::ONE, intensity: Vec3::new(1.0, -1.0, 0.0) };
        assert!(RenderSettings { light: dark, ..ok }.validate().is_err());
    }
}
