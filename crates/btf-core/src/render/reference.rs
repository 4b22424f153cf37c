//! The CPU reference renderer of the plane scene ([`Mesh::plane`](super::Mesh::plane)): one
//! ray per pixel centre intersected with the plane y = 0, then the same G-buffer and shading
//! rules as the GPU ([`super::gbuffer_texel`], [`super::shade_batch`]).
//!
//! The footprint follows the rasteriser's `dpdxFine` / `dpdyFine` exactly: pixels are paired
//! in 2 x 2 quads, and both pixels of a pair get the difference of uv * uv_scale between the
//! pair's odd and even pixel (same row for x, same column for y), here from rays through the
//! two pixel centres on the infinite plane y = 0 (where the rasteriser's helper invocations
//! extrapolate too). The footprint is the longer of the two differences. It is for
//! `btf render --cpu` and for the
//! raster-vs-ray test, not a general ray tracer: other scenes are GPU-only.

use glam::{Vec2, Vec3, Vec4};
use rayon::prelude::*;

use super::{GBufferTexel, RenderSettings, SurfacePoint, check_source, gbuffer_texel, shade_batch};
use crate::error::Result;
use crate::image::Image;
use crate::model::PositionalFeatures;
use crate::model::neural::NeuralModel;

/// Where the ray through image point `pixel` meets the plane y = 0 (any distance ahead), as
/// (world position, uv of [`super::Mesh::plane`] of side `size`).
fn hit(settings: &RenderSettings, size: f32, pixel: Vec2) -> Option<(Vec3, Vec2)> {
    let c = &settings.camera;
    let d = c.ray_direction(pixel, settings.width, settings.height);
    if d.y.abs() < 1e-12 {
        return None;
    }
    let t = -c.eye.y / d.y;
    if t.is_nan() || t <= 0.0 {
        return None;
    }
    let p = c.eye + t * d;
    let h = 0.5 * size;
    Some((p, Vec2::new((p.x + h) / size, (h - p.z) / size)))
}

/// The G-buffer of the plane scene: one texel per pixel, rows top to bottom.
pub fn plane_gbuffer(settings: &RenderSettings, size: f32) -> Result<Vec<GBufferTexel>> {
    settings.validate()?;
    let (w, h) = (settings.width as usize, settings.height as usize);
    let h_size = 0.5 * size;
    let mut out = vec![GBufferTexel::UNCOVERED; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, texel) in row.iter_mut().enumerate() {
            let centre = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let Some((p, uv)) = hit(settings, size, centre) else { continue };
            if p.x.abs() > h_size || p.z.abs() > h_size {
                continue;
            }
            let mut footprint = 0.0f32;
            let (x0, y0) = ((x & !1) as f32 + 0.5, (y & !1) as f32 + 0.5);
            let pairs = [
                (Vec2::new(x0, centre.y), Vec2::new(x0 + 1.0, centre.y)),
                (Vec2::new(centre.x, y0), Vec2::new(centre.x, y0 + 1.0)),
            ];
            for (even, odd) in pairs {
                if let (Some((_, a)), Some((_, b))) = (hit(settings, size, even), hit(settings, size, odd)) {
                    footprint = footprint.max(((b - a) * settings.uv_scale).length());
                }
            }
            let s = SurfacePoint { position: p, normal: Vec3::Y, tangent: Vec4::new(1.0, 0.0, 0.0, 1.0), uv };
            *texel = gbuffer_texel(&s, footprint, settings.camera.eye, &settings.light, settings.uv_scale);
        }
    });
    Ok(out)
}

/// Renders the plane of side `size` with `model` (f_U from `source`) into a linear HDR image.
/// Errors on invalid settings or a source whose channels differ from the model's f_U.
pub fn render_plane(
    model: &NeuralModel,
    source: &dyn PositionalFeatures,
    settings: &RenderSettings,
    size: f32,
) -> Result<Image> {
    check_source(model, source)?;
    let texels = plane_gbuffer(settings, size)?;
    let mut rgb = vec![Vec3::ZERO; texels.len()];
    shade_batch(model, source, &texels, &settings.light, &mut rgb);
    Image::from_pixels(settings.width, settings.height, rgb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Camera, Light};

    #[test]
    fn looking_straight_down_covers_the_centre_with_linear_uv() {
        let s = RenderSettings {
            width: 32,
            height: 32,
            camera: Camera::orbit(Vec3::ZERO, 2.0, 0.0, 89.5, 30.0),
            light: Light::from_angles_deg(0.0, 45.0, Vec3::ONE),
            uv_scale: 3.0,
            exposure: 1.0,
        };
        let g = plane_gbuffer(&s, 2.0).unwrap();
        assert!(g.iter().all(|t| t.covered), "a 30-degree view 2 units above a 2-unit plane sees only the plane");
        let c = g[16 * 32 + 16];
        // Near the centre uv is about 0.5 * 3 example widths.
        let p = c.pos.cell.as_vec2() + c.pos.frac;
        assert!((p - Vec2::splat(1.5)).abs().max_element() < 0.05, "{p}");
        // Footprint: the image spans 2 * 2 * tan(15 deg) = 1.07 world units, 32 pixels, times 3 / 2.
        let expected = 2.0 * 2.0 * 15f32.to_radians().tan() / 32.0 * 1.5;
        assert!((c.footprint - expected).abs() < 0.02 * expected, "{} vs {expected}", c.footprint);
        assert!(c.view.z > 0.99 && c.light.z > 0.7);
        // Seen from below, everything is below the horizon.
        let below = RenderSettings { camera: Camera::orbit(Vec3::ZERO, 2.0, 0.0, -60.0, 30.0), ..s };
        assert!(plane_gbuffer(&below, 2.0).unwrap().iter().all(|t| !t.lit()));
    }
}
