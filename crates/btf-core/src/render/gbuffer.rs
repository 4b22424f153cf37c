//! The G-buffer pass's rule (twin of `shaders/gbuffer.wgsl`): from the surface point a pixel
//! sees to its BTF query, and the layouts the pass reads and writes.

use bytemuck::{Pod, Zeroable};
use glam::{IVec2, Vec2, Vec3, Vec4};

use super::{Light, Mesh, RenderSettings};
use crate::direction::Direction;
use crate::model::Query;
use crate::position::PlanePoint;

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

    #[test]
    fn sizes_are_what_the_docs_say() {
        assert_eq!(size_of::<GpuGBufferTexel>(), 48);
        assert_eq!(size_of::<GpuGBufferParams>(), 112);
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
}
