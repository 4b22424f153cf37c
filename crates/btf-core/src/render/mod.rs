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
//!      the position `uv * uv_scale` as a [`PlanePoint`](crate::position::PlanePoint) (integer cell + fraction), the
//!      footprint (the longer of the two screen-axis derivatives of `uv * uv_scale`, example
//!      widths per pixel) and the light's scale (1 for a directional light, 1 / r^2 for a
//!      point light).
//!   2. [`shade()`] (`shaders/shade.wgsl`): radiance = BTF(query) * irradiance * scale, where the
//!      BTF query goes through the model with any [`PositionalFeatures`](crate::model::PositionalFeatures) source (the tiled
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
pub mod gbuffer;
pub mod gltf;
pub mod mesh;
pub mod reference;
pub mod scene;
pub mod shade;
pub mod tonemap;

use glam::Vec3;

pub use self::gltf::{GltfScene, GltfWriteOptions, NodeTransform, load_gltf, load_gltf_scene, write_gltf};
pub use camera::Camera;
pub use gbuffer::{
    GBufferTexel, GpuGBufferParams, GpuGBufferTexel, GpuVertex, LIGHT_DIRECTIONAL, LIGHT_POINT, SurfacePoint,
    fallback_tangent, gbuffer_texel,
};
pub use mesh::Mesh;
pub use shade::{EvalFn, GpuShadeParams, check_source, shade, shade_batch, shade_batch_with, tiled};
pub use tonemap::{save_srgb8_png, tonemap_srgb8};

use crate::error::{Error, Result};
use crate::image::MAX_IMAGE_SIDE;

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

/// The most pixels a frame may have: 2^25 (8192 x 4096). Every pixel holds a G-buffer texel
/// and its radiance ([`GBUFFER_BUDGET_BYTES_PER_PIXEL`] bytes on the CPU reference, 48 + 16 + 4
/// on the GPU), so a frame of this size stays within about 2 GiB; a larger request is an error
/// before anything is allocated.
pub const MAX_RENDER_PIXELS: u64 = 1 << 25;

/// Bytes per pixel the CPU reference renderer holds (G-buffer texel, radiance, 8-bit output).
pub const GBUFFER_BUDGET_BYTES_PER_PIXEL: u64 = 64;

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
        let pixels = self.width as u64 * self.height as u64;
        if pixels > MAX_RENDER_PIXELS {
            return Err(Error::InvalidSize(format!(
                "render size {}x{} is {pixels} pixels; a frame has at most {MAX_RENDER_PIXELS} (its G-buffer \
                 takes {GBUFFER_BUDGET_BYTES_PER_PIXEL} bytes a pixel)",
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

#[cfg(test)]
mod tests {
    use super::*;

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
